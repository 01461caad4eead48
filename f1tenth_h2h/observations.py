"""Per-car observations: their keys, the batched dict built from simulator state, the flat
End2Race vector and the LiDAR beam angles. The one definition agents, policies and envs use.

It sits just above `f1tenth_h2h.sim` and below everything that drives or serves a car, so
the dict layout and the flat view cannot drift apart between the env and the driving code.
The gym spaces of these observations live in `f1tenth_h2h.envs.observations`.

A per-car observation is a dict of float32 arrays (a batched one adds a leading
``K`` dimension to each):

=============  ========  ==========================================================
key            shape     meaning
=============  ========  ==========================================================
``scan``       ``(B,)``  LiDAR ranges, metres (``B`` = 1440 or a beam view, e.g. 180)
``speed``      ``(1,)``  longitudinal speed, m/s
``pose``       ``(3,)``  ``x, y, yaw`` in the map frame (m, m, rad)
``velocity``   ``(2,)``  world-frame ``vx, vy``, m/s
``yaw_rate``   ``(1,)``  rad/s
``steer``      ``(1,)``  current steering angle, rad
``frenet``     ``(2,)``  ``s, d`` on the track centerline (m), ``d`` positive left
=============  ========  ==========================================================
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.limits import STEER_LIMIT
from f1tenth_h2h.sim.beams import layout_angles

OBS_KEYS = ("scan", "speed", "pose", "velocity", "yaw_rate", "steer", "frenet")
"""Keys of a full observation; see `f1tenth_h2h.envs.observations.observation_space` for shapes and units."""

VECTOR_BEAMS = 180
"""Beams in the flat observation vector (End2Race: every 8th of 1440)."""


@lru_cache(maxsize=32)
def _beam_angles(n_beams: int, fov: float, layout: str) -> np.ndarray:
    try:
        angles = layout_angles(n_beams, fov, layout)
    except ValueError as err:
        raise AgentError(str(err)) from err
    angles.setflags(write=False)
    return angles


def beam_angles(n_beams: int, fov: float = 2.0 * math.pi, layout: str = "circle") -> np.ndarray:
    """Body-frame angle (rad, counter-clockwise, 0 = forward) of each of ``n_beams`` beams.

    ``layout="circle"`` (the default, see docs/architecture.md): beam ``i`` at
    ``-fov/2 + i*fov/n`` (``-pi + i*2pi/n`` at the default fov: beam ``n/2`` looks
    forward, beam 0 backward). ``layout="gym"``: ``-fov/2 + i*fov/(n-1)`` as in the
    F1TENTH gym. The same formulas as ``LidarConfig.angles``. Read-only (cached).
    """
    if int(n_beams) < 1:
        raise AgentError(f"n_beams must be >= 1, got {n_beams}")
    return _beam_angles(int(n_beams), float(fov), str(layout))


def scan_angles(
    n_scan: int, fov: float = 2.0 * math.pi, layout: str = "circle", n_full: int | None = None
) -> np.ndarray:
    """Angles of a scan of ``n_scan`` beams, which may be a beam view of an ``n_full``-beam LiDAR.

    A view (``n_full`` a multiple of ``n_scan``) holds beams ``0, k, 2k, …`` of the full
    layout (``k = n_full // n_scan``), as the simulator's ``beam_stride`` does; for the
    ``gym`` layout that differs from a native ``n_scan``-beam layout.
    """
    if n_full is not None and n_full != n_scan and n_full % n_scan == 0:
        return beam_angles(n_full, fov, layout)[:: n_full // n_scan]
    return beam_angles(n_scan, fov, layout)


def reduce_beams(scan: np.ndarray, n_beams: int = VECTOR_BEAMS) -> np.ndarray:
    """Every ``B // n_beams``-th beam of ``scan (..., B)`` starting at beam 0 (a beam view).

    A scan that already has ``n_beams`` beams is returned as is, so a 1440-beam scan
    and the simulator's 180-beam view give the same vector.
    """
    n_total = scan.shape[-1]
    if n_total == n_beams:
        return scan
    if n_total < n_beams or n_total % n_beams:
        raise AgentError(
            f"cannot reduce a {n_total}-beam scan to {n_beams} beams: "
            f"the beam count must be a multiple of {n_beams}"
        )
    return scan[..., :: n_total // n_beams]


def obs_to_vector(
    obs: dict, n_beams: int = VECTOR_BEAMS, *, beam_stride: int | None = None
) -> np.ndarray:
    """Flat float32 policy input: ``n_beams`` LiDAR ranges (m) followed by the own speed (m/s).

    Args:
        obs: a per-car observation dict (``scan (B,)``, ``speed (1,)``), or a batched
            one (``scan (K, B)``, ``speed (K, 1)``).
        n_beams: beams kept; the scan is strided down to it (1440 → 180 takes
            beams 0, 8, 16, …). Ignored when ``beam_stride`` is given.
        beam_stride: take ``scan[..., ::beam_stride]`` literally instead.

    Returns:
        ``(n_beams + 1,)`` or ``(K, n_beams + 1)`` float32. Ranges are raw metres;
        normalisation belongs to the policy network.
    """
    try:
        scan = np.asarray(obs["scan"], dtype=np.float32)
        speed = np.asarray(obs["speed"], dtype=np.float32)
    except KeyError as err:
        raise AgentError(f"observation lacks key {err.args[0]!r}; got keys {sorted(obs)}") from err
    beams = scan[..., ::beam_stride] if beam_stride is not None else reduce_beams(scan, n_beams)
    return flat_observation({"scan": beams, "speed": speed})


def full_observations(state: np.ndarray, scans: np.ndarray, frenet: np.ndarray) -> dict[str, np.ndarray]:
    """Batched full observations, every array with leading shape ``(N, 2)``.

    Args:
        state: ``(N, 2, 7)`` simulator states.
        scans: ``(N, 2, B)`` float32 ranges.
        frenet: ``(N, 2, 2)`` ``(s, d)`` on the centerline.
    """
    from f1tenth_h2h.sim import dynamics as d  # here, not at the top: it compiles numba kernels, agents import this

    v, yaw, beta = state[..., d.V], state[..., d.YAW], state[..., d.BETA]
    f32 = np.float32
    return {
        "scan": scans.astype(f32, copy=True),
        "speed": v[..., None].astype(f32),
        "pose": state[..., [d.X, d.Y, d.YAW]].astype(f32),
        "velocity": np.stack([v * np.cos(yaw + beta), v * np.sin(yaw + beta)], axis=-1).astype(f32),
        "yaw_rate": state[..., d.YAW_RATE, None].astype(f32),
        "steer": np.clip(state[..., d.DELTA, None], -STEER_LIMIT, STEER_LIMIT).astype(f32),
        "frenet": frenet.astype(f32),
    }


def in_ego_frame(ego_pose: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ahead, left)`` metres of points ``xy (..., 2)`` in the frame of the car at
    ``ego_pose (..., 3)`` (x, y, yaw): where the other car is, as the ego sees it."""
    ego, xy = np.asarray(ego_pose, np.float64), np.asarray(xy, np.float64)
    dx, dy = xy[..., 0] - ego[..., 0], xy[..., 1] - ego[..., 1]
    cos, sin = np.cos(ego[..., 2]), np.sin(ego[..., 2])
    return cos * dx + sin * dy, -sin * dx + cos * dy


def flat_observation(obs: dict[str, np.ndarray], beam_stride: int = 1) -> np.ndarray:
    """The End2Race input: every ``beam_stride``-th beam followed by own speed.

    Works on one car (``scan`` shape ``(B,)``) or a batch (``(..., B)``); returns
    float32 ``(..., B // beam_stride + 1)``.
    """
    scan = np.asarray(obs["scan"], dtype=np.float32)[..., ::beam_stride]
    speed = np.asarray(obs["speed"], dtype=np.float32).reshape(scan.shape[:-1] + (1,))
    return np.concatenate([scan, speed], axis=-1)


def select(obs: dict[str, np.ndarray], index) -> dict[str, np.ndarray]:
    """The observation of one car (or a sub-batch) out of a batched observation dict."""
    return {k: v[index] for k, v in obs.items()}
