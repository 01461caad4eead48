"""Ego steps per second of `H2HVecEnv` with a Pure Pursuit opponent (issue: envs §4).

    python benchmarks/vecenv_throughput.py [--track Austin] [--envs 16 64 256] [--threads 1]

The VecEnv view is End2Race's (180 beams + speed); the ego sends random steering
around a constant speed, so episodes end (crash or time-out) and auto-reset as in
training. Scenarios: paper-style random ones on the track.
"""
from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--track", default="Austin" if os.environ.get("F1TENTH_H2H_TRACKS") else "procedural:0")
    p.add_argument("--envs", type=int, nargs="+", default=[16, 64, 256])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--threads", type=int, default=1, help="numba threads (the target is for one core)")
    args = p.parse_args()
    import numba
    import numpy as np

    numba.set_num_threads(args.threads)
    from f1tenth_h2h.envs.vec_env import H2HVecEnv
    from f1tenth_h2h.sim.simulator import SimConfig

    print(f"track {args.track}, numba threads {args.threads}, opponent pure_pursuit, view end2race (180 beams)")
    rng = np.random.default_rng(0)
    for n in args.envs:
        venv = H2HVecEnv(args.track, n_envs=n, seed=0, sim_config=SimConfig(beam_stride=8, threads=args.threads))
        venv.reset()
        actions = np.zeros((n, 2))
        actions[:, 1] = 3.0
        venv.step(actions)  # warm-up
        steps, episodes, start = 0, 0, time.perf_counter()
        while time.perf_counter() - start < args.seconds:
            actions[:, 0] = rng.uniform(-0.1, 0.1, n)
            _, _, dones, _ = venv.step(actions)
            steps += n
            episodes += int(dones.sum())
        rate = steps / (time.perf_counter() - start)
        print(f"  {n:4d} envs  {rate:10,.0f} ego steps/s  ({episodes} episodes ended)")


if __name__ == "__main__":
    main()
