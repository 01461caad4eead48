"""Tracks: map files, lookup + download cache, procedural layouts, centerline geometry.

Names other than :class:`Track` are imported on first use, so ``import f1tenth_h2h``
loads neither scipy, shapely nor numba.

>>> from f1tenth_h2h.track import load_track
>>> load_track("procedural:0").name
'procedural:0'
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from f1tenth_h2h._lazy import lazy_attributes

from f1tenth_h2h.track.track import Track

if TYPE_CHECKING:
    from f1tenth_h2h.track.geometry import ClosedCurve
    from f1tenth_h2h.track.lookup import download_tracks, list_tracks, load_track
    from f1tenth_h2h.track.occupancy import OccupancyMap
    from f1tenth_h2h.track.procedural import generate_procedural_track
    from f1tenth_h2h.track.reference import ReferenceLine

_LAZY = {
    "load_track": "f1tenth_h2h.track.lookup",
    "list_tracks": "f1tenth_h2h.track.lookup",
    "download_tracks": "f1tenth_h2h.track.lookup",
    "generate_procedural_track": "f1tenth_h2h.track.procedural",
    "OccupancyMap": "f1tenth_h2h.track.occupancy",
    "ClosedCurve": "f1tenth_h2h.track.geometry",
    "ReferenceLine": "f1tenth_h2h.track.reference",
}

__all__ = ["Track", *_LAZY]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
