"""Batched 2D LiDAR: exact ranges to the wall segments and to the other car's rectangle.

Beam convention (docs/architecture.md): layout ``"circle"`` puts beam ``i`` of ``n`` at
body angle ``-fov/2 + i·fov/n`` (``-π + i·2π/n`` at the default fov: beam 0 looks
straight back, beam ``n/2`` straight ahead, counter-clockwise); ``"gym"`` at
``-fov/2 + i·fov/(n-1)`` as in the F1TENTH gym.

Method: an exact polar sweep. For each segment within range, the angular interval it
spans as seen from the sensor is computed with a *pseudo-angle* (monotone in the angle,
one division, no atan2); only the beams inside that interval are visited (a lookup
table maps a pseudo-angle to a beam index, for any sorted beam set), and each is
intersected exactly, keeping the nearest hit. Intervals are padded by `_PAD` so a beam
exactly through a vertex shared by two segments is never lost to rounding; the padded
edge beams are then checked against the segment's end points (tolerance `_S_TOL`), so
padding never creates hits. Intervals crossing the seam of the beam set wrap into two
ranges. A segment collinear with the sensor is seen as its nearer end point.
`scan_worlds` reads each cell's walls from a copy laid out in the cell order (contiguous),
and rejects back faces and out-of-range walls before any pseudo-angle is computed.

Noise and dropout are *not* applied here: the simulator draws them from its per-world
generators (`Simulator._add_scan_noise`).
"""
from __future__ import annotations

import math
import warnings
import weakref
from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple

import numba as nb
import numpy as np

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.sim.beams import LAYOUTS, layout_angles
from f1tenth_h2h.sim.segment_grid import CellTable, SegmentGrid, cell_range

_PAD = 1e-9
"""Padding of every angular interval, in pseudo-angle units (≈ 1e-9 rad)."""
_S_TOL = 1e-9
"""Tolerance on the segment parameter of an edge beam (shared vertices hit both sides)."""
_COLLINEAR = 1e-10
"""A segment whose line passes within this many metres of the sensor is collinear."""
_EDGE = 4e-9
"""Beams this close (pseudo-angle) to a padded end of an interval are checked exactly."""
_MAX_LUT = 1 << 16
"""Largest beam lookup table (entries); sparser tables still work, a little slower."""
_MIN_SPACING = 1e-7
"""Smallest allowed gap between two beams (rad): edge checks assume it is ≫ `_PAD`."""


@dataclass(frozen=True)
class LidarConfig:
    """A 2D LiDAR mounted at the car's reference point.

    Args:
        n_beams: beams per full scan.
        fov: field of view (rad), ``0 < fov ≤ 2π``.
        range_max: metres returned where nothing is hit.
        layout: ``"circle"`` (``-fov/2 + i·fov/n``; default ``-π + i·2π/1440``) or
            ``"gym"`` (``-fov/2 + i·fov/(n-1)``, the F1TENTH gym).
        noise_std: Gaussian range noise (m), applied by the simulator.
        dropout: probability that a beam returns ``range_max``, applied by the simulator.
    """

    n_beams: int = 1440
    fov: float = 2.0 * math.pi
    range_max: float = 10.0
    layout: str = "circle"
    noise_std: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise SimulationError(f"lidar layout must be one of {LAYOUTS}, got {self.layout!r}")
        if int(self.n_beams) != self.n_beams or self.n_beams < (2 if self.layout == "gym" else 1):
            raise SimulationError(
                f"n_beams must be an integer >= {2 if self.layout == 'gym' else 1} "
                f"for layout {self.layout!r}, got {self.n_beams}"
            )
        if not (0.0 < self.fov <= 2.0 * math.pi + 1e-9):
            raise SimulationError(f"fov must be in (0, 2π] rad, got {self.fov}")
        if not (np.isfinite(self.range_max) and self.range_max > 0):
            raise SimulationError(f"range_max must be a positive number of metres, got {self.range_max}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise SimulationError(f"noise_std must be >= 0 m, got {self.noise_std}")
        if not (0.0 <= self.dropout < 1.0):
            raise SimulationError(f"dropout must be a probability in [0, 1), got {self.dropout}")
        if self.fov / max(self.n_beams, 2) < _MIN_SPACING:
            raise SimulationError(f"{self.n_beams} beams over fov={self.fov} are closer than {_MIN_SPACING} rad")

    def angles(self) -> np.ndarray:
        """``(n_beams,)`` body-frame beam angles (rad), increasing (counter-clockwise)."""
        return layout_angles(self.n_beams, self.fov, self.layout)

    def beam_indices(self, stride: int = 1) -> np.ndarray:
        """Indices of every ``stride``-th beam (``0, stride, 2·stride, …``)."""
        if int(stride) != stride or stride < 1 or self.n_beams % stride:
            raise SimulationError(f"beam stride must be a positive divisor of n_beams={self.n_beams}, got {stride}")
        return np.arange(0, self.n_beams, int(stride))

    def beam_view(self, stride: int = 1) -> "BeamLayout":
        """Precomputed `BeamLayout` of every ``stride``-th beam: scans cost only those beams."""
        return make_beam_layout(self.angles()[self.beam_indices(stride)])


class BeamLayout(NamedTuple):
    """What the sweep needs to map an angle to the beams it covers, for any sorted beam set.

    Angles are measured from the first beam ``theta0``; ``q`` is the pseudo-angle in
    ``[0, 4]`` of each beam's offset (then a sentinel 8, so scans need no bounds test),
    ``lut[k]`` the first beam with ``q ≥ k / lut_scale``. The table is fine enough that
    a bin holds at most one beam (up to `_MAX_LUT` entries), so one step corrects a lookup.
    """

    angles: np.ndarray  # (B,) body-frame angles
    theta0: float
    dx: np.ndarray  # (B,) cos(angle - theta0)
    dy: np.ndarray  # (B,) sin(angle - theta0)
    q: np.ndarray  # (B + 1,) pseudo-angle of the offset, non-decreasing in [0, 4], then 8
    lut: np.ndarray  # (K + 1,) int64
    lut_scale: float  # K / 4


def make_beam_layout(angles: np.ndarray) -> BeamLayout:
    """A `BeamLayout` for strictly increasing body-frame ``angles`` spanning at most 2π."""
    a = np.ascontiguousarray(angles, dtype=np.float64)
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
        raise SimulationError(f"beam angles must be a non-empty finite 1-D array, got shape {a.shape}")
    if a.size > 1 and np.min(np.diff(a)) < _MIN_SPACING:
        raise SimulationError(f"beam angles must increase by at least {_MIN_SPACING} rad from beam to beam")
    off = a - a[0]
    if off[-1] > 2.0 * math.pi + 1e-9:
        raise SimulationError(f"beam angles must span at most 2π rad, got {off[-1]:.6f}")
    dx, dy = np.cos(off), np.sin(off)
    q = np.array([_pseudo_angle(x, y) for x, y in zip(dx, dy)])
    q[0] = 0.0
    q[off >= 2.0 * math.pi - 1e-12] = 4.0  # a last beam at +2π (gym, fov = 2π) sorts last
    q = np.maximum.accumulate(q)
    gaps = np.diff(q)
    gaps = gaps[gaps > 0.0]
    k = 4 * a.size if gaps.size == 0 else int(min(max(4 * a.size, math.ceil(4.0 / gaps.min())), _MAX_LUT))
    lut = np.searchsorted(q, np.arange(k + 1) * (4.0 / k), side="left").astype(np.int64)
    return BeamLayout(a, float(a[0]), dx, dy, np.append(q, 8.0), lut, k / 4.0)


_LAYOUT_CACHE: "OrderedDict[bytes, BeamLayout]" = OrderedDict()


def _layout_of(beams: np.ndarray | BeamLayout) -> BeamLayout:
    """Raw angle arrays are turned into layouts once and cached (keyed by their bytes)."""
    if isinstance(beams, BeamLayout):
        return beams
    key = np.ascontiguousarray(beams, dtype=np.float64).tobytes()
    layout = _LAYOUT_CACHE.get(key)
    if layout is None:
        layout = make_beam_layout(beams)
        _LAYOUT_CACHE[key] = layout
        if len(_LAYOUT_CACHE) > 16:
            _LAYOUT_CACHE.popitem(last=False)
    return layout


def scan_worlds(
    poses: np.ndarray,
    corners: np.ndarray,
    grid: SegmentGrid,
    beams: np.ndarray | BeamLayout,
    range_max: float,
    out: np.ndarray,
) -> np.ndarray:
    """Scan every car of every world, in place.

    Args:
        poses: ``(N, 2, 3)`` float64 ``(x, y, yaw)`` of the sensors (m, rad).
        corners: ``(N, 2, 4, 2)`` float64 footprint corners (`collisions.car_corners`);
            car ``k`` sees the other car's rectangle, never its own.
        grid: the wall `SegmentGrid`.
        beams: ``(B,)`` body-frame beam angles (rad, increasing) or a `BeamLayout`.
        range_max: metres returned where nothing is hit.
        out: ``(N, 2, B)`` float32, filled with ranges (m).
    """
    layout = _layout_of(beams)
    n = poses.shape[0]
    b = layout.angles.shape[0]
    if poses.shape != (n, 2, 3) or corners.shape != (n, 2, 4, 2) or out.shape != (n, 2, b):
        raise SimulationError(
            f"scan_worlds expects poses (N, 2, 3), corners (N, 2, 4, 2), out (N, 2, {b}); "
            f"got {poses.shape}, {corners.shape}, {out.shape}"
        )
    if out.dtype != np.float32 or not out.flags.c_contiguous:
        raise SimulationError(f"out must be a C-contiguous float32 array, got {out.dtype}")
    if range_max > grid.sensor.reach:
        warnings.warn(
            f"range_max={range_max} exceeds the segment grid's reach={grid.sensor.reach}: every scan "
            "visits every segment (slow); build the SegmentGrid with reach >= range_max",
            stacklevel=2,
        )
    _scan_kernel(poses, corners, grid, layout, float(range_max), out)
    return out


def _scan_kernel(poses, corners, grid, layout, range_max, out):
    # numba's parallel loops take arrays and scalars only: pass the tuples' fields flat
    if range_max <= grid.sensor.reach:
        cell_seg, cell_sided = _cell_ordered(grid)
        _scan_cells(poses, corners, cell_seg, cell_sided, *grid.sensor, *layout, range_max, out)
    else:
        _scan_parallel(poses, corners, grid.segments, grid.one_sided, *grid.sensor, *layout, range_max, out)


_CELL_ORDERED: dict[int, tuple] = {}


def _cell_ordered(grid: SegmentGrid) -> tuple[np.ndarray, np.ndarray]:
    """The sensor table's segments (and one-sidedness) copied into its item order, so a
    scan streams its cell's walls from one contiguous block instead of gathering them.
    Cached per table (~32 bytes per item), dropped when the table's items are freed."""
    items = grid.sensor.items
    hit = _CELL_ORDERED.get(id(items))
    if hit is not None and hit[0]() is items and hit[1]() is grid.segments and hit[2]() is grid.one_sided:
        return hit[3], hit[4]
    packed = (np.ascontiguousarray(grid.segments[items]), np.ascontiguousarray(grid.one_sided[items]))
    if hit is None:
        weakref.finalize(items, _CELL_ORDERED.pop, id(items), None)
    _CELL_ORDERED[id(items)] = (weakref.ref(items), weakref.ref(grid.segments), weakref.ref(grid.one_sided)) + packed
    return packed


@nb.njit(cache=True, parallel=True)
def _scan_cells(poses, corners, cell_seg, cell_sided, x0, y0, cell, nx, ny, reach, start, items,
                angles, theta0, dx, dy, q, lut, lut_scale, range_max, out):
    table = CellTable(x0, y0, cell, nx, ny, reach, start, items)
    for w in nb.prange(2 * poses.shape[0]):
        i, k = w // 2, w % 2
        px, py = poses[i, k, 0], poses[i, k, 1]
        lo, hi = cell_range(table, px, py)
        _scan_core(px, py, poses[i, k, 2] + theta0, corners[i, 1 - k], cell_seg, cell_sided, None, lo, hi,
                   q, lut, lut_scale, dx, dy, range_max, out[i, k])


@nb.njit(cache=True, parallel=True)
def _scan_parallel(poses, corners, segments, one_sided, x0, y0, cell, nx, ny, reach, start, items,
                   angles, theta0, dx, dy, q, lut, lut_scale, range_max, out):
    for w in nb.prange(2 * poses.shape[0]):
        i, k = w // 2, w % 2
        table = CellTable(x0, y0, cell, nx, ny, reach, start, items)
        grid = SegmentGrid(segments, one_sided, table, table)
        layout = BeamLayout(angles, theta0, dx, dy, q, lut, lut_scale)
        scan_one(poses[i, k, 0], poses[i, k, 1], poses[i, k, 2], corners[i, 1 - k], grid, layout,
                 range_max, out[i, k])


@nb.njit(cache=True)
def scan_one(px, py, yaw, other, grid, layout, range_max, o):
    """One scan from ``(px, py, yaw)`` into ``o`` (B,): walls of ``grid`` and the
    ``(4, 2)`` rectangle ``other`` (pass NaN corners for no other car)."""
    table = grid.sensor
    if range_max <= table.reach:
        start, end = cell_range(table, px, py)
        items = table.items
    else:  # the table cannot serve this range: visit every segment
        start, end = 0, grid.segments.shape[0]
        items = np.arange(end).astype(np.int32)
    _scan_core(px, py, yaw + layout.theta0, other, grid.segments, grid.one_sided, items, start, end,
               layout.q, layout.lut, layout.lut_scale, layout.dx, layout.dy, range_max, o)


# One flat function on purpose: numba passes each array as ~7 arguments, so helper calls
# in this loop cost more than the work, and numba-level inlining adds reference counting.
# Order of the per-segment work, cheapest reject first: back face (one cross product,
# rotation-free), range, then the pseudo-angles. A beam inside the interval costs one
# division; only a beam within `_EDGE` of a true end of the interval also checks the
# segment parameter u (rare), so padding never creates hits.
@nb.njit(cache=True)
def _scan_core(px, py, ang, other, seg, one_sided, items, start, end, q, lut, lut_scale, bdx, bdy, range_max, o):
    n_beams = bdx.shape[0]
    for i in range(n_beams):
        o[i] = range_max
    c, s = math.cos(ang), math.sin(ang)
    r2 = range_max * range_max
    n_walls = end - start
    for k in range(n_walls + 4):  # the walls listed for this cell, then the other car's edges
        if k < n_walls:
            j = start + k if items is None else items[start + k]
            tx0, ty0, tx1, ty1 = seg[j, 0] - px, seg[j, 1] - py, seg[j, 2] - px, seg[j, 3] - py
            cross = tx0 * ty1 - ty0 * tx1  # = a × e (rotation-free): range along d is cross / (d × e)
            if cross > 0.0 and one_sided[j]:  # sensor on the occupied side: a back face
                continue
        else:
            e = k - n_walls
            f = (e + 1) % 4
            tx0, ty0, tx1, ty1 = other[e, 0] - px, other[e, 1] - py, other[f, 0] - px, other[f, 1] - py
            cross = tx0 * ty1 - ty0 * tx1
        da, db = tx0 * tx0 + ty0 * ty0, tx1 * tx1 + ty1 * ty1
        wx, wy = tx1 - tx0, ty1 - ty0
        ee = wx * wx + wy * wy
        if not (da <= r2 or db <= r2):  # both ends out of range (or NaN): is any point in range?
            u = min(max(-(tx0 * wx + ty0 * wy) / ee, 0.0), 1.0)
            qx, qy = tx0 + u * wx, ty0 + u * wy
            if not (qx * qx + qy * qy <= r2):
                continue
        # segment a + u·e in the sensor frame rotated to the first beam (beam offsets = angles)
        ax, ay = c * tx0 + s * ty0, c * ty0 - s * tx0
        bx, by = c * tx1 + s * ty1, c * ty1 - s * tx1
        ex, ey = bx - ax, by - ay
        r_point = 0.0
        collinear = cross * cross <= _COLLINEAR * _COLLINEAR * ee
        if collinear:  # seen as its nearer end point; skipped if the sensor lies on it
            if ax * bx + ay * by <= 0.0:
                continue
            if da <= db:
                lo, r_point = _pseudo_angle(ax, ay), math.sqrt(da)
            else:
                lo, r_point = _pseudo_angle(bx, by), math.sqrt(db)
            hi = lo
        else:
            qa, qb = _pseudo_angle(ax, ay), _pseudo_angle(bx, by)
            lo, hi = (qa, qb) if cross > 0.0 else (qb, qa)  # counter-clockwise from lo to hi
        if hi < lo:
            hi += 4.0
        lo -= _PAD
        hi += _PAD
        if lo < 0.0:
            lo += 4.0
            hi += 4.0
        for part in range(2):  # [lo, min(hi, 4)], then the wrapped [0, hi - 4]
            if part == 0:
                vlo, vhi = lo, min(hi, 4.0)
            elif hi > 4.0:
                vlo, vhi = 0.0, hi - 4.0
            else:
                break
            i0 = lut[int(vlo * lut_scale)]  # first beam with q >= vlo (q[n_beams] = 8 stops it)
            i0 += q[i0] < vlo
            while q[i0] < vlo:  # only where a lookup bin holds several beams
                i0 += 1
            i1 = lut[int(vhi * lut_scale)]  # first beam with q > vhi
            i1 += q[i1] <= vhi
            while q[i1] <= vhi:
                i1 += 1
            if collinear:
                for i in range(i0, i1):
                    if r_point < o[i]:
                        o[i] = r_point
                continue
            if i1 <= i0:
                continue
            elo, ehi = vlo + _EDGE, vhi - _EDGE
            for m in range(1 if i1 - i0 == 1 else 2):  # the first and last beams
                i = i0 if m == 0 else i1 - 1
                dx, dy = bdx[i], bdy[i]
                den = dx * ey - dy * ex
                if elo <= q[i] <= ehi:  # safely inside: t > 0, u in (0, 1)
                    o[i] = min(o[i], cross / den)
                elif den != 0.0:  # within _EDGE of an end: does it meet the segment?
                    u = (ax * dy - ay * dx) / den
                    t = cross / den
                    if -_S_TOL <= u <= 1.0 + _S_TOL and 0.0 <= t < o[i]:
                        o[i] = t
            for i in range(i0 + 1, i1 - 1):  # strictly inside the interval
                o[i] = min(o[i], cross / (bdx[i] * ey - bdy[i] * ex))


@nb.njit(cache=True, inline="always")
def _pseudo_angle(x, y):
    """Monotone stand-in for atan2(y, x) mod 2π, in [0, 4]: the diamond angle
    ``y / (|x| + |y|)`` per half plane, written so numba emits selects, not branches."""
    r = y / (abs(x) + abs(y))
    return 2.0 - r if x < 0.0 else (r + 4.0 if r < 0.0 else r)


def scan_reference(
    pose: np.ndarray, segments: np.ndarray, angles: np.ndarray, range_max: float
) -> np.ndarray:
    """Brute force (every beam × every segment, numpy) for tests: ``(B,)`` float64 ranges.

    ``segments`` should include the other car's four edges when it is to be seen.
    Same conventions as the sweep: end points within `_S_TOL` count as hits, a
    collinear segment is seen at its nearer end point.
    """
    x, y, yaw = (float(v) for v in pose)
    th = yaw + np.asarray(angles, dtype=np.float64)
    d = np.stack([np.cos(th), np.sin(th)], axis=1)[:, None, :]  # (B, 1, 2)
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    a = seg[None, :, :2] - (x, y)
    e = seg[None, :, 2:] - seg[None, :, :2]
    den = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    cross = a[..., 0] * e[..., 1] - a[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross / den
        u = (a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0]) / den
    hit = (den != 0) & (u >= -_S_TOL) & (u <= 1 + _S_TOL) & (t >= 0)
    # collinear segments: seen at the nearer end point, along that end point's direction
    elen = np.hypot(e[..., 0], e[..., 1])
    col = np.abs(cross) <= _COLLINEAR * elen
    b = a + e
    front = (a * b).sum(-1) > 0
    near = np.where((np.hypot(*a.transpose(2, 0, 1)) <= np.hypot(*b.transpose(2, 0, 1)))[..., None], a, b)
    r_near = np.hypot(near[..., 0], near[..., 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        ndir = near / r_near[..., None]
    along = (ndir * d).sum(-1) > 1 - 1e-15
    t = np.where(col, np.where(front & along, r_near, np.inf), np.where(hit, t, np.inf))
    best = t.min(axis=1) if seg.shape[0] else np.full(len(th), np.inf)
    return np.minimum(best, range_max)
