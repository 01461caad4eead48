"""Envs and evaluation: sound physics reaches observations, bad input is refused with package errors."""
from __future__ import annotations

import re

import numpy as np
import pytest

from f1tenth_h2h.envs import H2HEnv, H2HParallelEnv
from f1tenth_h2h.envs.core import RL_MIN_SPEED
from f1tenth_h2h.envs.vec_env import H2HVecEnv
from f1tenth_h2h.errors import EnvError, ScenarioError, SimulationError, TrackNotFoundError
from f1tenth_h2h.evaluation import evaluate
from f1tenth_h2h.scenarios import ScenarioSet
from f1tenth_h2h.sim.simulator import SLIP_LIMIT, YAW_RATE_LIMIT, SimConfig
from test_envs import TRACK, scenario, track  # noqa: F401 (the shared scenario helper and track fixture)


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


@pytest.mark.parametrize("min_speed", [None, -5.0])
def test_random_actions_in_the_vecenv_give_sound_observations(track, min_speed):
    """Random actions, as from an untrained PPO policy (before: 5 of 8 worlds diverged or at 1e170)."""
    venv = H2HVecEnv(track, 8, sim_config=SimConfig(beam_stride=8, min_speed=min_speed, threads=1), seed=0)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    kinds = set()
    for k in range(120):
        if k % 8 == 0:
            a = np.stack([rng.uniform(-0.42, 0.42, 8), rng.uniform(-5.0, 17.9, 8)], axis=-1)
        obs, _, dones, infos = venv.step(a)
        assert np.isfinite(obs).all() and np.abs(obs[:, -1]).max() <= 21.0
        sim = venv.worlds.sim
        assert np.isfinite(sim.state).all() and np.abs(sim.state[..., 5]).max() <= YAW_RATE_LIMIT
        kinds |= {info["collision_kind"] for info, done in zip(infos, dones) if done}
    assert kinds <= {None, "wall", "car", "diverged"}


# ------------------------------------------------------------------ scenarios the envs and evaluate() refuse
def _raises(message: str):
    return pytest.raises(ScenarioError, match=re.escape(message))


def test_evaluate_checks_the_sets_lap_length_like_the_envs(track):
    """A set laid out on another lap is refused by evaluate() too (it scored overtakes before)."""
    sset = ScenarioSet("other_lap_v1", 1, (scenario(),), track_lengths={TRACK: track.length * 1.14})
    message = f"other_lap_v1: track_lengths['{TRACK}']: set was made for a {track.length * 1.14:.3f} m lap"
    with _raises(message):
        H2HParallelEnv(track, sset, beam_stride=8)
    with _raises(message):
        evaluate("pure_pursuit", sset, progress=False)


def test_gaps_and_starts_that_do_not_fit_the_lap_are_refused(track):
    half = track.length / 2
    with _raises(f"delta_s0: expected |delta_s0| < half the lap ({half:g} m on {TRACK}), got {half + 1:g}"):
        H2HParallelEnv(track, [scenario(delta_s0=half + 1)], beam_stride=8)
    with _raises(f"s0: expected an arc length within the lap, [0, {track.length:g}] m on {TRACK}, got 5000"):
        H2HParallelEnv(track, [scenario(s0=5000.0)], beam_stride=8)
    with _raises(f"got {half + 1:g}"):
        evaluate("pure_pursuit", [scenario(delta_s0=half + 1)], progress=False)
    with _raises("scenarios: expected at least one scenario, got an empty list"):
        H2HParallelEnv(track, [], beam_stride=8)


def test_cars_overlapping_at_the_start_are_refused(track):
    """Δs0 = 0 on one line put both cars in one place and scored a collision against the ego."""
    env = H2HParallelEnv(track, [scenario(delta_s0=0.0, r_opp="center")], beam_stride=8)
    with _raises("the cars overlap at the start (delta_s0 = 0 m, ego on 'center', opponent on 'center'"):
        env.reset(seed=0)
    env.reset(seed=0, options={"scenario": scenario(delta_s0=0.0, r_opp="left")})  # side by side is fine
    with _raises("delta_s0 = 0.3 m"):
        env.reset(options={"scenario": scenario(delta_s0=0.3, r_opp="center")})


# ------------------------------------------------------------------ package errors instead of raw ones
@pytest.mark.parametrize("shape", [(2, 1), (1, 2), (3,), ()])
def test_all_envs_refuse_the_same_wrong_action_shapes(track, shape):
    """(2, 1) and (1, 2) were reshaped by the ParallelEnv/gym env but refused by the VecEnv."""
    bad = np.ones(shape)
    penv = H2HParallelEnv(track, [scenario()], beam_stride=8)
    penv.reset(seed=0)
    with pytest.raises(SimulationError, match=re.escape(f"action of 'ego' must have shape (2,) (steer, speed), got shape {shape}")):
        penv.step({"ego": bad, "opponent": np.zeros(2)})
    env = H2HEnv(track, [scenario()])
    env.reset(seed=0)
    with pytest.raises(SimulationError, match=re.escape(f"got shape {shape}")):
        env.step(bad)
    venv = H2HVecEnv(track, 2, [scenario()])
    venv.reset()
    with pytest.raises(SimulationError, match=re.escape(f"actions (one row per env) must have shape (2, 2) (steer, speed), got shape {np.ones((2, *shape)).shape}")):
        venv.step(np.ones((2, *shape)))
    with pytest.raises(SimulationError, match="must be numbers of shape"):
        penv.step({"ego": "fast", "opponent": np.zeros(2)})


def test_step_before_reset_is_an_env_error(track):
    for env, action in ((H2HEnv(track, [scenario()]), np.zeros(2)),
                        (H2HVecEnv(track, 2, [scenario()]), np.zeros((2, 2))),
                        (H2HParallelEnv(track, [scenario()], beam_stride=8), None)):
        with pytest.raises(EnvError, match=re.escape("step() called before reset()")):
            if action is None:
                env.step({"ego": np.zeros(2), "opponent": np.zeros(2)})
            else:
                env.step(action)


def test_reset_takes_a_scenario_dict(track):
    env = H2HParallelEnv(track, [scenario()], beam_stride=8)
    _, infos = env.reset(seed=0, options={"scenario": scenario(s0=30.0).to_dict()})
    assert env.scenario.s0 == 30.0 and infos["ego"]["scenario"]["s0"] == 30.0
    with _raises("bogus: unknown scenario field"):
        env.reset(options={"scenario": {**scenario().to_dict(), "bogus": 1}})
    with _raises("options['scenario']: expected a Scenario or a dict of its fields, got int"):
        env.reset(options={"scenario": 3})


@pytest.mark.parametrize("make", [lambda: H2HParallelEnv(42), lambda: H2HEnv(42), lambda: H2HVecEnv(42, 2)])
def test_a_track_of_another_type_is_refused(make):
    # track=None is the default (the scenarios' track, else procedural:0: tests/test_env_api.py)
    with pytest.raises(TrackNotFoundError, match=re.escape("track must be a track name (e.g. 'Austin', 'procedural:0'), a track folder path or a Track, got 42")):
        make()
