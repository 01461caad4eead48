"""Uniform spatial hash of wall segments, so a scan or a footprint test reads one cell.

Each cell lists *every* segment that comes within ``reach`` of any point of the cell
(a conservative superset: distance to the cell centre ≤ reach + half the cell diagonal).
A query therefore needs no neighbour search and no de-duplication: a sensor anywhere
in the cell finds all segments within ``reach`` in that cell's list.

`SegmentGrid` keeps two such tables over the same segments:

* ``sensor`` (coarse cells, ``reach`` = the LiDAR range) for scans,
* ``contact`` (fine cells, small reach ≥ a car's half diagonal) for collisions.

Both are plain arrays in NamedTuples, so numba kernels take them as arguments.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from f1tenth_h2h.errors import SimulationError

MAX_CELLS = 20_000_000
"""Refuse grids larger than this (a typo in units, not a real track)."""


class CellTable(NamedTuple):
    """One uniform grid: cell ``(ix, iy)`` (flat ``iy * nx + ix``) lists
    ``items[start[c]:start[c + 1]]``, the indices of every segment within ``reach``
    of the cell. Points outside the grid are farther than ``reach`` from every segment."""

    x0: float
    y0: float
    cell_size: float
    nx: int
    ny: int
    reach: float
    start: np.ndarray  # (nx * ny + 1,) int64
    items: np.ndarray  # (K,) int32


class SegmentGrid(NamedTuple):
    """Wall segments with a coarse table for scans and a fine one for collisions.

    Attributes:
        segments: ``(M, 4)`` float64 ``[x0, y0, x1, y1]`` (zero-length ones dropped).
        sensor: table with ``reach`` = the largest LiDAR range it serves.
        one_sided: ``(M,)`` bool; True where the segment is known to have occupied space
            on its left (it is stored in that direction), so a sensor in free space can
            only see it from the right: scans skip it from the left (back-face culling,
            about half the work on a traced map). All False without an occupancy grid.
        sensor: table with ``reach`` = the largest LiDAR range it serves.
        contact: table with ``reach`` ≥ the half diagonal of the cars it serves.
    """

    segments: np.ndarray
    one_sided: np.ndarray  # (M,) bool: occupied on the left of (x0,y0)→(x1,y1), seen from the right only
    sensor: CellTable
    contact: CellTable

    @classmethod
    def build(
        cls,
        segments: np.ndarray,
        reach: float = 10.0,
        cell_size: float = 2.0,
        contact_reach: float = 0.5,
        contact_cell_size: float = 0.5,
        occupancy: tuple[np.ndarray, float, tuple[float, float]] | None = None,
    ) -> "SegmentGrid":
        """Index ``(M, 4)`` segments (m).

        Args:
            segments: ``(M, 4)`` ``[x0, y0, x1, y1]`` in world metres.
            reach: LiDAR range the ``sensor`` table serves (scans with a larger
                ``range_max`` still work, by visiting every segment).
            cell_size: ``sensor`` cell edge (m); larger cells save memory and cost a
                few more segments per scan.
            contact_reach: distance served by the ``contact`` table; must cover a
                car's half diagonal (0.33 m for 0.58 × 0.31), else collisions fall
                back to the ``sensor`` table.
            contact_cell_size: ``contact`` cell edge (m).
            occupancy: optional ``(occupied (H, W) bool, resolution, origin (x, y))``
                (row 0 at the bottom). Each segment is probed on both sides; where one
                side is occupied and the other free along its whole length it is turned
                to have occupied space on its left and marked `one_sided`. Exact for
                sensors in free space; a car inside a wall may see through it.
        """
        seg = np.asarray(segments, dtype=np.float64)
        if seg.ndim != 2 or seg.shape[1] != 4:
            raise SimulationError(f"segments must have shape (M, 4) [x0, y0, x1, y1], got {seg.shape}")
        if not np.all(np.isfinite(seg)):
            raise SimulationError(f"segments must be finite; row {int(np.argwhere(~np.isfinite(seg))[0, 0])} is not")
        for name, value in (("reach", reach), ("cell_size", cell_size),
                            ("contact_reach", contact_reach), ("contact_cell_size", contact_cell_size)):
            if not (np.isfinite(value) and value > 0):
                raise SimulationError(f"{name} must be a positive number of metres, got {value}")
        keep = (seg[:, 0] != seg[:, 2]) | (seg[:, 1] != seg[:, 3])
        seg = np.ascontiguousarray(seg[keep])
        one_sided = np.zeros(len(seg), dtype=np.bool_)
        if occupancy is not None:
            seg, one_sided = orient_segments(seg, *occupancy)
        return cls(seg, one_sided, _table(seg, one_sided, float(reach), float(cell_size), True),
                   _table(seg, one_sided, float(contact_reach), float(contact_cell_size), False))

    def near(self, x: float, y: float, table: str = "sensor") -> np.ndarray:
        """Indices of the segments listed for point ``(x, y)`` (a superset of those within reach)."""
        t = getattr(self, table)
        start, end = cell_range(t, float(x), float(y))
        return t.items[start:end].copy()


def orient_segments(
    segments: np.ndarray, occupied: np.ndarray, resolution: float, origin: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Turn segments to have occupied space on their left; ``(segments, one_sided)``.

    Probes at 1/4, 1/2 and 3/4 of each segment, half a cell to each side; a segment is
    one-sided only when all three probes agree (occupied one side, free the other).
    """
    occ = np.asarray(occupied, dtype=bool)
    if occ.ndim != 2:
        raise SimulationError(f"occupancy grid must be 2-D (H, W), got shape {occ.shape}")
    res = float(resolution)
    ox, oy = float(origin[0]), float(origin[1])
    seg = segments.copy()
    a, b = seg[:, :2], seg[:, 2:]
    e = b - a
    normal = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]

    def occupied_at(p: np.ndarray) -> np.ndarray:
        col = np.floor((p[:, 0] - ox) / res)
        row = np.floor((p[:, 1] - oy) / res)
        inside = (row >= 0) & (row < occ.shape[0]) & (col >= 0) & (col < occ.shape[1])
        return np.where(inside, occ[np.where(inside, row, 0).astype(np.intp),
                                    np.where(inside, col, 0).astype(np.intp)], True)

    left_occ = np.ones(len(seg), dtype=bool)
    right_occ = np.ones(len(seg), dtype=bool)
    left_free = np.ones(len(seg), dtype=bool)
    right_free = np.ones(len(seg), dtype=bool)
    for f in (0.25, 0.5, 0.75):
        p = a + f * e
        lo, ro = occupied_at(p + 0.5 * res * normal), occupied_at(p - 0.5 * res * normal)
        left_occ &= lo
        right_occ &= ro
        left_free &= ~lo
        right_free &= ~ro
    flip = right_occ & left_free
    seg[flip] = seg[flip][:, [2, 3, 0, 1]]
    return np.ascontiguousarray(seg), (left_occ & right_free) | flip


def _table(seg: np.ndarray, one_sided: np.ndarray, reach: float, cell: float, cull: bool) -> CellTable:
    """With ``cull``, a one-sided segment is left out of the cells lying wholly on its
    occupied side: no sensor there could see its front (the scan would skip it anyway)."""
    if seg.shape[0] == 0:
        return CellTable(0.0, 0.0, cell, 1, 1, reach, np.zeros(2, np.int64), np.zeros(0, np.int32))
    x0 = float(min(seg[:, 0].min(), seg[:, 2].min())) - reach
    y0 = float(min(seg[:, 1].min(), seg[:, 3].min())) - reach
    x1 = float(max(seg[:, 0].max(), seg[:, 2].max())) + reach
    y1 = float(max(seg[:, 1].max(), seg[:, 3].max())) + reach
    nx = int(math.floor((x1 - x0) / cell)) + 1
    ny = int(math.floor((y1 - y0) / cell)) + 1
    if nx * ny > MAX_CELLS:
        raise SimulationError(
            f"segment grid would have {nx}×{ny} cells (extent {x1 - x0:.0f}×{y1 - y0:.0f} m at "
            f"cell_size={cell}); are the segments in metres?"
        )
    counts = np.zeros(nx * ny + 1, np.int64)
    _fill(seg, one_sided, cull, x0, y0, cell, nx, ny, reach, counts, np.zeros(0, np.int32), False)
    start = np.zeros(nx * ny + 1, np.int64)
    np.cumsum(counts[:-1], out=start[1:])
    items = np.empty(int(start[-1]), np.int32)
    _fill(seg, one_sided, cull, x0, y0, cell, nx, ny, reach, start.copy(), items, True)
    return CellTable(x0, y0, cell, nx, ny, reach, start, items)


@nb.njit(cache=True)
def _fill(seg, one_sided, cull, x0, y0, cell, nx, ny, reach, cursor, items, write):
    """Pass 1 (``write=False``): count per cell into ``cursor``; pass 2: write items."""
    pad = reach + 0.5 * math.sqrt(2.0) * cell
    pad2 = pad * pad
    for j in range(seg.shape[0]):
        ax, ay, bx, by = seg[j, 0], seg[j, 1], seg[j, 2], seg[j, 3]
        ix0 = max(int(math.floor((min(ax, bx) - pad - x0) / cell)), 0)
        ix1 = min(int(math.floor((max(ax, bx) + pad - x0) / cell)), nx - 1)
        iy0 = max(int(math.floor((min(ay, by) - pad - y0) / cell)), 0)
        iy1 = min(int(math.floor((max(ay, by) + pad - y0) / cell)), ny - 1)
        for iy in range(iy0, iy1 + 1):
            cy = y0 + (iy + 0.5) * cell
            for ix in range(ix0, ix1 + 1):
                cx = x0 + (ix + 0.5) * cell
                if cull and one_sided[j] and _left_of(ax, ay, bx, by, cx, cy, 0.5 * cell):
                    continue
                if point_segment_dist2(cx, cy, ax, ay, bx, by) <= pad2:
                    c = iy * nx + ix
                    if write:
                        items[cursor[c]] = j
                        cursor[c] += 1
                    else:
                        cursor[c] += 1


@nb.njit(cache=True)
def _left_of(ax, ay, bx, by, cx, cy, h):
    """Whether the whole square of half-size ``h`` at ``(cx, cy)`` lies strictly left of line a→b."""
    ex, ey = bx - ax, by - ay
    for sx in (-h, h):
        for sy in (-h, h):
            if ex * (cy + sy - ay) - ey * (cx + sx - ax) <= 0.0:
                return False
    return True


@nb.njit(cache=True, inline="always")
def point_segment_dist2(px, py, ax, ay, bx, by):
    """Squared distance from point p to segment ab."""
    ex, ey = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    ee = ex * ex + ey * ey
    s = 0.0
    if ee > 0.0:
        s = min(max((wx * ex + wy * ey) / ee, 0.0), 1.0)
    dx, dy = wx - s * ex, wy - s * ey
    return dx * dx + dy * dy


@nb.njit(cache=True, inline="always")
def cell_range(table, x, y):
    """``(start, end)`` into ``table.items`` for point ``(x, y)``; empty outside the grid."""
    fx = (x - table.x0) / table.cell_size
    fy = (y - table.y0) / table.cell_size
    if not (fx >= 0.0 and fy >= 0.0 and fx < table.nx and fy < table.ny):  # also rejects NaN
        return 0, 0
    c = int(fy) * table.nx + int(fx)
    return table.start[c], table.start[c + 1]
