"""Pure Pursuit on a reference line: the scenario opponent (paper §III-A) and the expert's tracker."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from f1tenth_h2h.agents.base import SPEED_MAX, SPEED_MIN, STEER_LIMIT, WHEELBASE, resolve_reference
from f1tenth_h2h.errors import AgentError

if TYPE_CHECKING:
    from f1tenth_h2h.track.reference import ReferenceLine
    from f1tenth_h2h.track.track import Track

_HINT_WINDOW = 2.0  # m searched around last step's s; a car moves < 0.5 m per 40 Hz step
_LOST = 1.0  # m off the line after a windowed search → search globally (e.g. world reset)


def pure_pursuit_steer(
    pose: np.ndarray, target: np.ndarray, wheelbase: float, steer_limit: float = STEER_LIMIT
) -> np.ndarray:
    """Classic Pure Pursuit steering ``δ = atan(2·L·sin(α) / l_d)``, batched.

    Args:
        pose: ``(K, 3)`` ``x, y, yaw`` (m, m, rad).
        target: ``(K, 2)`` goal points in the world frame (m).
        wheelbase: ``L`` in metres.

    Returns:
        ``(K,)`` steering angles in rad, clipped to ``±steer_limit``; ``α`` is the
        target's bearing from the heading and ``l_d`` its distance.
    """
    dx = target[:, 0] - pose[:, 0]
    dy = target[:, 1] - pose[:, 1]
    alpha = np.arctan2(dy, dx) - pose[:, 2]
    dist = np.maximum(np.hypot(dx, dy), 1e-6)
    return np.clip(np.arctan(2.0 * wheelbase * np.sin(alpha) / dist), -steer_limit, steer_limit)


class PurePursuit:
    """Follows a reference line's path and speed profile using the map pose only.

    The lookahead point lies ``l_d = clip(min + gain·v, min, max)`` metres ahead along
    the line from the car's projection; speed is ``speed_scale`` × the line's profile
    speed there, capped at ``speed_cap``.

    Args:
        track: a :class:`~f1tenth_h2h.track.track.Track`; its ``line`` reference line is used.
        line: ``"left"``, ``"center"`` or ``"right"``.
        speed_scale: ``α`` multiplying the profile speed (scenario opponents use 0.4–0.8).
        speed_cap: optional top speed in m/s.
        lookahead: ``(min m, gain s, max m)``; the default suits 7.5 m/s on 2.2 m tracks.
        wheelbase: ``L`` in metres (default `WHEELBASE`, the car's lf + lr = 0.33).
        reference: a ready :class:`~f1tenth_h2h.track.reference.ReferenceLine` instead
            of ``track`` + ``line`` (anything with ``.curve`` and ``.speed_at``).
    """

    batched = True

    def __init__(
        self,
        track: "Track | None" = None,
        *,
        line: str = "center",
        speed_scale: float = 1.0,
        speed_cap: float | None = None,
        lookahead: tuple[float, float, float] = (0.6, 0.15, 2.0),
        wheelbase: float = WHEELBASE,
        reference: "ReferenceLine | Any | None" = None,
    ) -> None:
        reference = resolve_reference(track, line, reference, "PurePursuit")
        if not speed_scale >= 0:
            raise AgentError(f"PurePursuit speed_scale must be >= 0, got {speed_scale!r}")
        if len(lookahead) != 3 or not 0 < lookahead[0] <= lookahead[2] or lookahead[1] < 0:
            raise AgentError(f"PurePursuit lookahead must be (min > 0, gain >= 0, max >= min), got {lookahead!r}")
        if not wheelbase > 0:
            raise AgentError(f"PurePursuit wheelbase must be positive metres, got {wheelbase!r}")
        self.reference = reference
        self.line = getattr(reference, "name", line)
        self.speed_scale = float(speed_scale)
        self.speed_cap = SPEED_MAX if speed_cap is None else min(float(speed_cap), SPEED_MAX)
        self.lookahead = tuple(float(x) for x in lookahead)
        self.wheelbase = float(wheelbase)
        self._hint: np.ndarray | None = None

    def reset(self, seed: int | None = None) -> None:
        """Forget the arc-length hints (the next projection is a global search)."""
        self._hint = None

    def _project(self, xy: np.ndarray) -> np.ndarray:
        curve = self.reference.curve
        if self._hint is None or len(self._hint) != len(xy):
            s, _ = curve.project(xy)
            return np.asarray(s, dtype=float)
        s, d = curve.project(xy, s_hint=self._hint, window=_HINT_WINDOW)
        s, d = np.array(s, dtype=float), np.asarray(d, dtype=float)
        lost = np.abs(d) > _LOST
        if lost.any():
            s[lost], _ = curve.project(xy[lost])
        return s

    def act_batch(self, obs: dict) -> np.ndarray:
        """``(K, 2)`` actions for a batched observation (uses ``obs["pose"] (K, 3)`` and ``obs["speed"]``)."""
        pose = np.asarray(obs["pose"], dtype=float).reshape(-1, 3)
        speed = np.asarray(obs["speed"], dtype=float).reshape(-1)
        s = self._project(pose[:, :2])
        self._hint = s
        lo, gain, hi = self.lookahead
        ld = np.clip(lo + gain * np.abs(speed), lo, hi)
        target = np.asarray(self.reference.curve.position(s + ld), dtype=float).reshape(-1, 2)
        steer = pure_pursuit_steer(pose, target, self.wheelbase)
        v = np.minimum(self.speed_scale * np.asarray(self.reference.speed_at(s), dtype=float), self.speed_cap)
        return np.stack([steer, np.clip(v, SPEED_MIN, SPEED_MAX)], axis=-1)

    def act(self, obs: dict) -> np.ndarray:
        """``(steer, speed)`` for one car."""
        return self.act_batch({"pose": obs["pose"], "speed": obs["speed"]})[0]
