"""LiDAR beam layouts: one formula for the simulator and for agents (numpy only, no numba)."""
from __future__ import annotations

import numpy as np

LAYOUTS = ("circle", "gym")


def layout_angles(n_beams: int, fov: float, layout: str) -> np.ndarray:
    """``(n_beams,)`` body-frame beam angles, rad, increasing (counter-clockwise, 0 = forward).

    ``"circle"``: ``-fov/2 + i·fov/n`` (``-π + i·2π/n`` for a full circle: beam ``n/2``
    looks forward, beam 0 backward). ``"gym"``: ``-fov/2 + i·fov/(n-1)``, the F1TENTH gym's.
    Raises ValueError for an unknown layout.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"unknown LiDAR layout {layout!r}; expected one of {LAYOUTS}")
    step = fov / (n_beams if layout == "circle" else max(n_beams - 1, 1))
    return -0.5 * fov + np.arange(n_beams, dtype=np.float64) * step
