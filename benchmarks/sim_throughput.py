"""Two-car control steps per second of the batched simulator (issue: Foundation §5).

    python benchmarks/sim_throughput.py [--track Austin] [--seconds 3] [--threads 2]

40 Hz control with 5 RK4 physics substeps, both cars scanning (1440 beams, then the
180-beam view), collisions on; 1, 16 and 256 worlds; then µs per single scan.
"""
from __future__ import annotations

import argparse
import os


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--track", default=os.environ.get("BENCH_TRACK", "Austin" if os.environ.get("F1TENTH_H2H_TRACKS") else "procedural:0"))
    p.add_argument("--worlds", type=int, nargs="+", default=[1, 16, 256])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--threads", type=int, default=None, help="numba threads (default: all cores)")
    args = p.parse_args()
    if args.threads:
        import numba

        numba.set_num_threads(args.threads)
    import numba

    from f1tenth_h2h.sim.benchmark import run_benchmark

    print(f"numba threads: {numba.get_num_threads()}, cores: {os.cpu_count()}")
    run_benchmark(track=args.track, worlds=args.worlds, seconds=args.seconds)


if __name__ == "__main__":
    main()
