"""Tracks: map files, lookup + download cache, procedural layouts, centerline geometry.

Names other than :class:`Track` are imported on first use, so ``import f1tenth_h2h``
loads neither scipy, shapely nor numba.

>>> from f1tenth_h2h.track import load_track
>>> load_track("procedural:0").name
'procedural:0'
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from f1tenth_h2h.track.track import Track

if TYPE_CHECKING:
    from f1tenth_h2h.track.geometry import ClosedCurve
    from f1tenth_h2h.track.lookup import download_tracks, list_tracks, load_track
    from f1tenth_h2h.track.occupancy import OccupancyMap
    from f1tenth_h2h.track.procedural import generate_procedural_track
    from f1tenth_h2h.track.reference import ReferenceLine

_LAZY = {
    "load_track": "lookup",
    "list_tracks": "lookup",
    "download_tracks": "lookup",
    "generate_procedural_track": "procedural",
    "OccupancyMap": "occupancy",
    "ClosedCurve": "geometry",
    "ReferenceLine": "reference",
}

__all__ = ["Track", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module = importlib.import_module(f"f1tenth_h2h.track.{_LAZY[name]}")
        value = getattr(module, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'f1tenth_h2h.track' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
