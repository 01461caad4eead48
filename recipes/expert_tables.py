"""The expert's tables: timed trials and head-to-head on the four paper tracks (issue 4 §3).

    F1TENTH_H2H_TRACKS=../shared/tracks python recipes/expert_tables.py --out results/expert [--limit 72]

Writes timed_trials, head_to_head and unseen_opponent tables (.csv, .md, .json) and per-scenario
records, each row beside the paper's figures for its expert (F1TENTH gym).
"""
from __future__ import annotations

import argparse
import platform
import time

import f1tenth_h2h
from f1tenth_h2h.evaluation.tables import (
    PAPER_TRACKS,
    head_to_head_table,
    timed_trial_table,
    unseen_opponent_table,
    write_table,
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--agent", default="lattice", help="agent spec (default: the lattice expert)")
    p.add_argument("--paper", default="expert", choices=["expert", "bc", "ppo"], help="paper rows to compare with")
    p.add_argument("--tracks", nargs="+", default=list(PAPER_TRACKS))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--limit", type=int, default=0, help="seeded subset of each 720 grid (0 = all)")
    p.add_argument("--out", default="results/expert")
    p.add_argument("--skip-timed", action="store_true")
    p.add_argument("--skip-grid", action="store_true")
    p.add_argument("--skip-unseen", action="store_true", help="skip the unseen Follow-the-Gap opponent table")
    args = p.parse_args()
    meta = {"agent": args.agent, "package": f1tenth_h2h.__version__, "python": platform.python_version(),
            "limit": args.limit, "workers": args.workers, "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    if not args.skip_timed:
        rows = timed_trial_table(args.agent, args.tracks, paper=args.paper)
        print("Timed trials (one lap from a standing start)\n" + write_table(rows, args.out, "timed_trials", meta))
    if not args.skip_grid:
        rows = head_to_head_table(args.agent, args.tracks, paper=args.paper, workers=args.workers,
                                  limit=args.limit, out_dir=args.out)
        print("\nHead-to-head (720-scenario grids)\n" + write_table(rows, args.out, "head_to_head", meta))
    if not args.skip_unseen:
        rows = unseen_opponent_table(args.agent, paper=args.paper, workers=args.workers, limit=args.limit,
                                     out_dir=args.out)
        print("\nUnseen Follow-the-Gap opponent (240 scenarios per novel track)\n"
              + write_table(rows, args.out, "unseen_opponent", meta))


if __name__ == "__main__":
    main()
