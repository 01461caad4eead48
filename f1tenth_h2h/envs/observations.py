"""The gym spaces of observations and actions, and the env's action check.

The observations themselves (keys, the batched dict, the flat End2Race view) are defined
in `f1tenth_h2h.observations`, below agents and policies; this module adds their spaces.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.limits import SPEED_MAX, SPEED_MIN, STEER_LIMIT

VIEWS = ("full", "end2race")


def action_space() -> spaces.Box:
    """``(steer [rad], speed [m/s])`` with the limits exposed to agents."""
    return spaces.Box(
        low=np.array([-STEER_LIMIT, SPEED_MIN], dtype=np.float32),
        high=np.array([STEER_LIMIT, SPEED_MAX], dtype=np.float32),
        dtype=np.float32,
    )


class NormalizedActions:
    """The opt-in normalised action space: ``[-1, 1]²`` → (steer × limit, speed in ``[0, v_max]``).

    What an RL library's Gaussian policy expects: ``a[0] = ±1`` is full lock, ``a[1] = -1``
    standstill and ``+1`` ``v_max``. Values outside ``[-1, 1]`` are clipped, NaN stays NaN
    (and is refused by the simulator).

    Args:
        v_max: the speed of ``a[1] = 1``, m/s (default: the car's top speed).
    """

    def __init__(self, v_max: float | None = None) -> None:
        v_max = SPEED_MAX if v_max is None else float(v_max)
        if not 0 < v_max <= SPEED_MAX:
            raise ValueError(f"v_max: expected a speed in (0, {SPEED_MAX}] m/s, got {v_max!r}")
        self.v_max = v_max
        self.space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    def __call__(self, action: np.ndarray) -> np.ndarray:
        """Physical ``(..., 2)`` (steer rad, speed m/s) commands for normalised ``(..., 2)`` actions."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        out = np.empty_like(a)
        out[..., 0] = a[..., 0] * STEER_LIMIT
        out[..., 1] = (a[..., 1] + 1.0) * 0.5 * self.v_max
        return out
def check_action(action, shape: tuple[int, ...], who: str) -> np.ndarray:
    """``action`` as float64 of exactly ``shape`` (``(2,)`` per car, ``(n_envs, 2)`` for the
    VecEnv); every env refuses other shapes, e.g. ``(2, 1)``, the same way."""
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise SimulationError(f"{who} must be numbers of shape {shape} (steer, speed), got {action!r}") from err
    if arr.shape != shape:
        raise SimulationError(f"{who} must have shape {shape} (steer, speed), got shape {arr.shape}")
    return arr


def observation_space(n_beams: int, range_max: float, track_length: float, view: str = "full") -> spaces.Space:
    """The space of one car's observation.

    ``full`` (a Dict):

    ==========  =====  =========================================  =====
    key         shape  meaning                                    unit
    ==========  =====  =========================================  =====
    scan        (B,)   LiDAR ranges, beam layout as the simulator  m
    speed       (1,)   longitudinal speed                          m/s
    pose        (3,)   x, y, yaw in the map frame                  m, rad
    velocity    (2,)   world-frame vx, vy of the centre of gravity m/s
    yaw_rate    (1,)   yaw rate                                    rad/s
    steer       (1,)   current steering angle                      rad
    frenet      (2,)   s along the centerline, d (left positive)   m
    ==========  =====  =========================================  =====

    ``end2race`` (a Box): ``scan`` followed by ``speed``, ``(B + 1,)`` float32 — the
    End2Race policy input (B = 180 with ``beam_stride=8``).
    """
    if view not in VIEWS:
        raise ValueError(f"unknown observation view {view!r}; expected one of {VIEWS}")
    f32 = np.float32
    scan = spaces.Box(0.0, range_max, (n_beams,), f32)
    if view == "end2race":
        low = np.zeros(n_beams + 1, f32)
        high = np.full(n_beams + 1, range_max, f32)
        low[-1], high[-1] = -20.0, 20.0
        return spaces.Box(low, high, dtype=f32)
    inf = np.inf
    return spaces.Dict(
        {
            "scan": scan,
            "speed": spaces.Box(-20.0, 20.0, (1,), f32),
            "pose": spaces.Box(-inf, inf, (3,), f32),
            "velocity": spaces.Box(-inf, inf, (2,), f32),
            "yaw_rate": spaces.Box(-inf, inf, (1,), f32),
            "steer": spaces.Box(-STEER_LIMIT, STEER_LIMIT, (1,), f32),
            "frenet": spaces.Box(np.array([0.0, -inf], f32), np.array([track_length, inf], f32), dtype=f32),
        }
    )
