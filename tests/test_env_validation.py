"""Envs and evaluation: sound physics reaches observations, bad input is refused with package errors."""
from __future__ import annotations

import re

import numpy as np
import pytest

from f1tenth_h2h.envs import H2HParallelEnv
from f1tenth_h2h.envs.core import RL_MIN_SPEED
from f1tenth_h2h.sim.simulator import SLIP_LIMIT, YAW_RATE_LIMIT, SimConfig
from test_envs import scenario, track  # noqa: F401 (the shared scenario helper and track fixture)


# ------------------------------------------------------------------ physics that must not run away
def test_envs_do_not_reverse_by_default(track):
    """min_speed: 0 in the envs (raw simulator: the gym's -5); reverse commands stop the car."""
    env = H2HParallelEnv(track, [scenario(ego_speed0=2.0)], beam_stride=8)
    assert RL_MIN_SPEED == 0.0 and env.worlds.config.speed_limits == (0.0, 17.9)
    obs, _ = env.reset(seed=0)
    for _ in range(40):
        obs, _, term, trunc, infos = env.step({"ego": np.array([0.3, -5.0]), "opponent": np.array([0.0, 0.0])})
        assert obs["ego"]["speed"][0] >= 0.0
        if not env.agents:
            break
    assert infos["ego"].get("collision_kind") != "diverged"


def test_reversing_in_the_env_ends_as_diverged_with_sound_observations(track):
    """Reverse allowed (min_speed=-5): the linear-tyre model runs away; the episode ends at
    once as a collision of kind ``diverged`` (before: yaw rate 3e198, outcome ``follow``)."""
    env = H2HParallelEnv(track, [scenario(duration=5.0)], sim_config=SimConfig(beam_stride=8, min_speed=-5.0))
    obs, _ = env.reset(seed=0)
    for step in range(200):
        obs, _, term, _, infos = env.step({"ego": np.array([0.4, -5.0]), "opponent": np.array([0.0, 0.0])})
        for o in obs.values():
            for value in o.values():
                assert np.isfinite(value).all()
            assert abs(o["yaw_rate"][0]) <= YAW_RATE_LIMIT
        if not env.agents:
            break
    assert term["ego"] and step < 20
    assert infos["ego"]["outcome"] == "collision" and infos["ego"]["collision_kind"] == "diverged"
    assert abs(env.worlds.sim.state[0, 0, 6]) <= SLIP_LIMIT
