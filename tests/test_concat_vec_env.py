"""`ConcatVecEnv`: VecEnvs side by side step, seed, restart and forward attributes as their parts."""
from __future__ import annotations

import numpy as np
import pytest

from f1tenth_h2h.envs.concat_vec_env import ConcatVecEnv
from f1tenth_h2h.envs.vec_env import H2HVecEnv
from f1tenth_h2h.errors import EnvError
from f1tenth_h2h.scenarios import Scenario

TRACK = "procedural:3"


def _scenarios(track: str) -> list[Scenario]:
    return [Scenario(track=track, s0=12.0 * i, delta_s0=3.0, r_opp=line, alpha_opp=0.6, duration=1.0, seed=i)
            for i, line in enumerate(("left", "center", "right"))]


def _parts():
    return [H2HVecEnv(TRACK, 2, _scenarios(TRACK), seed=0),
            H2HVecEnv(TRACK + ":mirror", 3, _scenarios(TRACK + ":mirror"), seed=1)]


def _drive(env, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = [env.reset()]
    for _ in range(steps):
        actions = np.column_stack([rng.uniform(-0.3, 0.3, env.num_envs), rng.uniform(2.0, 6.0, env.num_envs)])
        obs, rewards, dones, infos = env.step(actions.astype(np.float32))
        out += [obs, rewards, dones, [sorted(i) for i in infos]]
    return out


def test_the_concatenation_steps_as_its_parts_do():
    env = ConcatVecEnv(_parts())
    assert env.num_envs == 5 and list(env.bounds) == [0, 2, 5]
    got = _drive(env, 60)  # 40 steps a 1 s episode: some worlds restart on the way
    a, b = _parts()
    rng = np.random.default_rng(0)
    want = [np.concatenate([a.reset(), b.reset()])]
    for _ in range(60):
        actions = np.column_stack([rng.uniform(-0.3, 0.3, 5), rng.uniform(2.0, 6.0, 5)]).astype(np.float32)
        ra, rb = a.step(actions[:2]), b.step(actions[2:])
        want += [np.concatenate([ra[0], rb[0]]), np.concatenate([ra[1], rb[1]]), np.concatenate([ra[2], rb[2]]),
                 [sorted(i) for i in ra[3] + rb[3]]]
    for g, w in zip(got, want):
        if isinstance(g, list):
            assert g == w
        else:
            np.testing.assert_array_equal(g, w)
    assert any(np.any(g) for g in got[3::4])  # episodes ended and restarted: the comparison covers resets
    assert [e["scenario"]["track"] for e in env.reset_infos] == [TRACK] * 2 + [TRACK + ":mirror"] * 3


def test_restart_replays_and_seeds_split_by_world():
    env = ConcatVecEnv(_parts())
    env.reset()
    env.step(np.tile(np.float32([0.1, 4.0]), (5, 1)))
    state = env.restart_state()
    first = env.restart(state)
    again = ConcatVecEnv(_parts())
    again.reset()
    np.testing.assert_array_equal(again.restart(state), first)
    with pytest.raises(EnvError, match="2 parts"):
        env.restart({"parts": [state["parts"][0]]})

    env.seed(11)
    seeded = env.reset()
    env.seed(11)
    np.testing.assert_array_equal(env.reset(), seeded)  # a seeded reset replays its scenarios
    a, b = _parts()
    a.seed(11)
    b.seed(13)  # world 2 is the mirror part's first: seed 11 + 2
    np.testing.assert_array_equal(seeded, np.concatenate([a.reset(), b.reset()]))


def test_attributes_reach_the_part_holding_the_world():
    env = ConcatVecEnv(_parts())
    tracks = [t.name for t in env.get_attr("track")]
    assert tracks == [TRACK] * 2 + [TRACK + ":mirror"] * 3
    assert [t.name for t in env.get_attr("track", [4, 0])] == [TRACK + ":mirror", TRACK]
    assert env.env_is_wrapped(object) == [False] * 5
    assert len(env.get_images()) == 5


def test_parts_must_agree_on_their_spaces():
    with pytest.raises(EnvError, match="one or more"):
        ConcatVecEnv([])
    with pytest.raises(EnvError, match="other spaces"):
        ConcatVecEnv([H2HVecEnv(TRACK, 1, seed=0), H2HVecEnv(TRACK, 1, seed=0, view="full")])
    env = ConcatVecEnv(_parts())
    env.reset()
    with pytest.raises(EnvError, match="one row per env"):
        env.step_async(np.zeros((3, 2), np.float32))


def test_a_part_that_cannot_restart_is_named():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from f1tenth_h2h.envs.single import H2HEnv

    h2h = H2HVecEnv(TRACK, 1, _scenarios(TRACK), seed=0)
    dummy = DummyVecEnv([lambda: H2HEnv(TRACK, scenarios=_scenarios(TRACK))])
    env = ConcatVecEnv([h2h, dummy])  # the single-agent env has the VecEnv's spaces
    with pytest.raises(EnvError, match=r"parts \[1\] \(DummyVecEnv\) have no restart_state"):
        env.restart_state()
