"""Batched F1TENTH physics: single-track dynamics, LiDAR, collisions. No gym or torch here.

>>> from f1tenth_h2h.sim import SimConfig
>>> SimConfig(beam_stride=8).n_beams
180
"""
from __future__ import annotations

from f1tenth_h2h._lazy import lazy_attributes

_LAZY = {
    "SimConfig": "f1tenth_h2h.sim.simulator",
    "Simulator": "f1tenth_h2h.sim.simulator",
    "LidarConfig": "f1tenth_h2h.sim.lidar",
    "VehicleParams": "f1tenth_h2h.sim.params",
}

__all__ = list(_LAZY)

__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
