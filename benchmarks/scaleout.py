"""Scale-out throughput: evaluation backends and the sharded VecEnv (issue: scale-out).

    python benchmarks/scaleout.py [--scenarios 40] [--batch-size 10] [--workers 2] [--envs 64] [--shards 2]

Evaluation: Pure Pursuit ego vs Pure Pursuit opponents over paper-style scenarios
(8 s) on a procedural track, with backend "local" (one numba thread), "process" (``--workers`` spawned
processes, pool start-up included: a pool lives for one `evaluate` call) and "ray"
(a local Ray of ``--workers`` CPUs, started before timing; timed twice, as its task
workers import the package on first use and then persist).
VecEnv: random steering at 3 m/s on one `H2HVecEnv` of ``--envs`` worlds vs a
`ShardedVecEnv` of ``--shards`` process (and Ray) shards, timed after a warm-up.
"""
from __future__ import annotations

import argparse
import os
import time


def _eval_rates(args) -> None:
    import numba

    from f1tenth_h2h.evaluation import evaluate
    from f1tenth_h2h.scenarios import Scenario
    from f1tenth_h2h.sim.simulator import SimConfig

    scs = [Scenario(track=args.track, s0=5.0 * i, delta_s0=3.0, r_opp=("left", "center", "right")[i % 3],
                    alpha_opp=(0.4, 0.6, 0.8)[i % 3], duration=8.0, seed=i, scenario_id=f"b/{i}")
           for i in range(args.scenarios)]
    cfg = SimConfig(beam_stride=args.beam_stride)
    numba.set_num_threads(1)  # "local" = one process on one core, like each pool / Ray worker
    runs = [("local", 1, args.scenarios), ("local", 1, args.batch_size), ("process", args.workers, args.batch_size)]
    try:
        import ray

        t = time.perf_counter()
        ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
        print(f"ray.init({args.workers} CPUs): {time.perf_counter() - t:.1f} s (not counted below)")
        runs += [("ray", args.workers, args.batch_size)] * 2  # cold task workers, then warm
    except ImportError:
        print("ray not installed: skipping the ray backend")
    evaluate("pure_pursuit", scs[:2], batch_size=2, progress=False, sim_config=cfg)  # numba cache, track
    reference, seen = None, set()
    for backend, workers, batch in runs:
        label = backend + (" (warm)" if (backend, batch) in seen else "")
        seen.add((backend, batch))
        t = time.perf_counter()
        res = evaluate("pure_pursuit", scs, backend=backend, workers=workers, batch_size=batch,
                       progress=False, sim_config=cfg)
        dt = time.perf_counter() - t
        reference = reference or res.records
        same = "same records" if res.records == reference else "RECORDS DIFFER"
        print(f"  evaluate {label:12s} workers={workers} batch={batch:3d}: {len(scs) / dt:6.2f} scenarios/s "
              f"({dt:.1f} s, {same})")


def _env_rate(venv, seconds: float, rng) -> float:
    import numpy as np

    n = venv.num_envs
    venv.reset()
    actions = np.zeros((n, 2))
    actions[:, 1] = 3.0
    for _ in range(5):  # warm-up
        venv.step(actions)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        actions[:, 0] = rng.uniform(-0.1, 0.1, n)
        venv.step(actions)
        steps += n
    return steps / (time.perf_counter() - start)


def _env_rates(args) -> None:
    import numba
    import numpy as np

    from f1tenth_h2h.envs.sharded_vec_env import ShardedVecEnv
    from f1tenth_h2h.envs.vec_env import H2HVecEnv
    from f1tenth_h2h.sim.simulator import SimConfig

    rng = np.random.default_rng(0)
    cores = os.cpu_count() or 1
    for threads in sorted({1, cores}):
        numba.set_num_threads(threads)
        venv = H2HVecEnv(args.track, args.envs, seed=0, sim_config=SimConfig(beam_stride=8, threads=threads))
        print(f"  H2HVecEnv {args.envs} worlds, {threads} numba thread(s): {_env_rate(venv, args.seconds, rng):9,.0f} steps/s")
    backends = ["process"] + (["ray"] if _has_ray() else [])
    for backend in backends:
        t = time.perf_counter()
        venv = ShardedVecEnv(args.track, args.envs, n_shards=args.shards, backend=backend, seed=0)
        start = time.perf_counter() - t
        rate = _env_rate(venv, args.seconds, rng)
        venv.close()
        print(f"  ShardedVecEnv {args.shards} x {args.envs // args.shards} worlds ({backend}): {rate:9,.0f} steps/s "
              f"(start-up {start:.1f} s)")


def _has_ray() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--track", default="procedural:3")
    p.add_argument("--scenarios", type=int, default=40)
    p.add_argument("--batch-size", type=int, default=10, help="scenarios per chunk for the parallel backends")
    p.add_argument("--beam-stride", type=int, default=8)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--shards", type=int, default=2)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--skip", choices=["eval", "env"], default=None)
    args = p.parse_args()
    print(f"{os.cpu_count()} cores; track {args.track}; timings are wall-clock on a possibly shared machine")
    if args.skip != "eval":
        _eval_rates(args)
    if args.skip != "env":
        _env_rates(args)


if __name__ == "__main__":
    main()
