"""Behaviour-cloning throughput: whole episodes against truncated-BPTT windows, samples per second.

    python benchmarks/bc_throughput.py [--episodes 64] [--steps 320] [--batch 8] [--chunk 80]
                                       [--burn-in 40] [--threads 2] [--repeats 2]

Trains the paper's 850,556-parameter GRU for one pass over ``episodes`` synthetic
320-step episodes (random scans and targets: the cost does not depend on them), first in
batches of ``batch`` whole episodes (the quick preset's BC), then in windows of ``chunk``
steps with a ``burn_in`` (`f1tenth_h2h.training.windows`), ``batch × steps / chunk``
windows a batch so that both take the same number of optimiser steps of the same size.
Prints the best of ``repeats`` passes of each.
"""
from __future__ import annotations

import argparse
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--steps", type=int, default=320, help="steps per episode")
    p.add_argument("--batch", type=int, default=8, help="whole episodes per optimiser step")
    p.add_argument("--chunk", type=int, default=80, help="window length, steps")
    p.add_argument("--burn-in", type=int, default=40, help="steps run without gradients before a window")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()

    import numpy as np
    import torch

    from f1tenth_h2h.policies.network import End2RaceNet
    from f1tenth_h2h.training import bc

    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    arrays = (torch.rand(args.episodes, args.steps, 181, generator=g) * 10.0,
              torch.rand(args.episodes, args.steps, 2, generator=g), torch.ones(args.episodes, args.steps))
    samples = args.episodes * args.steps
    windows = args.batch * args.steps // args.chunk
    config = bc.BCConfig(batch_size=windows, chunk_steps=args.chunk, burn_in=args.burn_in, device="cpu")
    print(f"{args.episodes} episodes x {args.steps} steps, torch on {args.threads} threads; "
          f"{samples // (args.batch * args.steps)} optimiser steps of {args.batch * args.steps} samples a pass")
    for name, run in (
            (f"whole episodes, {args.batch} a batch", lambda net, opt: bc._run_epoch(
                net, arrays, np.arange(args.episodes), args.batch, torch.device("cpu"), 0.05, opt, 1.0)),
            (f"windows of {args.chunk} + {args.burn_in} burn-in, {windows} a batch", lambda net, opt: bc._run_window_epoch(
                net, arrays, np.arange(args.episodes), config, torch.device("cpu"), opt, 1))):
        torch.manual_seed(0)
        net = End2RaceNet().train()
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        best = min(_timed(run, net, opt) for _ in range(args.repeats))
        print(f"{name:48s} {samples / best:9,.0f} samples/s  ({best:.1f} s a pass)")


def _timed(run, net, opt) -> float:
    t0 = time.perf_counter()
    run(net, opt)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
