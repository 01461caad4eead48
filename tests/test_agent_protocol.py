"""The driving protocol: action checks, SafeAgent faults, batched acting, observations."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from agent_helpers import W, Scripted, agent_obs, stack_obs

from f1tenth_h2h.agents import SafeAgent, act_batch, beam_angles, clip_action, obs_to_vector, validate_action
from f1tenth_h2h.agents.checks import corridor_segments, synthetic_scan
from f1tenth_h2h.errors import AgentError


# --- actions ------------------------------------------------------------------------------
def test_validate_action_accepts_pairs_and_float32_limits():
    assert validate_action((0.1, 3.0)).tolist() == [0.1, 3.0]
    out = validate_action(np.clip(np.array([1.0, 30.0], np.float32), [-0.4189, -5], [0.4189, 17.9]))
    assert out[0] <= 0.4189 and out[1] <= 17.9  # float32 rounding past the limit is clipped, not a fault


@pytest.mark.parametrize(
    "action, message",
    [
        ("fast", "opponent agent X returned 'fast', which is not a numeric (steer, speed) pair"),
        ((0.1, 2.0, 3.0), "opponent agent X returned an action of shape (3,); expected (2,) = (steer, speed)"),
        ((np.array([0.1]), np.array([2.0])), "shape (2, 1)"),
        ((float("nan"), 2.0), "opponent agent X returned steer=nan (not finite)"),
        ((0.0, float("inf")), "returned speed=inf (not finite)"),
        ((0.0, 25.0), "returned speed=25, outside the allowed range [-5.0, 17.9]"),
        ((-0.5, 1.0), "returned steer=-0.5, outside the allowed range [-0.4189, 0.4189]"),
    ],
)
def test_validate_action_names_the_problem(action, message):
    with pytest.raises(AgentError, match=re.escape(message)):
        validate_action(action, source="opponent agent X")


def test_clip_action():
    assert clip_action([1.0, float("nan")]).tolist() == [0.4189, 0.0]
    assert clip_action([[-1.0, -9.0], [0.1, 99.0]]).tolist() == [[-0.4189, -5.0], [0.1, 17.9]]


@pytest.mark.parametrize(
    "output, fault",
    [
        (ZeroDivisionError("boom"), "opponent agent Scripted raised ZeroDivisionError: boom"),
        ((float("nan"), 1.0), "steer=nan (not finite)"),
        ((1.0,), "shape (1,)"),
        ((0.0, 40.0), "speed=40, outside the allowed range [-5.0, 17.9]"),
    ],
)
def test_safe_agent_turns_failures_into_faults(output, fault):
    safe = SafeAgent(Scripted([output]))
    action, got = safe.act(agent_obs(180))
    assert action.tolist() == [0.0, 0.0]
    assert fault in got and got.startswith("opponent agent Scripted")


def test_safe_agent_passes_good_actions_and_reset_faults():
    safe = SafeAgent(Scripted([(0.2, 3.0)]), role="ego")
    assert safe.reset(seed=1) is None
    action, fault = safe.act(agent_obs(180))
    assert action.tolist() == [0.2, 3.0] and fault is None
    assert safe.reset(seed=-1) == "ego agent Scripted raised RuntimeError in reset: bad seed"


def test_safe_agent_batch_faults_per_world():
    obs = stack_obs([agent_obs(180)] * 3)
    looped = SafeAgent(Scripted([(0.1, 1.0), ValueError("x"), (0.0, float("nan"))]))
    actions, faults = looped.act_batch(obs)
    assert actions.tolist() == [[0.1, 1.0], [0.0, 0.0], [0.0, 0.0]]
    assert faults[0] is None and "ValueError: x" in faults[1] and "speed=nan" in faults[2]
    batched = SafeAgent(Scripted([np.array([[0.1, 1.0], [0.0, 99.0], [0.2, 2.0]])], batched=True))
    actions, faults = batched.act_batch(obs)
    assert actions.tolist() == [[0.1, 1.0], [0.0, 0.0], [0.2, 2.0]]
    assert [f is None for f in faults] == [True, False, True]
    wrong = SafeAgent(Scripted([np.zeros((2, 2))], batched=True))
    assert all("shape (2, 2); expected (3, 2)" in f for f in wrong.act_batch(obs)[1])


def test_act_batch_helper_loops_over_unbatched_agents():
    agent = Scripted([(0.1, 1.0), (0.2, 2.0)])
    assert act_batch(agent, stack_obs([agent_obs(180)] * 2)).tolist() == [[0.1, 1.0], [0.2, 2.0]]


# --- observations -------------------------------------------------------------------------
def test_beam_angles_layouts():
    a = beam_angles(1440)
    assert a[0] == -math.pi and a[720] == 0.0 and a[360] == pytest.approx(-math.pi / 2)
    g = beam_angles(1080, fov=math.radians(270), layout="gym")
    assert g[0] == pytest.approx(-math.radians(135)) and g[-1] == pytest.approx(math.radians(135))
    with pytest.raises(AgentError, match="unknown LiDAR layout 'fan'"):
        beam_angles(10, layout="fan")


def test_obs_to_vector_takes_every_8th_beam_then_speed():
    obs = {"scan": np.arange(1440, dtype=np.float32), "speed": np.array([3.5], np.float32)}
    vec = obs_to_vector(obs)
    assert vec.shape == (181,) and vec.dtype == np.float32
    assert vec[:3].tolist() == [0, 8, 16] and vec[-1] == 3.5
    view = {"scan": obs["scan"][::8], "speed": obs["speed"]}
    assert np.array_equal(obs_to_vector(view), vec)  # the simulator's 180-beam view gives the same
    batched = obs_to_vector({"scan": np.stack([obs["scan"]] * 4), "speed": np.ones((4, 1))})
    assert batched.shape == (4, 181)
    with pytest.raises(AgentError, match="cannot reduce a 1000-beam scan to 180 beams"):
        obs_to_vector({"scan": np.zeros(1000), "speed": np.zeros(1)})
    with pytest.raises(AgentError, match="observation lacks key 'speed'"):
        obs_to_vector({"scan": np.zeros(180)})


def test_synthetic_scan_is_exact_in_a_corridor():
    scan = synthetic_scan(corridor_segments(), np.zeros(3), 1440)
    assert scan[360] == pytest.approx(W) and scan[1080] == pytest.approx(W)  # right and left walls
    assert scan[720] == 10.0 and scan[720 + 120] == pytest.approx(W / math.sin(math.radians(30)), rel=1e-6)

