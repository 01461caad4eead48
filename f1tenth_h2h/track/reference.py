"""Reference lines (left / center / right) with speed profiles (SPEC §2, paper §III-A.3).

Each line starts at its nominal lateral offset ``d = w_left - f·(w_left + w_right)``
from the centerline and is then smoothed "min-curvature style" (Heilmeier et al.,
2019): lateral shifts ``δ`` along the centerline normals minimise

    Σ κ_i(δ)²  +  λ Σ δ_i²     subject to  |δ_i| ≤ 5 cm,

with ``κ_i`` the curvature of the shifted polyline, linear in ``δ`` (normal component
of the second difference, divided by the local spacing squared). Why this form:

* the corridor keeps each line within 5 cm of its fraction, so adjacent lines stay
  ≈ 15 % of the width apart and the paper's left/center/right meaning is kept;
* minimising curvature removes the wiggles that a jagged centerline CSV passes on to
  its offsets (a smoothing spline would do the same but knows no corridor);
* ``λ`` (``_LAMBDA`` = 8 m⁻⁴) is a soft pull to the nominal offset: it sets the
  cut-off wavelength ``2π / λ^¼ ≈ 3.7 m`` below which shape is smoothed away, and
  stops a pure min-curvature drift on long constant corners (on a circle of radius
  R the drift is ``1 / (λ R³)``, 0.1 mm at R = 10 m).

Loops: where the corner radius is below the offset (``κ·d ≥ 1``) an offset curve
folds back on itself. The loops are cut off geometrically before smoothing
(:func:`remove_loops`), and the QP bounds keep ``κ·d ≤ 0.9`` so smoothing cannot
push the line back over a centre of curvature; a finished line that still
self-intersects raises :class:`~f1tenth_h2h.errors.TrackError`.

Speed profile: forward–backward pass over the line's curvature with a lateral limit
``v²|κ| ≤ μg`` and a friction ellipse for the longitudinal acceleration,
``a_x ≤ a_lim·sqrt(1 − (a_y/μg)²)``, iterated around the closed loop until periodic,
capped at ``v_max`` (7.5 m/s in the paper). Default limits ``a_accel = 5`` and
``a_brake = 7`` m/s² are about half / three quarters of the simulator's
``a_max = 9.51`` m/s²: the gym's P speed controller (gain ``10·a_max/v_max``)
lags a profile that uses the full limit, and the ellipse already lowers them in
corners.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from f1tenth_h2h.errors import TrackError
from f1tenth_h2h.limits import G, MU, PAPER_V_MAX
from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.track import REFERENCE_FRACTIONS

if TYPE_CHECKING:
    from f1tenth_h2h.track.track import Track

A_ACCEL = 5.0
"""Default longitudinal acceleration limit, m/s² (sim a_max = 9.51)."""
A_BRAKE = 7.0
"""Default braking limit, m/s²."""
CORRIDOR = 0.05
"""Largest lateral shift (m) the smoothing may apply to a nominal offset line."""
_LAMBDA = 8.0
_INSIDE_BOUND = 0.9


@dataclass
class ReferenceLine:
    """A smooth closed line across the track with its speed profile.

    Attributes:
        name: ``"left"``, ``"center"`` or ``"right"``.
        fraction: position as a fraction of the track width from the left boundary.
        curve: the line itself (arc length ``curve.s`` is the line's own, not the centerline's).
        speed: ``(K,)`` target speed in m/s at ``curve.s``.
        lap_time: flying lap time of ``speed`` around ``curve``, seconds.
    """

    name: str
    fraction: float
    curve: ClosedCurve
    speed: np.ndarray
    lap_time: float

    def speed_at(self, s: np.ndarray | float) -> np.ndarray:
        """Target speed (m/s) at arc lengths ``s`` along the line (periodic, linear)."""
        c = self.curve
        return np.interp(c.wrap(s), np.append(c.s, c.length), np.append(self.speed, self.speed[0]))

    @property
    def mean_speed(self) -> float:
        """Lap length over lap time, m/s."""
        return self.curve.length / self.lap_time


# --- speed profile ---------------------------------------------------------------------
@njit(cache=True)
def _sweep(v, kappa, ds, a_lim, mu_g, closed, backward):
    """One pass of v[j] <= sqrt(v[i]² + 2·a(v[i], κ[i])·ds) for j after (or before) i."""
    n = v.shape[0]
    change = 0.0
    steps = n if closed else n - 1
    for m in range(steps):
        if backward:
            i = (n - 1 - m) % n
            j = (i - 1) % n
        else:
            i = m
            j = (m + 1) % n
        r = v[i] * v[i] * abs(kappa[i]) / mu_g
        a = a_lim * math.sqrt(max(1.0 - r * r, 0.0))
        vn = math.sqrt(v[i] * v[i] + 2.0 * a * ds)
        if vn < v[j]:
            change = max(change, v[j] - vn)
            v[j] = vn
    return change


def speed_profile(
    curvature: np.ndarray,
    ds: float,
    *,
    v_max: float = PAPER_V_MAX,
    mu: float = MU,
    g: float = G,
    a_accel: float = A_ACCEL,
    a_brake: float = A_BRAKE,
    closed: bool = True,
) -> np.ndarray:
    """Fastest speed profile (m/s) over ``(K,)`` curvature samples ``ds`` metres apart.

    Lateral limit ``v²|κ| ≤ μg``, longitudinal limits ``a_accel`` / ``a_brake``
    scaled by the friction ellipse, cap ``v_max``. ``closed=True`` treats the samples
    as a loop (sample ``K-1`` is followed by sample 0) and iterates the passes until
    the profile is periodic; ``closed=False`` leaves both ends at their lateral limit.
    """
    kappa = np.asarray(curvature, dtype=float)
    if kappa.ndim != 1 or len(kappa) < 2:
        raise ValueError(f"curvature must be a 1-D array of at least 2 samples, got shape {kappa.shape}")
    if not np.isfinite(kappa).all():
        raise ValueError("curvature contains NaN or inf")
    for name, val in (("ds", ds), ("v_max", v_max), ("mu", mu), ("g", g),
                      ("a_accel", a_accel), ("a_brake", a_brake)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive finite number, got {val!r}")
    mu_g = mu * g
    with np.errstate(divide="ignore"):
        v = np.minimum(v_max, np.sqrt(mu_g / np.abs(kappa)))
    for _ in range(len(v) + 2):  # converges in 2-3 rounds; the bound is a safety net
        ch = _sweep(v, kappa, float(ds), float(a_accel), mu_g, closed, False)
        ch = max(ch, _sweep(v, kappa, float(ds), float(a_brake), mu_g, closed, True))
        if ch < 1e-12 or not closed:
            break
    return v


def lap_time(speed: np.ndarray, ds: float, closed: bool = True) -> float:
    """Time (s) to cover samples ``ds`` apart at ``speed`` (constant acceleration between samples)."""
    v = np.asarray(speed, dtype=float)
    nxt = np.roll(v, -1) if closed else v[1:]
    cur = v if closed else v[:-1]
    return float(np.sum(2.0 * ds / np.maximum(cur + nxt, 1e-9)))


# --- line geometry ---------------------------------------------------------------------
def _curvature_operator(q: np.ndarray, normals: np.ndarray, h: float):
    """Sparse ``A`` and ``b``: ``A δ + b`` ≈ curvature of ``q + n δ`` (``q`` spaced ``h`` apart).

    The normal part of the second difference over ``h²``; exact to first order only
    while the spacing stays uniform, hence the outer iterations in :func:`smooth_offset`.
    """
    from scipy.sparse import csr_matrix

    n = len(q)
    i = np.arange(n)
    prev, nxt = (i - 1) % n, (i + 1) % n
    vals = np.concatenate([
        np.einsum("ij,ij->i", normals, normals[prev]),
        np.full(n, -2.0),
        np.einsum("ij,ij->i", normals, normals[nxt]),
    ]) / h**2
    a = csr_matrix((vals, (np.tile(i, 3), np.concatenate([prev, i, nxt]))), shape=(n, n))
    b = np.einsum("ij,ij->i", normals, q[prev] - 2.0 * q + q[nxt]) / h**2
    return a, b


def _solve_banded_spd(mat, rhs: np.ndarray) -> np.ndarray:
    """Solve a sparse SPD system whose nonzeros lie in a narrow band (LAPACK pbtrf)."""
    from scipy.linalg import solveh_banded

    coo = mat.tocoo()
    upper = coo.col >= coo.row
    rows, cols, vals = coo.row[upper], coo.col[upper], coo.data[upper]
    bw = int((cols - rows).max(initial=0))
    ab = np.zeros((bw + 1, mat.shape[0]))
    ab[bw + rows - cols, cols] = vals
    return solveh_banded(ab, rhs, check_finite=False)


def _box_qp(hess, grad: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``argmin ½xᵀHx + gᵀx`` s.t. ``lo ≤ x ≤ hi`` for a sparse SPD, cyclic-banded ``H``.

    Primal–dual active-set method (Hintermüller et al. 2002): guess the active bounds
    from ``x + c·μ``, solve the free variables exactly, repeat until the guess is
    stable. Variables are interleaved (0, K-1, 1, K-2, …) so the cyclic band becomes
    an ordinary narrow band and each solve is a banded Cholesky.
    """
    n = len(grad)
    perm = np.empty(n, dtype=int)
    perm[0::2] = np.arange((n + 1) // 2)
    perm[1::2] = n - 1 - np.arange(n // 2)
    h = hess.tocsr()[perm][:, perm].tocsr()
    g, lo, hi = grad[perm], lo[perm], hi[perm]
    x = _solve_banded_spd(h, -g)
    c = 1.0 / float(h.diagonal().mean())
    mu = np.zeros(n)
    prev = None
    for _ in range(200):
        upper = x + c * mu > hi
        lower = x + c * mu < lo
        key = (upper.tobytes(), lower.tobytes())
        if key == prev:
            break
        prev = key
        free = ~(upper | lower)
        x = np.where(upper, hi, np.where(lower, lo, 0.0))
        if free.any():
            rhs = -(g[free] + h[free][:, ~free] @ x[~free])
            x[free] = _solve_banded_spd(h[free][:, free], rhs)
        mu = -(h @ x + g)
        mu[free] = 0.0
    out = np.empty(n)
    out[perm] = np.clip(x, lo, hi)
    return out


def remove_loops(points: np.ndarray) -> np.ndarray:
    """``(K', 2)`` closed polyline without the self-intersecting loops an offset makes.

    Where a corner's radius is below the offset, the offset curve folds into a small
    "swallowtail". Noding the ring at its self-intersections and keeping the largest
    face of the planar graph cuts those loops off; orientation and start point are kept.
    """
    from shapely import LinearRing, LineString, polygonize, unary_union

    if LinearRing(points).is_simple:
        return points
    closed = np.vstack([points, points[:1]])
    faces = polygonize([unary_union(LineString(closed))]).geoms
    if not faces:
        return points
    ring = np.asarray(max(faces, key=lambda p: p.area).exterior.coords)[:-1]
    signed = lambda p: np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    if np.sign(signed(ring)) != np.sign(signed(points)):
        ring = ring[::-1]
    start = int(np.argmin(np.linalg.norm(ring - points[0], axis=1)))
    return np.roll(ring, -start, axis=0)


def smooth_offset(
    centerline: ClosedCurve,
    d: np.ndarray,
    corridor: float = CORRIDOR,
    spacing: float = 0.1,
    iterations: int = 4,
) -> ClosedCurve:
    """A smooth closed line within ``corridor`` of ``centerline.offset(d)`` (module docstring).

    Sequential QP: each round linearises the curvature about the current line,
    resampled uniformly along itself (shifts along its own normals), and moves it at
    most ``corridor / 2``. Re-sampling between rounds matters: with fixed samples
    the optimiser can lower the *apparent* curvature by bunching samples on the
    inside of tight corners.
    """
    from scipy.sparse import identity

    xp = np.append(centerline.s, centerline.length)
    d_loop = np.append(d, d[0])
    line = ClosedCurve(remove_loops(centerline.offset(d)), spacing=spacing)
    for _ in range(iterations):
        q, n, h = line.xy, line.normal, line.ds
        s_c, d_c = centerline.project(q)
        target = np.interp(s_c, xp, d_loop)  # nominal d here
        sign = np.einsum("ij,ij->i", n, centerline.normal_at(s_c))  # ≈ +1: both normals point left
        a, b = _curvature_operator(q, n, h)
        hess = (a.T @ a + _LAMBDA * identity(len(q))).tocsr()
        grad = a.T @ b + _LAMBDA * (d_c - target) * sign
        # corridor around the nominal offset, trust region, and 0.9 R on the inside
        lo = np.maximum((target - corridor - d_c) * sign, -0.5 * corridor)
        hi = np.minimum((target + corridor - d_c) * sign, 0.5 * corridor)
        k_here = centerline.curvature_at(s_c)
        with np.errstate(divide="ignore"):
            reach = np.where(k_here != 0, _INSIDE_BOUND / np.abs(k_here), np.inf)
        hi = np.where(k_here > 0, np.minimum(hi, (reach - d_c) * sign), hi)
        lo = np.where(k_here < 0, np.maximum(lo, (-reach - d_c) * sign), lo)
        delta = _box_qp(hess, grad, np.minimum(lo, 0.0), np.maximum(hi, 0.0))
        line = ClosedCurve(q + n * delta[:, None], spacing=spacing)
    return line


def make_reference_lines(
    track: "Track",
    *,
    v_max: float = PAPER_V_MAX,
    fractions: dict[str, float] = REFERENCE_FRACTIONS,
    spacing: float = 0.1,
    a_accel: float = A_ACCEL,
    a_brake: float = A_BRAKE,
    mu: float = MU,
) -> dict[str, ReferenceLine]:
    """Smooth reference lines at ``fractions`` of the width from the left boundary, with speed profiles."""
    c = track.centerline
    wl = np.asarray(track.width_left, dtype=float)
    wr = np.asarray(track.width_right, dtype=float)
    if wl.shape != c.s.shape or wr.shape != c.s.shape:
        raise TrackError(
            f"track {track.name!r}: width_left {wl.shape} and width_right {wr.shape} must match "
            f"centerline.s {c.s.shape}"
        )
    lines = {}
    for name, f in fractions.items():
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"fraction for line {name!r} must be in [0, 1], got {f!r}")
        try:
            curve = smooth_offset(c, wl - f * (wl + wr), spacing=spacing)
        except ValueError as err:
            raise TrackError(f"track {track.name!r}: reference line {name!r} is degenerate: {err}") from err
        from shapely.geometry import LinearRing

        if not LinearRing(curve.xy).is_simple:
            raise TrackError(f"track {track.name!r}: reference line {name!r} intersects itself")
        v = speed_profile(curve.curvature, curve.ds, v_max=v_max, mu=mu, a_accel=a_accel, a_brake=a_brake)
        lines[name] = ReferenceLine(name, float(f), curve, v, lap_time(v, curve.ds))
    return lines
