"""Follow-the-Gap: a reactive LiDAR-only driver (the unseen opponent of SPEC §3).

Each step, on the beams within ``±view`` of the heading:

1. clip the ranges to ``max_range`` and smooth them over ``smooth`` radians;
2. extend disparities (a jump of more than ``disparity`` m between neighbours): the
   nearer range is copied over the car's half width (+ margin) toward the far side,
   so the car does not aim at a point it would clip a corner to reach;
3. zero a bubble of ``bubble`` m around the closest point;
4. take the gap (run of ranges above ``gap_threshold``) holding the deepest range,
   and aim at the middle of its deepest part;
5. steer ``steer_gain`` × the aim angle; speed from the curvature of that steering
   (lateral-acceleration limit ``a_lat``) and the free distance toward the aim
   (braking limit ``a_brake``).

Angles are derived from the beam count and layout, so 1440- and 180-beam scans drive alike.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from f1tenth_h2h.agents.base import SPEED_MAX, SPEED_MIN, STEER_LIMIT
from f1tenth_h2h.agents.observation import scan_angles
from f1tenth_h2h.errors import AgentError


@njit(cache=True)
def _plan(scan, ang, i0, i1, res, p):
    """Aim angle (rad), steering (rad) and unscaled speed (m/s) for one scan.

    ``p`` = [max_range, smooth_half_beams, disparity, half_width, bubble, gap_threshold,
    depth_tol, steer_gain, steer_limit, wheelbase, a_lat, a_brake, stop_margin,
    min_speed, max_speed].
    """
    max_range, hw_s = p[0], int(p[1])
    n = i1 - i0
    raw = np.empty(n)
    for j in range(n):
        x = scan[i0 + j]
        raw[j] = max_range if (x != x or x > max_range) else max(x, 0.0)
    r = np.empty(n)  # 1. moving average
    for j in range(n):
        lo, hi = max(0, j - hw_s), min(n, j + hw_s + 1)
        acc = 0.0
        for k in range(lo, hi):
            acc += raw[k]
        r[j] = acc / (hi - lo)
    ext = r.copy()  # 2. disparity extension
    for j in range(n - 1):
        jump = r[j + 1] - r[j]
        if abs(jump) > p[2]:
            near = min(r[j], r[j + 1])
            span = int(math.atan2(p[3], max(near, 1e-3)) / res + 1e-9)
            if jump > 0:
                for k in range(j + 1, min(n, j + 1 + span)):
                    ext[k] = min(ext[k], near)
            else:
                for k in range(max(0, j - span + 1), j + 1):
                    ext[k] = min(ext[k], near)
    c = 0  # 3. bubble around the closest point
    for j in range(n):
        if r[j] < r[c]:
            c = j
    half = math.atan2(p[4], max(r[c], 1e-3))
    for j in range(n):
        if abs(ang[i0 + j] - ang[i0 + c]) <= half:
            ext[j] = 0.0
    best_lo, best_hi, best_depth = -1, -1, -1.0  # 4. deepest gap
    j = 0
    while j < n:
        if ext[j] > p[5]:
            k = j
            depth = 0.0
            while k < n and ext[k] > p[5]:
                depth = max(depth, ext[k])
                k += 1
            if depth > best_depth + 1e-9 or (abs(depth - best_depth) <= 1e-9 and k - j > best_hi - best_lo):
                best_lo, best_hi, best_depth = j, k, depth
            j = k
        else:
            j += 1
    if best_lo < 0:  # no gap: head for the farthest smoothed range
        best_lo, best_hi = 0, n
        best_depth = ext.max()
    run_lo, run_hi, run_len = best_lo, best_lo, 0  # longest run of near-deepest beams
    j = best_lo
    while j < best_hi:
        if ext[j] >= best_depth - p[6]:
            k = j
            while k < best_hi and ext[k] >= best_depth - p[6]:
                k += 1
            if k - j > run_len:
                run_lo, run_hi, run_len = j, k, k - j
            j = k
        else:
            j += 1
    aim = 0.5 * (ang[i0 + run_lo] + ang[i0 + run_hi - 1])
    steer = min(max(p[7] * aim, -p[8]), p[8])  # 5. speed
    free = max_range
    for j in range(n):
        rel = ang[i0 + j] - aim
        if math.cos(rel) > 0.0 and abs(raw[j] * math.sin(rel)) <= p[3]:
            free = min(free, raw[j] * math.cos(rel))
    kappa = math.tan(abs(steer)) / p[9]
    v = p[14]
    if kappa > 1e-9:
        v = min(v, math.sqrt(p[10] / kappa))
    v = min(v, math.sqrt(2.0 * p[11] * max(free - p[12], 0.0)))
    return aim, steer, max(v, p[13])


@njit(cache=True)
def _plan_batch(scans, ang, i0, i1, res, p, out):
    for b in range(scans.shape[0]):
        _, out[b, 0], out[b, 1] = _plan(scans[b], ang, i0, i1, res, p)


class FollowTheGap:
    """Reactive LiDAR-only driver; see the module docstring for the steps.

    Args:
        speed_scale: multiplies the planned speed (unseen-opponent grid: 0.5/0.7/0.9).
        speed_cap: top speed after scaling, m/s (that grid caps at 7.5).
        fov, layout: the LiDAR's beam layout (docs/architecture.md); ``lidar`` (a
            ``LidarConfig``) overrides both, and a scan with fewer beams than
            ``lidar.n_beams`` is then read as its beam view (every k-th beam).
        view: half-angle of the beams considered, rad (±100°).
        max_range: ranges are clipped here, m.
        smooth: width of the moving average, rad.
        disparity: jump between neighbouring ranges that counts as an edge, m.
        half_width: car half width plus margin used for disparities and free distance, m.
        bubble: radius zeroed around the closest point, m.
        gap_threshold: ranges above this are free, m.
        depth_tol: beams within this of the deepest range form the aim region, m.
        steer_gain: steering per radian of aim angle.
        wheelbase: m, for the curvature of a steering angle.
        a_lat: lateral acceleration allowed in turns, m/s².
        a_brake: braking deceleration assumed for the free distance ahead, m/s².
        stop_margin: distance kept free ahead when braking, m.
        min_speed, max_speed: planned speed range before scaling, m/s.
    """

    batched = True

    def __init__(
        self,
        *,
        speed_scale: float = 1.0,
        speed_cap: float | None = None,
        fov: float = 2.0 * math.pi,
        layout: str = "circle",
        lidar: Any = None,
        view: float = math.radians(100.0),
        max_range: float = 10.0,
        smooth: float = math.radians(3.0),
        disparity: float = 0.5,
        half_width: float = 0.3,
        bubble: float = 0.4,
        gap_threshold: float = 1.2,
        depth_tol: float = 0.3,
        steer_gain: float = 1.0,
        wheelbase: float = 0.33,
        a_lat: float = 8.0,
        a_brake: float = 8.0,
        stop_margin: float = 0.5,
        min_speed: float = 1.5,
        max_speed: float = 8.0,
    ) -> None:
        self._full_beams = None  # a scan with fewer beams is a beam view of this many
        if lidar is not None:
            fov = float(getattr(lidar, "fov", fov))
            layout = str(getattr(lidar, "layout", layout))
            self._full_beams = getattr(lidar, "n_beams", None)
        if layout not in ("circle", "gym"):
            raise AgentError(f"FollowTheGap layout must be 'circle' or 'gym', got {layout!r}")
        positive = dict(max_range=max_range, half_width=half_width, wheelbase=wheelbase, a_lat=a_lat,
                        a_brake=a_brake, view=view, fov=fov, max_speed=max_speed)
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise AgentError(f"FollowTheGap {key} must be a positive number, got {value!r}")
        if not 0 <= min_speed <= max_speed:
            raise AgentError(f"FollowTheGap needs 0 <= min_speed <= max_speed, got {min_speed!r}, {max_speed!r}")
        if not speed_scale >= 0:
            raise AgentError(f"FollowTheGap speed_scale must be >= 0, got {speed_scale!r}")
        self.fov, self.layout, self.view, self.smooth = float(fov), layout, float(view), float(smooth)
        self.speed_scale = float(speed_scale)
        self.speed_cap = SPEED_MAX if speed_cap is None else min(float(speed_cap), SPEED_MAX)
        self._params = np.array([max_range, 0.0, disparity, half_width, bubble, gap_threshold, depth_tol,
                                 steer_gain, STEER_LIMIT, wheelbase, a_lat, a_brake, stop_margin,
                                 min_speed, max_speed], dtype=np.float64)
        self._layout_cache: dict[int, tuple] = {}

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the agent is stateless and deterministic."""

    def _geometry(self, n_beams: int) -> tuple:
        """Cached beam angles, the in-view index range, resolution and parameters for ``n_beams``."""
        if n_beams not in self._layout_cache:
            ang = np.ascontiguousarray(scan_angles(n_beams, self.fov, self.layout, self._full_beams), dtype=np.float64)
            inside = np.flatnonzero(np.abs(ang) <= self.view)
            if len(inside) < 3:
                raise AgentError(f"FollowTheGap: fewer than 3 of {n_beams} beams lie within ±{self.view:.3f} rad")
            res = float(np.min(np.diff(ang))) if n_beams > 1 else 1.0
            params = self._params.copy()
            params[1] = int(self.smooth / (2.0 * res) + 1e-9)  # beams within ±smooth/2
            self._layout_cache[n_beams] = (ang, int(inside[0]), int(inside[-1]) + 1, res, params)
        return self._layout_cache[n_beams]

    def _finish(self, raw: np.ndarray) -> np.ndarray:
        out = raw.copy()
        out[:, 1] = np.clip(np.minimum(self.speed_scale * out[:, 1], self.speed_cap), SPEED_MIN, SPEED_MAX)
        return out

    def act_batch(self, obs: dict) -> np.ndarray:
        """``(K, 2)`` actions from ``obs["scan"] (K, B)``."""
        scans = np.ascontiguousarray(obs["scan"], dtype=np.float64)
        if scans.ndim != 2:
            raise AgentError(f"FollowTheGap.act_batch expects scans of shape (K, B), got {scans.shape}")
        ang, i0, i1, res, params = self._geometry(scans.shape[1])
        raw = np.empty((scans.shape[0], 2))
        _plan_batch(scans, ang, i0, i1, res, params, raw)
        return self._finish(raw)

    def act(self, obs: dict) -> np.ndarray:
        """``(steer, speed)`` from ``obs["scan"] (B,)``."""
        scan = np.asarray(obs["scan"])
        if scan.ndim != 1:
            raise AgentError(f"FollowTheGap.act expects a scan of shape (B,), got {scan.shape}")
        return self.act_batch({"scan": scan[None]})[0]

    def aim(self, scan: np.ndarray) -> float:
        """The aim angle (rad) chosen for one scan, for tests and plots."""
        scan = np.ascontiguousarray(scan, dtype=np.float64)
        ang, i0, i1, res, params = self._geometry(len(scan))
        return float(_plan(scan, ang, i0, i1, res, params)[0])
