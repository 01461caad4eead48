"""Time the demonstration collection (issue 4 §4; target: 720 Austin demos in ≤ 3 min).

    F1TENTH_H2H_TRACKS=/work/shared/tracks python benchmarks/demo_collection.py \
        [--expert lattice] [--workers 2] [--limit 0] [--set austin_grid_v1]

Prints the wall time of `collect_demonstrations` into a fresh folder (worker start-up
and numba cache loading included), steps/s, the dataset's size on disk, a linear
scale-up to the full set when ``--limit`` picks a subset, and the expert's own cost
per step, measured in this process over one chunk (its ``ego_actions`` calls timed).
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time


def expert_cost(expert: str, scenarios, chunk_size: int, beam_stride: int) -> tuple[float, float, int]:
    """Seconds per batched expert call, per world-step, and chunk steps, over one warm chunk."""
    from f1tenth_h2h.evaluation import head_to_head as h2h
    from f1tenth_h2h.sim.simulator import SimConfig

    cfg = SimConfig(beam_stride=beam_stride)
    chunk = list(scenarios)[:chunk_size]
    h2h.run_chunk(expert, chunk[:2], cfg)  # warm-up: numba compile / cache load, track load
    real, spent, calls, rows = h2h.ego_actions, [0.0], [0], [0]

    def timed(agents, obs):
        t0 = time.perf_counter()
        out = real(agents, obs)
        spent[0] += time.perf_counter() - t0
        calls[0] += 1
        rows[0] += len(out)
        return out

    h2h.ego_actions = timed
    try:
        t0 = time.perf_counter()
        h2h.run_chunk(expert, chunk, cfg)
        chunk_s = time.perf_counter() - t0
    finally:
        h2h.ego_actions = real
    print(f"one chunk of {len(chunk)} in-process: {chunk_s:.2f} s, expert share {spent[0] / chunk_s:.0%}")
    return spent[0] / calls[0], spent[0] / rows[0], calls[0]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    default_set = "austin_grid_v1" if os.environ.get("F1TENTH_H2H_TRACKS") else "procedural_grid_v1"
    p.add_argument("--set", default=default_set)
    p.add_argument("--expert", default="lattice")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--chunk-size", type=int, default=40)
    p.add_argument("--beam-stride", type=int, default=8)
    p.add_argument("--limit", type=int, default=0, help="collect a subset of this many (0 = all)")
    p.add_argument("--out", default=None, help="dataset folder (default: a temporary one, removed)")
    args = p.parse_args()

    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.training import DemonstrationDataset, collect_demonstrations

    full = load_scenario_set(args.set)
    scenarios = full.subset(args.limit, seed=0) if args.limit else full
    print(f"{args.set}: {len(scenarios)} of {len(full)} scenarios, expert {args.expert!r}, "
          f"workers {args.workers}, chunk {args.chunk_size}, beam_stride {args.beam_stride}, cores {os.cpu_count()}")
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or os.path.join(tmp, "demos")
        t0 = time.perf_counter()
        collect_demonstrations(scenarios, out, expert=args.expert, workers=args.workers,
                               chunk_size=args.chunk_size, beam_stride=args.beam_stride, progress=True)
        wall = time.perf_counter() - t0
        ds = DemonstrationDataset(out)
        s = ds.summary()
        loop = sum(sh["loop_s"] for sh in ds.index["shards"])
    print(f"total {wall:.1f} s for {s['episodes']} episodes, {s['steps']} steps: {s['steps'] / wall:,.0f} steps/s "
          f"(worker stepping loops alone: {s['steps'] / loop:,.0f} steps/s per worker)")
    print(f"outcomes: overtake {s['overtake']}, follow {s['follow']}, collision {s['collision']}, "
          f"opponent_fault {s['opponent_fault']}")
    print(f"size on disk: {s['size_bytes'] / 2**20:.1f} MiB ({s['size_bytes'] / s['steps']:.0f} B/step)")
    if len(scenarios) < len(full):
        print(f"scale-up to {len(full)} scenarios: ~{wall * len(full) / len(scenarios):.0f} s, "
              f"~{s['size_bytes'] / 2**20 * len(full) / len(scenarios):.0f} MiB")
    per_call, per_row, calls = expert_cost(args.expert, scenarios, args.chunk_size, args.beam_stride)
    print(f"expert cost: {per_call * 1e3:.2f} ms per batched call, {per_row * 1e6:.0f} µs per world-step "
          f"({calls} calls)")


if __name__ == "__main__":
    main()
