"""Pure Pursuit: the steady state on a circle, steering signs, speed limits, batching."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CIRCLE_RADIUS as R

from f1tenth_h2h.agents.pure_pursuit import PurePursuit, pure_pursuit_steer
from f1tenth_h2h.errors import AgentError


def _on_circle(phi: float, yaw_offset: float = 0.0, radius: float = R) -> tuple:
    return (radius * math.cos(phi), radius * math.sin(phi), phi + math.pi / 2 + yaw_offset)


@pytest.mark.parametrize("speed", [0.0, 4.0, 7.5])
def test_pure_pursuit_steady_state_on_a_circle(circle, speed):
    pp = PurePursuit(reference=circle)
    steer, v = pp.act({"pose": np.array(_on_circle(0.7)), "speed": np.array([speed])})
    assert steer == pytest.approx(math.atan(0.33 / R), abs=1e-4)
    assert v == pytest.approx(4.0)


def test_pure_pursuit_sign_and_speed_limits(circle):
    assert pure_pursuit_steer(np.array([[0.0, 0, 0]]), np.array([[1.0, 1.0]]), 0.33)[0] > 0  # target left
    assert pure_pursuit_steer(np.array([[0.0, 0, 0]]), np.array([[1.0, -1.0]]), 0.33)[0] < 0
    pp = PurePursuit(reference=circle, speed_scale=0.6)
    speed = np.array([2.0])
    left = pp.act({"pose": np.array(_on_circle(1.0, yaw_offset=-0.3)), "speed": speed})  # heading right of line
    pp.reset()
    right = pp.act({"pose": np.array(_on_circle(1.0, yaw_offset=+0.5)), "speed": speed})
    assert left[0] > math.atan(0.33 / R) and right[0] < 0
    assert left[1] == pytest.approx(0.6 * 4.0)
    capped = PurePursuit(reference=circle, speed_cap=1.5).act({"pose": np.array(_on_circle(1.0)), "speed": speed})
    assert capped[1] == 1.5


def test_pure_pursuit_batched_equals_single_and_recovers_after_teleport(circle):
    rng = np.random.default_rng(0)
    poses = np.array([_on_circle(p, rng.normal(0, 0.2), R + rng.normal(0, 0.4)) for p in rng.uniform(0, 6, 6)])
    speeds = rng.uniform(0, 8, (6, 1))
    batched = PurePursuit(reference=circle)
    out = batched.act_batch({"pose": poses, "speed": speeds})
    single = [PurePursuit(reference=circle).act({"pose": p, "speed": s}) for p, s in zip(poses, speeds)]
    np.testing.assert_allclose(out, np.array(single), atol=1e-12)
    out2 = batched.act_batch({"pose": poses[::-1].copy(), "speed": speeds[::-1].copy()})  # all worlds "reset"
    np.testing.assert_allclose(out2, out[::-1], atol=1e-9)


def test_pure_pursuit_needs_a_line():
    with pytest.raises(AgentError, match="PurePursuit needs a track"):
        PurePursuit()
    with pytest.raises(AgentError, match="lookahead"):
        PurePursuit(reference=object(), lookahead=(1.0, 0.1, 0.5))

