"""Follow-the-Gap: a reactive LiDAR-only driver (the unseen opponent of SPEC §3).

A car-width variant of the classic gap follower. The classic one (smooth the
ranges, zero a bubble around the closest point, aim at the deepest gap) treats the
car as a point: it aims along walls and at inside corners, and scrapes them at
speed. Here each step:

1. the scan becomes hit points in the body frame (ranges clipped to ``max_range``);
2. for candidate headings every ``aim_step`` within ``±view``, the *free length* is
   how far a corridor of ``±half_width`` along that heading runs before a hit point
   enters it — an exact "would the car fit" test that subsumes the safety bubble and
   disparity extension;
3. the gap is the longest run of headings whose free length is within ``depth_tol``
   of the best one; the car aims at its middle;
4. steering is pure pursuit of the point ``lookahead + lookahead_time·v`` ahead along
   the aim (the gain falls with speed, which stops the weave a fixed steering gain
   gives at speed); speed is limited by the lateral acceleration ``a_lat`` at that
   curvature and by braking at ``a_brake`` within the free length ahead (straight on
   and along the aim), and never asks for more than ``brake_step`` below the current
   speed: in this model hard braking unloads the rear tyres and yaws the car
   (slip angles of 0.6 rad at 10 → 5 m/s), so the decision to brake comes earlier
   and gentler instead.

Uses the scan and the own speed only (no map): with the defaults it laps the four
paper tracks at 7.3–8.2 m/s mean from standing starts (benchmarks/ftg_laps.py).

Candidates lie on a fixed angular grid and beam angles come from the beam count and
layout, so 1440- and 180-beam scans drive alike.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from f1tenth_h2h.agents.base import SPEED_MAX, SPEED_MIN, STEER_LIMIT, WHEELBASE
from f1tenth_h2h.observations import scan_angles
from f1tenth_h2h.errors import AgentError


@njit(cache=True)
def _plan(scan, speed, ang, group, cos_c, sin_c, p):
    """Aim angle (rad), steering (rad) and unscaled speed (m/s) for one scan.

    Only the nearest hit of each ``group`` of neighbouring beams is used (speed on
    dense scans). ``p`` = [max_range, half_width, depth_tol, steer_gain, steer_limit,
    wheelbase, a_lat, a_brake, stop_margin, min_speed, max_speed, aim_step,
    lookahead, lookahead_time, brake_step]; ``speed`` is the car's own, m/s.
    """
    max_range, hw, step = p[0], p[1], p[11]
    nc = cos_c.shape[0]
    half = (nc - 1) // 2
    free = np.full(nc, max_range)
    for g in range(0, scan.shape[0], group):
        j, r = g, max_range
        for i in range(g, min(g + group, scan.shape[0])):
            x = scan[i]
            x = max_range if x != x else max(x, 0.0)
            if x < r:
                j, r = i, x
        if r >= max_range:
            continue
        x, y = r * math.cos(ang[j]), r * math.sin(ang[j])  # 1. hit point, body frame
        # 2. a point at range r can enter the corridor of headings within asin(hw/r) of its angle
        width = math.asin(hw / r) if r > hw else math.pi
        for shift in (-2.0 * math.pi, 0.0, 2.0 * math.pi):
            lo = max(0, int(math.ceil((ang[j] + shift - width) / step)) + half)
            hi = min(nc - 1, int(math.floor((ang[j] + shift + width) / step)) + half)
            for k in range(lo, hi + 1):
                u = x * cos_c[k] + y * sin_c[k]
                if 0.0 < u < free[k] and abs(y * cos_c[k] - x * sin_c[k]) <= hw:
                    free[k] = u
    best = free.max()  # 3. the gap: longest run of candidates within depth_tol of the best
    run_lo, run_len, k = 0, 0, 0
    while k < nc:
        if free[k] >= best - p[2]:
            m = k
            while m < nc and free[m] >= best - p[2]:
                m += 1
            if m - k > run_len:
                run_lo, run_len = k, m - k
            k = m
        else:
            k += 1
    mid = run_lo + (run_len - 1) // 2  # candidate at (or just right of) the run's middle
    aim = (mid - (nc - 1) // 2) * p[11]
    if run_len % 2 == 0:
        aim += 0.5 * p[11]
    # 4. pure pursuit toward the point at the lookahead distance along the aim: the
    # lookahead grows with speed, so the steering gain falls with it (no weave at speed)
    ld = min(max(p[12] + p[13] * speed, p[12]), max(free[mid], p[12]))
    kappa_cmd = p[3] * 2.0 * math.sin(aim) / ld
    steer = min(max(math.atan(p[5] * kappa_cmd), -p[4]), p[4])
    kappa = math.tan(abs(steer)) / p[5]
    v = p[10]
    if kappa > 1e-9:
        v = min(v, math.sqrt(p[6] / kappa))
    ahead = min(free[half], 0.5 * (free[mid] + free[run_lo + run_len // 2]))
    v = min(v, math.sqrt(2.0 * p[7] * max(ahead - p[8], 0.0)))
    return aim, steer, max(v, p[9])


@njit(cache=True)
def _plan_batch(scans, speeds, ang, group, cos_c, sin_c, p, out):
    for b in range(scans.shape[0]):
        _, out[b, 0], out[b, 1] = _plan(scans[b], speeds[b], ang, group, cos_c, sin_c, p)


class FollowTheGap:
    """Reactive LiDAR-only driver; see the module docstring for the steps.

    Args:
        speed_scale: multiplies the planned speed (unseen-opponent grid: 0.5/0.7/0.9).
        speed_cap: top speed after scaling, m/s (that grid caps at 7.5).
        fov, layout: the LiDAR's beam layout (docs/architecture.md); ``lidar`` (a
            ``LidarConfig``) overrides both, and a scan with fewer beams than
            ``lidar.n_beams`` is then read as its beam view (every k-th beam).
        view: candidate headings span ``±view`` rad.
        aim_step: spacing of the candidate headings, rad.
        max_range: ranges are clipped here, m.
        half_width: half width of the corridor that must be free (car 0.155 m + margin), m.
        depth_tol: headings whose free length is within this of the best form the gap, m.
        steer_gain: multiplies the pure-pursuit curvature.
        lookahead, lookahead_time: the pursued point lies ``lookahead + lookahead_time·v``
            metres along the aim (at most the free length there), m and s.
        brake_step: the speed command stays within this of the current speed when
            slowing down, m/s (the gym controller turns it into ≈ 19·brake_step m/s²).
        wheelbase: m, for the curvature of a steering angle.
        a_lat: lateral acceleration allowed in turns, m/s².
        a_brake: braking deceleration assumed for the free length ahead, m/s².
        stop_margin: length kept free when braking, m.
        min_speed, max_speed: planned speed range before scaling, m/s (``max_speed`` is set for the paper's
            opponent grid: 0.9 × 10 exceeds its 7.5 m/s cap).
        max_points: denser scans keep only the nearest hit of each group of
            neighbouring beams (1440 → 360: groups of 4, 0.25° → 1°).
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
        aim_step: float = math.radians(1.0),
        max_range: float = 10.0,
        half_width: float = 0.25,
        depth_tol: float = 0.5,
        steer_gain: float = 1.0,
        lookahead: float = 0.8,
        lookahead_time: float = 0.4,
        brake_step: float = 0.35,
        wheelbase: float = WHEELBASE,
        a_lat: float = 8.0,
        a_brake: float = 6.5,
        stop_margin: float = 0.5,
        min_speed: float = 1.5,
        max_speed: float = 10.0,
        max_points: int = 360,
    ) -> None:
        self._full_beams = None  # a scan with fewer beams is a beam view of this many
        if lidar is not None:
            fov = float(getattr(lidar, "fov", fov))
            layout = str(getattr(lidar, "layout", layout))
            self._full_beams = getattr(lidar, "n_beams", None)
        if layout not in ("circle", "gym"):
            raise AgentError(f"FollowTheGap layout must be 'circle' or 'gym', got {layout!r}")
        if not (math.isfinite(lookahead_time) and lookahead_time >= 0 and math.isfinite(brake_step) and brake_step > 0):
            raise AgentError(f"FollowTheGap needs lookahead_time >= 0 and brake_step > 0, got {lookahead_time!r}, {brake_step!r}")
        positive = dict(max_range=max_range, half_width=half_width, wheelbase=wheelbase, a_lat=a_lat, lookahead=lookahead,
                        a_brake=a_brake, view=view, aim_step=aim_step, fov=fov, max_speed=max_speed)
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise AgentError(f"FollowTheGap {key} must be a positive number, got {value!r}")
        if not 0 <= min_speed <= max_speed:
            raise AgentError(f"FollowTheGap needs 0 <= min_speed <= max_speed, got {min_speed!r}, {max_speed!r}")
        if not speed_scale >= 0:
            raise AgentError(f"FollowTheGap speed_scale must be >= 0, got {speed_scale!r}")
        if int(max_points) < 1:
            raise AgentError(f"FollowTheGap max_points must be >= 1, got {max_points!r}")
        self.fov, self.layout, self.max_points = float(fov), layout, int(max_points)
        self.speed_scale = float(speed_scale)
        self.speed_cap = SPEED_MAX if speed_cap is None else min(float(speed_cap), SPEED_MAX)
        half = int(view / aim_step + 1e-9)
        self.candidates = np.arange(-half, half + 1) * float(aim_step)
        self._cos_c, self._sin_c = np.cos(self.candidates), np.sin(self.candidates)
        self._params = np.array([max_range, half_width, depth_tol, steer_gain, STEER_LIMIT, wheelbase,
                                 a_lat, a_brake, stop_margin, min_speed, max_speed, aim_step,
                                 lookahead, lookahead_time, brake_step], dtype=np.float64)
        self._angles: dict[int, np.ndarray] = {}

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the agent is stateless and deterministic."""

    def _beam_angles(self, n_beams: int) -> np.ndarray:
        """Cached body-frame angles of an ``n_beams`` scan."""
        if n_beams not in self._angles:
            ang = scan_angles(n_beams, self.fov, self.layout, self._full_beams)
            self._angles[n_beams] = np.ascontiguousarray(ang, dtype=np.float64)
        return self._angles[n_beams]

    def _group(self, n_beams: int) -> int:
        """Beams pooled into one hit point so that at most ``max_points`` are used."""
        return max(1, -(-n_beams // self.max_points))

    def _plan(self, scans: np.ndarray, speeds: Any) -> np.ndarray:
        scans = np.ascontiguousarray(scans, dtype=np.float64)
        out = np.empty((scans.shape[0], 2))
        speeds = np.zeros(len(scans)) if speeds is None else np.asarray(speeds, dtype=np.float64).reshape(-1)
        if speeds.shape != (len(scans),):
            raise AgentError(f"FollowTheGap needs one speed per scan, got {speeds.shape} for {len(scans)} scans")
        _plan_batch(scans, np.ascontiguousarray(speeds), self._beam_angles(scans.shape[1]), self._group(scans.shape[1]),
                    self._cos_c, self._sin_c, self._params, out)
        v = np.minimum(self.speed_scale * out[:, 1], self.speed_cap)
        v = np.maximum(v, speeds - self._params[14])  # after scaling: no hard braking at any speed_scale
        out[:, 1] = np.clip(v, SPEED_MIN, SPEED_MAX)
        return out

    def act_batch(self, obs: dict) -> np.ndarray:
        """``(K, 2)`` actions from ``obs["scan"] (K, B)``."""
        scans = np.asarray(obs["scan"])
        if scans.ndim != 2:
            raise AgentError(f"FollowTheGap.act_batch expects scans of shape (K, B), got {scans.shape}")
        return self._plan(scans, obs.get("speed"))

    def act(self, obs: dict) -> np.ndarray:
        """``(steer, speed)`` from ``obs["scan"] (B,)``."""
        scan = np.asarray(obs["scan"])
        if scan.ndim != 1:
            raise AgentError(f"FollowTheGap.act expects a scan of shape (B,), got {scan.shape}")
        speed = obs.get("speed")
        return self._plan(scan[None], None if speed is None else np.reshape(speed, (1,)))[0]

    def aim(self, scan: np.ndarray, speed: float = 0.0) -> float:
        """The heading (rad, body frame) chosen for one scan, for tests and plots."""
        scan = np.ascontiguousarray(scan, dtype=np.float64)
        ang, group = self._beam_angles(len(scan)), self._group(len(scan))
        return float(_plan(scan, float(speed), ang, group, self._cos_c, self._sin_c, self._params)[0])
