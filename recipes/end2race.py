"""The End2Race paper, end to end: demonstrations → BC → ablation → PPO → tables and figures.

    python recipes/end2race.py                                                      # quick preset, runs/end2race_quick
    python recipes/end2race.py --preset paper --device cuda --workers 16 --out runs/paper
    python recipes/end2race.py --stages bc ppo                                      # some stages only
    python recipes/end2race.py --preset smoke --out /tmp/smoke                      # seconds: every stage, tiny

Each stage resumes inside the run folder: rerun the same command after an interruption
and finished work (demonstration shards, BC epochs, PPO iterations, evaluated table cells)
is kept. The stages alone: recipes/collect_demos.py, recipes/train_bc.py,
recipes/finetune_ppo.py, and `recipes/end2race.py --stages evaluate` for the tables.
What each preset does: f1tenth_h2h/training/pipeline.py (``PRESETS``).

The four paper tracks are downloaded into the per-user cache on first use (GPL-3.0 data,
not shipped); offline, point F1TENTH_H2H_TRACKS at a folder of track folders. Every
track the run needs is checked before the first stage starts.
"""
from __future__ import annotations

import argparse
import sys
import time

from f1tenth_h2h.errors import F1TenthH2HError
from f1tenth_h2h.training.pipeline import PRESETS, STAGES, run_pipeline


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n", 2)[2])
    p.add_argument("--preset", choices=list(PRESETS), default="quick", help="scale of every stage (default: quick)")
    p.add_argument("--out", default=None, help="run folder (default: runs/end2race_<preset>)")
    p.add_argument("--stages", nargs="+", choices=STAGES, default=list(STAGES), help="stages to run (default: all)")
    p.add_argument("--device", default="auto", help="torch device for BC and PPO: auto, cpu, cuda (default: auto)")
    p.add_argument("--workers", type=int, default=2, help="processes for demonstrations and evaluation")
    p.add_argument("--backend", choices=["local", "process", "ray"], default=None,
                   help="where evaluation chunks run (default: a process pool of --workers)")
    p.add_argument("--compare", default=None,
                   help="another run folder (e.g. of --preset quick_paper) whose BC and PPO policies join the "
                        "tables as the paper method's rows")
    args = p.parse_args()
    out = args.out or f"runs/end2race_{args.preset}"
    print(f"[end2race] preset {args.preset!r} ({PRESETS[args.preset].description}) -> {out}", flush=True)
    start = time.time()
    try:
        record = run_pipeline(args.preset, out, stages=args.stages, workers=args.workers, device=args.device,
                              backend=args.backend, compare=args.compare)
    except F1TenthH2HError as err:  # a missing track, a bad run folder: the message says what to do
        print(f"[end2race] error: {err}", file=sys.stderr)
        return 2
    print(f"[end2race] done in {time.time() - start:.0f} s; stage times: "
          + ", ".join(f"{k} {v['seconds']:.0f} s" for k, v in record["stages"].items()))
    if "evaluate" in record["stages"]:
        print(f"[end2race] results: {record['stages']['evaluate']['summary']['results']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
