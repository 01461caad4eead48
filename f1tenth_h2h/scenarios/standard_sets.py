"""The standard scenario-set files, made for any track (``f1tenth-h2h scenarios``).

Start positions depend on the lap length, so the tracks are loaded with
`f1tenth_h2h.track.load_track` and each file records the lengths it was laid out on.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from f1tenth_h2h import __version__
from f1tenth_h2h.scenarios.grids import SET_KINDS, procedural_set, standard_set
from f1tenth_h2h.scenarios.scenario_set import REPO_SETS_DIR
from f1tenth_h2h.track.lookup import is_track_path, load_track

PAPER_TRACKS = ("Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring")
NOVEL_TRACKS = PAPER_TRACKS[1:]
"""The paper trains on Austin and evaluates the unseen opponent on the other three."""
PROCEDURAL_SEEDS = tuple(range(10))
CREATED_WITH = f"f1tenth_h2h.scenarios.standard_sets (f1tenth_h2h {__version__})"


def track_length(name: str) -> float:
    """Centerline lap length of a track, m."""
    return float(load_track(name).length)


def make_standard_sets(
    track_names: Sequence[str], out_dir: str | os.PathLike = REPO_SETS_DIR, kinds: Sequence[str] = SET_KINDS, version: int = 1
) -> list[Path]:
    """Write ``<track>_<kind>_v<version>.json`` for each track and kind; returns the paths.

    A track given by folder path is recorded by its absolute path, which any env or
    `evaluate` accepts for the track loaded from that folder.
    """
    out = []
    for name in track_names:
        if is_track_path(name):  # scenarios record the absolute folder, so they load from any working directory
            name = str(Path(name).expanduser().resolve())
        length = track_length(name)
        for kind in kinds:
            s = standard_set(kind, name, length, version=version, created_with=CREATED_WITH)
            out.append(s.save(Path(out_dir) / f"{s.name}.json"))
    return out


def make_procedural_set(seeds: Sequence[int], out_dir: str | os.PathLike = REPO_SETS_DIR, version: int = 1) -> Path:
    """Write ``procedural_grid_v<version>.json``: 36 scenarios on each ``procedural:<seed>``."""
    lengths = {f"procedural:{k}": track_length(f"procedural:{k}") for k in seeds}
    s = procedural_set(lengths, version=version, created_with=CREATED_WITH)
    return s.save(Path(out_dir) / f"{s.name}.json")


def make_paper_sets(out_dir: str | os.PathLike = REPO_SETS_DIR) -> list[Path]:
    """The shipped files: four grids, three unseen-opponent sets, the procedural set."""
    paths = make_standard_sets(PAPER_TRACKS, out_dir, kinds=("grid",))
    paths += make_standard_sets(NOVEL_TRACKS, out_dir, kinds=("ftg",))
    paths.append(make_procedural_set(PROCEDURAL_SEEDS, out_dir))
    return paths
