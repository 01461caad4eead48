"""A constant-action agent: it depends on f1tenth_h2h only through the protocol."""
from __future__ import annotations


class ConstantAgent:
    """Drives with a fixed steering angle at ``speed_scale`` × ``speed``.

    It declares ``speed_scale`` so that ``make_agent`` passes the env's value, and no
    ``track``, so the track is not passed.
    """

    def __init__(self, steer: float = 0.05, speed: float = 2.0, speed_scale: float = 1.0) -> None:
        self.steer = steer
        self.speed = speed * speed_scale

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset."""

    def act(self, obs: dict) -> tuple[float, float]:
        """The same action every step."""
        return (self.steer, self.speed)
