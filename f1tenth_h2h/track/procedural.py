"""Seeded random racetracks, so that the package works offline and trains on unlimited layouts.

A track is a random star-shaped polygon (some vertices pulled in, which makes hairpins
and S-bends) whose corners are replaced by circular arcs of random radius (the edges
between them are the straights), fitted by the periodic spline of :class:`ClosedCurve`,
and rejected unless it is
the right length, its tightest corner is wide enough and its corridor — padded by a
wall — does not touch itself. Its occupancy grid comes from :func:`rasterise_corridor`,
so LiDAR, walls and collisions run the same code as on the map-image tracks.
"""
from __future__ import annotations

import numpy as np

from f1tenth_h2h.errors import TrackError
from f1tenth_h2h.track.track import Track

PREFIX = "procedural:"
"""Track names ``procedural:<seed>`` resolve to :func:`generate_procedural_track`."""


def _control_polygon(rng: np.random.Generator) -> np.ndarray:
    """A random star-shaped polygon of unit size, counter-clockwise, stretched and turned."""
    n = int(rng.integers(7, 14))
    angles = 2 * np.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n
    radii = rng.uniform(0.65, 1.0, n)
    dents = rng.random(n) < 0.3  # pull a few vertices in: hairpins and S-bends
    radii[dents] *= rng.uniform(0.4, 0.7, int(dents.sum()))
    poly = np.stack([radii * np.cos(angles), radii * rng.uniform(0.45, 1.0) * np.sin(angles)], axis=1)
    turn = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    return poly @ rot.T


def _filleted_outline(
    poly: np.ndarray, rng: np.random.Generator, min_radius: float, max_radius: float
) -> np.ndarray | None:
    """Dense points of ``poly`` with each corner replaced by a circular arc of random
    radius in ``[min_radius, max_radius]`` (straights between them), or None when two
    neighbouring arcs do not fit on their shared edge even at ``min_radius``."""
    e = np.roll(poly, -1, axis=0) - poly  # edge i: vertex i -> i+1
    edge_len = np.linalg.norm(e, axis=1)
    if edge_len.min() <= 1e-9:
        return None
    u = e / edge_len[:, None]
    u_in = np.roll(u, 1, axis=0)  # edge arriving at vertex i
    turn = np.arctan2(u_in[:, 0] * u[:, 1] - u_in[:, 1] * u[:, 0], np.sum(u_in * u, axis=1))
    tan_half = np.tan(np.abs(turn) / 2)
    radius = rng.uniform(min_radius, max_radius, len(poly))
    # a slight change of direction becomes a sweeping bend (>= 2 m of arc), not a flick
    radius = np.maximum(radius, 2.0 / np.maximum(np.abs(turn), 1e-6))
    tangent = radius * tan_half
    # shrink arcs that do not fit on an edge (edge i carries vertex i's and i+1's tangents)
    need = tangent + np.roll(tangent, -1)
    scale = np.minimum(1.0, 0.9 * edge_len / np.maximum(need, 1e-12))
    tangent = tangent * np.minimum(scale, np.roll(scale, 1))
    radius = np.where(tan_half > 1e-9, tangent / np.maximum(tan_half, 1e-12), max_radius)
    if radius.min() < min_radius:
        return None

    pieces = []
    for i in range(len(poly)):
        start = poly[i] - u_in[i] * tangent[i]
        left_in = np.array([-u_in[i, 1], u_in[i, 0]])
        centre = start + left_in * radius[i] * np.sign(turn[i])
        a0 = np.arctan2(*(start - centre)[::-1])
        n_arc = max(2, int(np.ceil(abs(turn[i]) * radius[i] / 0.2)))
        a = a0 + turn[i] * np.arange(n_arc) / n_arc
        pieces.append(centre + radius[i] * np.stack([np.cos(a), np.sin(a)], axis=1))
        end = poly[i] + u[i] * tangent[i]
        nxt = poly[(i + 1) % len(poly)] - u[i] * tangent[(i + 1) % len(poly)]
        n_line = max(1, int(np.ceil(np.linalg.norm(nxt - end) / 0.5)))
        pieces.append(end + (nxt - end) * (np.arange(n_line) / n_line)[:, None])
    return np.concatenate(pieces)


def _start_index(curvature: np.ndarray, ds: float) -> int:
    """Index in the middle of the longest nearly straight stretch (the start/finish line)."""
    window = max(1, int(round(2.0 / ds)))
    kernel = np.ones(window) / window
    padded = np.abs(np.concatenate([curvature[-window:], curvature, curvature[:window]]))
    smooth = np.convolve(padded, kernel, mode="same")[window:-window]
    straight = smooth < max(0.02, float(np.quantile(smooth, 0.2)))
    if straight.all():
        return 0
    # rotate so a bend comes first, then find the longest run of straight samples
    first_bend = int(np.flatnonzero(~straight)[0])
    rolled = np.roll(straight, -first_bend)
    best_len, best_mid, run_start = 0, 0, None
    for i, flag in enumerate(np.append(rolled, False)):
        if flag and run_start is None:
            run_start = i
        elif not flag and run_start is not None:
            if i - run_start > best_len:
                best_len, best_mid = i - run_start, (run_start + i) // 2
            run_start = None
    return (best_mid + first_bend) % len(curvature)


def _corridor_ok(curve, half_width: float, clearance: float) -> bool:
    """Centerline and corridor offsets (plus a wall of ``clearance``) are simple and disjoint."""
    from shapely.geometry import LinearRing, Polygon

    if not LinearRing(curve.xy).is_simple:
        return False
    rings = []
    for d in (half_width, -half_width, half_width + clearance, -half_width - clearance):
        ring = LinearRing(curve.offset(d))
        if not ring.is_simple:
            return False
        rings.append(ring)
    if rings[2].intersects(rings[3]) or rings[0].intersects(rings[1]):
        return False
    outer, inner = sorted(rings[:2], key=lambda r: -Polygon(r).area)
    return Polygon(outer, [inner]).is_valid


def _attempt(
    rng: np.random.Generator,
    width: float,
    length_range: tuple[float, float],
    min_radius: float,
    clearance: float,
):
    """One random centerline, or None when it fails a check."""
    from f1tenth_h2h.track.geometry import ClosedCurve

    poly = _control_polygon(rng)
    perimeter = float(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1).sum())
    lo, hi = length_range
    target = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.05 * (hi - lo))
    poly = poly * (target / perimeter)
    points = _filleted_outline(poly, rng, 1.2 * min_radius, max(3.0 * min_radius, 8.0))
    if points is None:
        return None
    if rng.random() < 0.5:
        points = points[::-1]  # clockwise tracks too: right-hand corners dominate
    curve = ClosedCurve(points)
    if not lo <= curve.length <= hi:
        return None
    if np.abs(curve.curvature).max() * min_radius > 1.0:
        return None
    start = _start_index(curve.curvature, curve.ds)
    curve = ClosedCurve(np.roll(curve.xy, -start, axis=0))
    return curve if _corridor_ok(curve, 0.5 * width, clearance) else None


def generate_procedural_track(
    seed: int,
    *,
    width: float = 2.2,
    length_range: tuple[float, float] = (60.0, 150.0),
    min_radius: float = 2.0,
    clearance: float = 0.5,
    resolution: float = 0.05,
    max_attempts: int = 100,
) -> Track:
    """A closed, non-self-intersecting track named ``"procedural:<seed>"``.

    The same arguments give identical arrays. Attempt ``0`` draws from
    ``np.random.default_rng(seed)``, attempt ``i > 0`` from ``default_rng([seed, i])``.

    Args:
        seed: non-negative integer.
        width: corridor width in metres (F1TENTH tracks: 2.2), centred on the centerline.
        length_range: accepted lap lengths ``(min, max)`` in metres.
        min_radius: smallest centerline corner radius in metres (> ``width / 2``).
        clearance: minimum wall thickness in metres between two stretches of the corridor.
        resolution: occupancy grid cell size in metres.
        max_attempts: candidate layouts tried before giving up.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TrackError(f"seed must be a non-negative integer, got {seed!r}")
    if not 0 < width <= 10:
        raise TrackError(f"width must be in (0, 10] metres, got {width}")
    if not min_radius > 0.5 * width:
        raise TrackError(f"min_radius ({min_radius}) must exceed half the width ({0.5 * width})")
    lo, hi = (float(v) for v in length_range)
    if not 10.0 <= lo < hi:
        raise TrackError(f"length_range must be (min, max) with 10 <= min < max, got {length_range}")
    from f1tenth_h2h.track.occupancy import rasterise_corridor

    seed = int(seed)
    for attempt in range(max_attempts):
        rng = np.random.default_rng(seed if attempt == 0 else [seed, attempt])
        curve = _attempt(rng, float(width), (lo, hi), float(min_radius), float(clearance))
        if curve is not None:
            break
    else:
        raise TrackError(
            f"no valid procedural track for seed {seed} in {max_attempts} attempts "
            f"(width={width}, length_range={length_range}, min_radius={min_radius})"
        )
    half = np.full(len(curve.s), 0.5 * width)
    occupancy = rasterise_corridor(curve, half, half, resolution=resolution, margin=1.0)
    return Track(
        name=f"{PREFIX}{seed}",
        centerline=curve,
        width_left=half,
        width_right=half.copy(),
        occupancy=occupancy,
        raceline=None,
        source="procedural",
    )
