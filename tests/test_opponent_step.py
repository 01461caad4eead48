"""One opponent step: `HeadToHeadWorlds.step_ego` drives the opponents for every runner."""
from __future__ import annotations

import numpy as np
import pytest

from f1tenth_h2h.agents.context import agent_context
from f1tenth_h2h.envs.core import HeadToHeadWorlds
from f1tenth_h2h.envs.opponents import OpponentPool
from f1tenth_h2h.errors import EnvError
from f1tenth_h2h.sim.simulator import SimConfig
from test_envs import scenario, track  # noqa: F401 (the envs' test track fixture and scenario helper)


class _Raises:
    def __init__(self, speed_scale: float = 1.0) -> None:
        self.speed_scale = speed_scale

    def reset(self, seed=None):
        pass

    def act(self, obs):
        raise RuntimeError("boom")


def test_step_ego_is_the_opponent_pool_acting_on_the_latest_observations(track):
    cfg = SimConfig(beam_stride=8)
    scs = [scenario(seed=1), scenario(alpha_opp=0.8, seed=2)]
    driven = HeadToHeadWorlds(track, 2, sim_config=cfg, opponents=OpponentPool(track, cfg))
    by_hand, pool = HeadToHeadWorlds(track, 2, sim_config=cfg), OpponentPool(track, cfg)
    obs = by_hand.reset_worlds([0, 1], scs, seed=0)
    for w, sc in enumerate(scs):
        pool.reset(sc, world=w, seed=sc.seed)
    driven.reset_worlds([0, 1], scs, seed=0)
    ego = np.array([[0.1, 2.0], [-0.1, 3.0]])
    for _ in range(5):
        actions = np.zeros((2, 2, 2))
        actions[:, 0] = ego
        actions[:, 1], faults = pool.act(scs, {k: v[:, 1] for k, v in obs.items()})
        obs, rew, *_ = by_hand.step(actions, faults=faults)
        got, got_rew, *_ = driven.step_ego(ego)
        np.testing.assert_array_equal(driven.actions, actions)
        np.testing.assert_array_equal(got["pose"], obs["pose"])
        np.testing.assert_array_equal(got_rew, rew)


def test_step_ego_forwards_a_fault_only_for_active_worlds_and_lets_a_hook_change_actions(track):
    cfg = SimConfig(beam_stride=8)
    worlds = HeadToHeadWorlds(track, 2, sim_config=cfg, opponents=OpponentPool(track, cfg, opponent=_Raises))
    worlds.reset_worlds([0, 1], [scenario(), scenario()], seed=0)
    seen = []

    def hook(actions):
        seen.append(actions.copy())
        actions[:, 0, 1] = 1.0

    _, _, term, _, outcomes = worlds.step_ego(np.tile([0.0, 2.0], (2, 1)), active=np.array([True, False]),
                                              before_step=hook)
    assert term.tolist() == [True, False]
    assert outcomes[0]["outcome"] == "opponent_fault" and "boom" in outcomes[0]["opponent_fault"]
    np.testing.assert_array_equal(seen[0][1], 0.0)  # the finished world drives nothing
    assert worlds.actions[0, 0, 1] == 1.0


def test_step_ego_needs_opponents_and_a_reset(track):
    cfg = SimConfig(beam_stride=8)
    with pytest.raises(EnvError, match=r"step_ego: these worlds have no opponents \(opponents=None\); use step\(\)"):
        HeadToHeadWorlds(track, 1, sim_config=cfg).step_ego(np.zeros((1, 2)))
    with pytest.raises(EnvError, match=r"step_ego: reset_worlds\(\) first"):
        HeadToHeadWorlds(track, 1, sim_config=cfg, opponents=OpponentPool(track, cfg)).step_ego(np.zeros((1, 2)))


def test_agent_context_is_what_every_agent_is_built_with(track):
    cfg = SimConfig(beam_stride=8)
    ctx = agent_context(track, cfg, line="left", seed=3)
    assert ctx == dict(track=track, lidar=cfg.lidar, beam_stride=8, control_dt=cfg.control_dt, line="left", seed=3)
    with pytest.raises(TypeError):
        agent_context(track, cfg, track=None)
