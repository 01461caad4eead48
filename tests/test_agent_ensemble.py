"""EnsembleAgent: the weighted mean of its members' actions, each member keeping its own state."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from f1tenth_h2h.agents import EnsembleAgent, make_agent  # noqa: E402
from f1tenth_h2h.agents.learned import LearnedAgent  # noqa: E402
from f1tenth_h2h.errors import AgentError  # noqa: E402
from f1tenth_h2h.evaluation.head_to_head import run_chunk  # noqa: E402
from f1tenth_h2h.policies.checkpoint import save_policy  # noqa: E402
from test_export import real_obs, rollout, scenarios, tiny_net  # noqa: E402, F401  (real_obs: a fixture)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture
def ckpts(tmp_path):
    return [save_policy(tmp_path / f"m{i}.ckpt", tiny_net("gru", seed=i, gentle=True)) for i in range(3)]


def test_the_action_is_the_weighted_mean_of_the_members(ckpts, real_obs):
    alone = [rollout(LearnedAgent(p), real_obs) for p in ckpts]
    assert not np.allclose(alone[0], alone[1])  # the members differ, so the mean is a real check
    np.testing.assert_allclose(rollout(EnsembleAgent(ckpts), real_obs), np.mean(alone, axis=0), rtol=1e-6, atol=1e-7)
    weighted = EnsembleAgent(ckpts, weights=[3, 1, 0])
    np.testing.assert_allclose(rollout(weighted, real_obs), 0.75 * alone[0] + 0.25 * alone[1], rtol=1e-6, atol=1e-7)
    # reset starts every member over: the same rollout again
    np.testing.assert_allclose(rollout(weighted, real_obs), 0.75 * alone[0] + 0.25 * alone[1], rtol=1e-6, atol=1e-7)


def test_made_by_name_with_a_speed_scale_and_races(ckpts, real_obs):
    agent = make_agent("ensemble", paths=ckpts[:2], speed_scale=0.5, track=None)
    assert agent.recurrent and agent.name == "EnsembleAgent(m0.ckpt, m1.ckpt)"
    plain = EnsembleAgent(ckpts[:2])
    np.testing.assert_allclose(rollout(agent, real_obs), rollout(plain, real_obs) * [1.0, 0.5], rtol=1e-6)
    records = run_chunk("ensemble", scenarios(2), ego_kwargs={"paths": [str(p) for p in ckpts]})
    assert len(records) == 2 and all(r["progress"] > 0 for r in records)


@pytest.mark.parametrize("paths, weights, match", [
    ("one.ckpt", None, "two or more"),
    ([], None, "two or more"),
    (None, [1.0], "2 non-negative"),
    (None, [1.0, -1.0], "2 non-negative"),
    (None, [0.0, 0.0], "not all 0"),
    (None, [1.0, float("nan")], "non-negative"),
])
def test_bad_members_and_weights_are_named(ckpts, paths, weights, match):
    with pytest.raises(AgentError, match=match):
        EnsembleAgent(ckpts[:2] if paths is None else paths, weights=weights)


def test_a_missing_member_file_is_named(ckpts, tmp_path):
    with pytest.raises(AgentError, match="nope.ckpt does not exist"):
        EnsembleAgent([ckpts[0], tmp_path / "nope.ckpt"])
