"""Closed curves with arc length and fast, batched Frenet projection.

A :class:`ClosedCurve` is built in two steps: a periodic cubic spline through the
input points (chord-length parameter), then uniform resampling in *arc length* and a
second periodic cubic spline through those samples, parameterised by ``s`` itself.
That second spline is "the curve": its parameter is arc length to ~1e-7 m at the
default 0.1 m spacing, so ``position(s)``, ``heading_at(s)`` … are plain spline
evaluations and the dense arrays (``xy``, ``tangent`` …) are that spline at ``s``.

Frenet convention (docs/architecture.md): ``s`` in ``[0, L)``, ``d`` positive to the
left of the driving direction (the order of the input points).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.interpolate import CubicSpline

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_DEFAULT_WINDOW = 2.0
"""Metres searched either side of ``s_hint`` when ``project`` gets a hint but no window."""


def _clean_points(points: np.ndarray) -> np.ndarray:
    """Validate ``(K, 2)`` points and drop repeated consecutive points (incl. the closing one)."""
    try:
        p = np.array(points, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"points must be a numeric (K, 2) array: {err}") from err
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must have shape (K, 2), got {p.shape}")
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
    if bad.size:
        raise ValueError(f"points contain NaN or inf at rows {bad[:5].tolist()}")
    if len(p) == 0:
        raise ValueError("points is empty; a closed curve needs at least 3 distinct points")
    scale = float(np.ptp(p, axis=0).max())
    step = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)  # |p[i+1] - p[i]|, closing too
    p = p[step > 1e-9 * max(scale, 1e-300)]
    if len(p) < 3:
        raise ValueError(f"a closed curve needs at least 3 distinct points, got {len(p)}")
    return p


def _arc_length_resample(
    p: np.ndarray, spacing: float
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Lap length, uniform ``s``, their points, and the arc length of each input point.

    Uses the periodic chord-length-parameter spline through ``p``.
    """
    chords = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    t = np.concatenate([[0.0], np.cumsum(chords)])
    spl = CubicSpline(t, np.vstack([p, p[:1]]), bc_type="periodic")

    def speed(tt: np.ndarray) -> np.ndarray:
        return np.linalg.norm(spl(tt, 1), axis=-1)

    def arc(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
        """Arc length from ``ta`` to ``tb`` (5-point Gauss–Legendre, elementwise)."""
        mid, half = 0.5 * (ta + tb), 0.5 * (tb - ta)
        nodes = mid[:, None] + half[:, None] * _GAUSS_X[None, :]
        return half * (speed(nodes) @ _GAUSS_W)

    # fine sub-grid of the parameter, sub-intervals of about spacing / 4
    n_sub = np.maximum(1, np.ceil(chords / (0.25 * spacing))).astype(int)
    seg = np.repeat(np.arange(len(chords)), n_sub)
    frac = (np.arange(len(seg)) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)) / n_sub[seg]
    tf = np.append(t[seg] + chords[seg] * frac, t[-1])
    cum = np.concatenate([[0.0], np.cumsum(arc(tf[:-1], tf[1:]))])
    length = float(cum[-1])
    k = max(int(round(length / spacing)), 8)
    s = np.arange(k) * (length / k)
    j = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(tf) - 2)
    tt = np.interp(s, cum, tf)
    for _ in range(3):  # Newton on S(t) = s
        tt -= (cum[j] + arc(tf[j], tt) - s) / speed(tt)
    input_s = cum[np.concatenate([[0], np.cumsum(n_sub)[:-1]])]
    return length, s, spl(tt), input_s


@njit(cache=True)
def _eval(c, h, length, u):
    """Point, first and second derivative of the uniform periodic spline ``c`` at ``u``."""
    k = c.shape[1]
    u = u % length
    i = int(u / h)
    if i >= k:
        i = k - 1
    t = u - i * h
    x = ((c[0, i, 0] * t + c[1, i, 0]) * t + c[2, i, 0]) * t + c[3, i, 0]
    y = ((c[0, i, 1] * t + c[1, i, 1]) * t + c[2, i, 1]) * t + c[3, i, 1]
    x1 = (3.0 * c[0, i, 0] * t + 2.0 * c[1, i, 0]) * t + c[2, i, 0]
    y1 = (3.0 * c[0, i, 1] * t + 2.0 * c[1, i, 1]) * t + c[2, i, 1]
    x2 = 6.0 * c[0, i, 0] * t + 2.0 * c[1, i, 0]
    y2 = 6.0 * c[0, i, 1] * t + 2.0 * c[1, i, 1]
    return x, y, x1, y1, x2, y2


@njit(cache=True)
def _positions(c, h, length, u, out):
    """Points of the spline at every ``u`` (numba: no per-call scipy overhead)."""
    for i in range(u.shape[0]):
        x, y, _, _, _, _ = _eval(c, h, length, u[i])
        out[i, 0] = x
        out[i, 1] = y


@njit(cache=True)
def _refine(c, xy, h, length, px, py, k):
    """(s, d) of point ``(px, py)`` near sample ``k``: segment projection, then Newton on the spline."""
    n = xy.shape[0]
    best_u = k * h
    best_d2 = np.inf
    for j in (k - 1, k):
        j0 = j % n
        j1 = (j + 1) % n
        ex = xy[j1, 0] - xy[j0, 0]
        ey = xy[j1, 1] - xy[j0, 1]
        tt = ((px - xy[j0, 0]) * ex + (py - xy[j0, 1]) * ey) / (ex * ex + ey * ey)
        tt = min(max(tt, 0.0), 1.0)
        qx = xy[j0, 0] + tt * ex - px
        qy = xy[j0, 1] + tt * ey - py
        d2 = qx * qx + qy * qy
        if d2 < best_d2:
            best_d2 = d2
            best_u = (j + tt) * h
    u = best_u
    for _ in range(12):  # minimise |r(u) - p|^2
        x, y, x1, y1, x2, y2 = _eval(c, h, length, u)
        ex = x - px
        ey = y - py
        g = x1 * x1 + y1 * y1
        f = ex * x1 + ey * y1
        fp = g + ex * x2 + ey * y2
        if fp < 0.1 * g:  # near the centre of curvature: fall back to Gauss-Newton
            fp = g
        du = min(max(-f / fp, -h), h)
        u += du
        if abs(du) < 1e-9 * h:
            break
    u = u % length
    if u >= length:
        u = 0.0
    x, y, x1, y1, _, _ = _eval(c, h, length, u)
    d = (x1 * (py - y) - y1 * (px - x)) / math.sqrt(x1 * x1 + y1 * y1)
    return u, d


@njit(cache=True)
def _project_near(c, xy, h, length, pts, ks, out_s, out_d):
    for i in range(pts.shape[0]):
        out_s[i], out_d[i] = _refine(c, xy, h, length, pts[i, 0], pts[i, 1], ks[i])


@njit(cache=True)
def _project_window(c, xy, h, length, pts, hints, m, out_s, out_d):
    n = xy.shape[0]
    for i in range(pts.shape[0]):
        px = pts[i, 0]
        py = pts[i, 1]
        kh = int(round((hints[i] % length) / h))
        best = np.inf
        kb = kh
        for off in range(-m, m + 1):
            k = (kh + off) % n
            dx = xy[k, 0] - px
            dy = xy[k, 1] - py
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
                kb = k
        out_s[i], out_d[i] = _refine(c, xy, h, length, px, py, kb)


class ClosedCurve:
    """Closed periodic cubic spline through points, resampled uniformly in arc length.

    Args:
        points: ``(K0, 2)`` points in driving order; a repeated closing point is dropped.
        spacing: target distance in metres between the dense samples.

    Attributes:
        length: lap length in metres.
        s: ``(K,)`` arc length of the dense samples, ``s[0] = 0``, uniform spacing ``length / K``.
        xy, tangent, normal: ``(K, 2)``; unit tangent, unit normal pointing left.
        heading: ``(K,)`` tangent angle in ``(-pi, pi]``.
        curvature: ``(K,)`` 1/m, positive when turning left.
        input_s: ``(K0',)`` arc length at each kept input point (to carry per-point data
            such as track widths onto ``s``).
    """

    def __init__(self, points: np.ndarray, spacing: float = 0.1):
        if not (isinstance(spacing, (int, float, np.floating)) and math.isfinite(spacing) and spacing > 0):
            raise ValueError(f"spacing must be a positive number of metres, got {spacing!r}")
        p = _clean_points(points)
        self.length, self.s, xy, self.input_s = _arc_length_resample(p, float(spacing))
        self.ds = self.length / len(self.s)
        self._spline = CubicSpline(
            np.append(self.s, self.length), np.vstack([xy, xy[:1]]), bc_type="periodic"
        )
        self._coef = np.ascontiguousarray(self._spline.c)  # (4, K, 2), uniform breakpoints
        self.xy = xy
        self.tangent = self._tangent(self.s)
        self.normal = np.stack([-self.tangent[:, 1], self.tangent[:, 0]], axis=-1)
        self.heading = np.arctan2(self.tangent[:, 1], self.tangent[:, 0])
        self.curvature = self.curvature_at(self.s)
        self._tree = None

    def __repr__(self) -> str:
        return f"ClosedCurve(length={self.length:.3f} m, samples={len(self.s)}, ds={self.ds:.4f} m)"

    # --- arc length -------------------------------------------------------------------
    def wrap(self, s: np.ndarray | float) -> np.ndarray:
        """Arc length wrapped into ``[0, length)``."""
        w = np.mod(np.asarray(s, dtype=float), self.length)
        return np.where(w >= self.length, 0.0, w)

    def progress(self, s_from: np.ndarray | float, s_to: np.ndarray | float) -> np.ndarray:
        """Signed distance along the curve from ``s_from`` to ``s_to``, wrapped into ``(-L/2, L/2]``."""
        half = 0.5 * self.length
        diff = np.asarray(s_to, dtype=float) - np.asarray(s_from, dtype=float)
        return half - np.mod(half - diff, self.length)

    # --- evaluation at arbitrary s -----------------------------------------------------
    def position(self, s: np.ndarray | float) -> np.ndarray:
        """``(..., 2)`` points at arc lengths ``s`` (periodic)."""
        u = np.asarray(s, dtype=float)
        flat = np.ascontiguousarray(u.reshape(-1))
        out = np.empty((flat.shape[0], 2))
        _positions(self._coef, self.ds, self.length, flat, out)
        return out.reshape(u.shape + (2,))

    def _tangent(self, s: np.ndarray | float) -> np.ndarray:
        d1 = self._spline(self.wrap(s), 1)
        return d1 / np.linalg.norm(d1, axis=-1, keepdims=True)

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        """Tangent angle in ``(-pi, pi]`` at ``s``."""
        d1 = self._spline(self.wrap(s), 1)
        return np.arctan2(d1[..., 1], d1[..., 0])

    def curvature_at(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature (1/m, positive turning left) at ``s``."""
        u = self.wrap(s)
        d1, d2 = self._spline(u, 1), self._spline(u, 2)
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return cross / np.linalg.norm(d1, axis=-1) ** 3

    def normal_at(self, s: np.ndarray | float) -> np.ndarray:
        """``(..., 2)`` unit normal pointing left at ``s``."""
        t = self._tangent(s)
        return np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def to_cartesian(self, s: np.ndarray | float, d: np.ndarray | float) -> np.ndarray:
        """``(..., 2)`` world points at Frenet ``(s, d)`` (``d`` positive left; broadcast)."""
        s, d = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(d, dtype=float))
        return self.position(s) + self.normal_at(s) * d[..., None]

    def offset(self, d: np.ndarray | float) -> np.ndarray:
        """``(K, 2)`` dense samples shifted by ``d`` (scalar or ``(K,)``) along the left normal."""
        d = np.asarray(d, dtype=float)
        if d.ndim == 0:
            d = np.full(len(self.s), float(d))
        if d.shape != self.s.shape:
            raise ValueError(f"offset d must be a scalar or shape {self.s.shape}, got {d.shape}")
        return self.xy + self.normal * d[:, None]

    # --- Frenet projection -------------------------------------------------------------
    def project(
        self,
        xy: np.ndarray,
        s_hint: np.ndarray | float | None = None,
        window: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Frenet ``(s, d)`` of ``(..., 2)`` world points: the closest point on the spline.

        Without ``s_hint`` the nearest dense sample comes from a KD-tree (global search);
        with ``s_hint`` (same leading shape as ``xy``, or a scalar) only samples within
        ``±window`` metres (default 2 m) of the hint are searched, which is what a
        tracker of a moving car wants. Either way the result is refined by projecting on
        the neighbouring polyline segments and a few Newton steps on the spline.
        """
        pts = np.asarray(xy, dtype=float)
        if pts.ndim == 0 or pts.shape[-1] != 2:
            raise ValueError(f"xy must have shape (..., 2), got {pts.shape}")
        lead = pts.shape[:-1]
        flat = np.ascontiguousarray(pts.reshape(-1, 2))
        if not np.isfinite(flat).all():
            raise ValueError("xy contains NaN or inf")
        out_s = np.empty(len(flat))
        out_d = np.empty(len(flat))
        if len(flat) == 0:
            return out_s.reshape(lead), out_d.reshape(lead)
        if s_hint is None:
            if self._tree is None:
                from scipy.spatial import cKDTree

                self._tree = cKDTree(self.xy)
            _, ks = self._tree.query(flat)
            _project_near(self._coef, self.xy, self.ds, self.length, flat, ks.astype(np.int64), out_s, out_d)
        else:
            hints = np.broadcast_to(np.asarray(s_hint, dtype=float), lead).reshape(-1)
            if not np.isfinite(hints).all():
                raise ValueError("s_hint contains NaN or inf")
            w = _DEFAULT_WINDOW if window is None else float(window)
            if not w > 0:
                raise ValueError(f"window must be positive metres, got {window!r}")
            m = min(int(math.ceil(w / self.ds)), (len(self.s) - 1) // 2)
            _project_window(self._coef, self.xy, self.ds, self.length, flat,
                            np.ascontiguousarray(hints), m, out_s, out_d)
        return out_s.reshape(lead), out_d.reshape(lead)
