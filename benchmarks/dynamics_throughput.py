"""Microseconds per `step_worlds` call (5 substeps of 5 ms) for 1, 16 and 256 worlds.

Run: ``python benchmarks/dynamics_throughput.py [--repeats 2000]``. Numba compiles
during the warm-up, outside the timing. ``step_worlds`` includes the input checks;
``kernel`` is `step_worlds_kernel` (no checks); ``serial``/``parallel`` force one
compiled loop, to check the threshold `dynamics.PARALLEL_DYNAMICS_MIN_WORLDS`.
"""
from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from f1tenth_h2h.sim import dynamics as d
from f1tenth_h2h.sim.params import randomize_params


def _setup(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    state = np.zeros((n, 2, d.STATE_DIM))
    state[..., d.V] = rng.uniform(0.0, 8.0, (n, 2))
    targets = np.stack([rng.uniform(-0.4, 0.4, (n, 2)), rng.uniform(0.0, 10.0, (n, 2))], -1)
    params = randomize_params(rng, n, scale=0.1)
    return state, targets, params, d.make_steer_buffer(n, 2), np.zeros((n, 2))


def _time(fn, args, repeats: int) -> float:
    for _ in range(20):
        fn(*args)
    best = float("inf")
    for _ in range(5):  # best of 5 batches, to dodge scheduler noise
        t0 = time.perf_counter()
        for _ in range(repeats // 5):
            fn(*args)
        best = min(best, (time.perf_counter() - t0) / (repeats // 5))
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args()
    print(f"numba {numba.__version__}, {numba.get_num_threads()} threads; 5 substeps x 5 ms, RK4")
    header = ("worlds", "step_worlds", "kernel", "serial", "parallel")
    print(" ".join(f"{h:>{w}}" for h, w in zip(header, (6, 12, 9, 9, 9))) + "  (us/call)")
    for n in (1, 16, 256):
        state, targets, params, buf, lat = _setup(n)
        common = (state, targets, params, buf, 2, 0.005, 5, False, lat)
        row = [_time(d.step_worlds, common, args.repeats),
               _time(d.step_worlds_kernel, common, args.repeats),
               _time(d._step_serial, common, args.repeats),
               _time(d._step_parallel, common, args.repeats)]
        print(f"{n:>6} " + " ".join(f"{t:>{w}.1f}" for t, w in zip(row, (12, 9, 9, 9))))


if __name__ == "__main__":
    main()
