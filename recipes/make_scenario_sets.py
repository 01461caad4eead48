"""Make the scenario-set JSON files for any track.

    python recipes/make_scenario_sets.py                       # the shipped sets -> scenario_sets/
    python recipes/make_scenario_sets.py --tracks MyTrack --out my_sets/   # grid + ftg for MyTrack
    python recipes/make_scenario_sets.py --procedural 0-9 --tracks        # only the procedural set

The start positions depend on the lap length, so the tracks are loaded
(``f1tenth_h2h.track.load_track``; paper tracks need ``F1TENTH_H2H_TRACKS`` or the
download cache) and each file records the lengths it was laid out on.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from f1tenth_h2h.scenarios.grids import SET_KINDS
from f1tenth_h2h.scenarios.scenario_set import REPO_SETS_DIR
from f1tenth_h2h.scenarios.standard_sets import make_paper_sets, make_procedural_set, make_standard_sets


def _seed_range(text: str) -> list[int]:
    """``"0-9"`` or ``"0,3,5"`` -> list of seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        seeds += list(range(int(lo), int(hi or lo) + 1))
    return seeds


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tracks", nargs="*", default=None,
                   help="track names (default: the shipped paper sets); give it empty to skip")
    p.add_argument("--kinds", nargs="+", default=list(SET_KINDS), choices=SET_KINDS,
                   help="grid = paper grid (720/track), ftg = unseen Follow-the-Gap opponent (240/track)")
    p.add_argument("--procedural", type=_seed_range, default=None, metavar="SEEDS",
                   help='procedural track seeds for procedural_grid_v<version>.json, e.g. "0-9"')
    p.add_argument("--out", type=Path, default=REPO_SETS_DIR, help="output folder")
    p.add_argument("--version", type=int, default=1, help="set version (in the file name and the file)")
    args = p.parse_args(argv)

    if args.tracks is None and args.procedural is None:
        paths = make_paper_sets(args.out)
    else:
        paths = make_standard_sets(args.tracks or [], args.out, args.kinds, args.version)
        if args.procedural:
            paths.append(make_procedural_set(args.procedural, args.out, args.version))
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
