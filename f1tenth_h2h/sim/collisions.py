"""Car footprints, car–wall and car–car collision tests (batched, numba).

A car is a ``length × width`` rectangle centred on its reference point and aligned
with its yaw. It hits a wall when any part of the footprint is in occupied space: a
wall segment touches the rectangle (edge crossing, or a segment inside it), or the
centre lies in an occupied cell (a car entirely inside a wall crosses no segment).
Touching counts as a collision, within `TOUCH_TOL` metres.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.sim.segment_grid import CellTable, SegmentGrid, cell_range

TOUCH_TOL = 1e-9
"""Shapes closer than this (m) are touching, so round-off cannot hide a contact."""


@nb.njit(cache=True, parallel=True)
def car_corners(poses, dims, out):
    """Footprint corners, counter-clockwise from rear-right, in place.

    Args:
        poses: ``(N, 2, 3)`` ``(x, y, yaw)`` (m, rad).
        dims: ``(N, 2, 2)`` ``(length, width)`` (m).
        out: ``(N, 2, 4, 2)`` float64: rear-right, front-right, front-left, rear-left.
    """
    for i in nb.prange(poses.shape[0]):
        for k in range(2):
            x, y, yaw = poses[i, k, 0], poses[i, k, 1], poses[i, k, 2]
            hl, hw = 0.5 * dims[i, k, 0], 0.5 * dims[i, k, 1]
            c, s = math.cos(yaw), math.sin(yaw)
            for m in range(4):
                lx = hl if m == 1 or m == 2 else -hl
                ly = hw if m >= 2 else -hw
                out[i, k, m, 0] = x + c * lx - s * ly
                out[i, k, m, 1] = y + s * lx + c * ly


def wall_collisions(
    poses: np.ndarray,
    corners: np.ndarray,
    grid: SegmentGrid,
    occupied: np.ndarray,
    resolution: float,
    origin: np.ndarray,
    out: np.ndarray,
) -> np.ndarray:
    """Car–wall contact per car, in place.

    Args:
        poses: ``(N, 2, 3)`` ``(x, y, yaw)``; the centre ``(x, y)`` is tested against
            the occupancy grid.
        corners: ``(N, 2, 4, 2)`` footprints from `car_corners`.
        grid: the wall `SegmentGrid` (its ``contact`` table; cars wider than its
            reach fall back to the ``sensor`` table, then to every segment).
        occupied: ``(H, W)`` bool, row 0 at ``origin[1]`` (outside the grid = occupied).
        resolution: metres per cell.
        origin: world ``(x, y)`` of the grid's lower-left corner.
        out: ``(N, 2)`` bool, set True where the car touches a wall.
    """
    n = poses.shape[0]
    if poses.shape != (n, 2, 3) or corners.shape != (n, 2, 4, 2) or out.shape != (n, 2):
        raise SimulationError(
            f"wall_collisions expects poses (N, 2, 3), corners (N, 2, 4, 2), out (N, 2); "
            f"got {poses.shape}, {corners.shape}, {out.shape}"
        )
    if occupied.ndim != 2 or occupied.dtype != np.bool_:
        raise SimulationError(f"occupied must be a 2-D bool array, got {occupied.dtype} {occupied.shape}")
    # numba's parallel loops take arrays and scalars only: pass the tuples' fields flat
    _wall_kernel(poses, corners, grid.segments, grid.one_sided, *grid.sensor, *grid.contact, occupied,
                 float(resolution), float(origin[0]), float(origin[1]), out)
    return out


@nb.njit(cache=True, parallel=True)
def _wall_kernel(poses, corners, segments, one_sided, sx0, sy0, scell, snx, sny, sreach, sstart, sitems,
                 cx0, cy0, ccell, cnx, cny, creach, cstart, citems, occupied, res, ox, oy, out):
    for w in nb.prange(2 * poses.shape[0]):
        i, k = w // 2, w % 2
        grid = SegmentGrid(segments, one_sided, CellTable(sx0, sy0, scell, snx, sny, sreach, sstart, sitems),
                           CellTable(cx0, cy0, ccell, cnx, cny, creach, cstart, citems))
        out[i, k] = _centre_occupied(poses[i, k, 0], poses[i, k, 1], occupied, res, ox, oy) or \
            footprint_hits_walls(corners[i, k], grid)


@nb.njit(cache=True, inline="always")
def _centre_occupied(x, y, occupied, res, ox, oy):
    fc = (x - ox) / res
    fr = (y - oy) / res
    if not (fc >= 0.0 and fr >= 0.0 and fc < occupied.shape[1] and fr < occupied.shape[0]):
        return True
    return occupied[int(fr), int(fc)]


@nb.njit(cache=True)
def footprint_hits_walls(rect, grid):
    """Whether the ``(4, 2)`` rectangle (counter-clockwise) touches any wall segment."""
    cx = 0.25 * (rect[0, 0] + rect[1, 0] + rect[2, 0] + rect[3, 0])
    cy = 0.25 * (rect[0, 1] + rect[1, 1] + rect[2, 1] + rect[3, 1])
    ux, uy = rect[1, 0] - rect[0, 0], rect[1, 1] - rect[0, 1]
    vx, vy = rect[3, 0] - rect[0, 0], rect[3, 1] - rect[0, 1]
    lu, lv = math.sqrt(ux * ux + uy * uy), math.sqrt(vx * vx + vy * vy)
    if lu == 0.0 or lv == 0.0:
        return False
    ux, uy, vx, vy = ux / lu, uy / lu, vx / lv, vy / lv
    hu, hv = 0.5 * lu + TOUCH_TOL, 0.5 * lv + TOUCH_TOL
    half_diag = 0.5 * math.sqrt(lu * lu + lv * lv)
    seg = grid.segments
    if half_diag <= grid.contact.reach:
        table = grid.contact
    else:
        table = grid.sensor
    if half_diag <= table.reach:
        start, end = cell_range(table, cx, cy)
        for m in range(start, end):
            j = table.items[m]
            if _segment_hits_box(seg[j, 0], seg[j, 1], seg[j, 2], seg[j, 3], cx, cy, ux, uy, vx, vy, hu, hv):
                return True
    else:
        for j in range(seg.shape[0]):
            if _segment_hits_box(seg[j, 0], seg[j, 1], seg[j, 2], seg[j, 3], cx, cy, ux, uy, vx, vy, hu, hv):
                return True
    return False


@nb.njit(cache=True, inline="always")
def _segment_hits_box(x0, y0, x1, y1, cx, cy, ux, uy, vx, vy, hu, hv):
    """Liang–Barsky: does segment (x0,y0)-(x1,y1) meet the closed box |u| ≤ hu, |v| ≤ hv
    of the frame centred at (cx, cy) with unit axes u, v?"""
    px, py = x0 - cx, y0 - cy
    dx, dy = x1 - x0, y1 - y0
    p0u, p0v = px * ux + py * uy, px * vx + py * vy
    du, dv = dx * ux + dy * uy, dx * vx + dy * vy
    t0, t1 = 0.0, 1.0
    if du == 0.0:
        if abs(p0u) > hu:
            return False
    else:
        ta, tb = (-hu - p0u) / du, (hu - p0u) / du
        if ta > tb:
            ta, tb = tb, ta
        t0, t1 = max(t0, ta), min(t1, tb)
        if t0 > t1:
            return False
    if dv == 0.0:
        return abs(p0v) <= hv
    ta, tb = (-hv - p0v) / dv, (hv - p0v) / dv
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta) <= min(t1, tb)


@nb.njit(cache=True, parallel=True)
def car_overlap(corners, out):
    """Whether the two cars of each world overlap or touch (separating-axis test), in place.

    Args:
        corners: ``(N, 2, 4, 2)`` footprints from `car_corners`.
        out: ``(N,)`` bool.
    """
    for i in nb.prange(corners.shape[0]):
        out[i] = rectangles_touch(corners[i, 0], corners[i, 1])


@nb.njit(cache=True)
def rectangles_touch(a, b):
    """SAT for two ``(4, 2)`` rectangles: True unless an edge normal separates them by > `TOUCH_TOL`."""
    for r in range(2):
        rect = a if r == 0 else b
        for e in range(2):
            ax = rect[e + 1, 0] - rect[e, 0]
            ay = rect[e + 1, 1] - rect[e, 1]
            norm = math.sqrt(ax * ax + ay * ay)
            if norm == 0.0:
                continue
            ax, ay = ax / norm, ay / norm
            amin, amax = math.inf, -math.inf
            bmin, bmax = math.inf, -math.inf
            for m in range(4):
                pa = a[m, 0] * ax + a[m, 1] * ay
                pb = b[m, 0] * ax + b[m, 1] * ay
                amin, amax = min(amin, pa), max(amax, pa)
                bmin, bmax = min(bmin, pb), max(bmax, pb)
            if amax < bmin - TOUCH_TOL or bmax < amin - TOUCH_TOL:
                return False
    return True
