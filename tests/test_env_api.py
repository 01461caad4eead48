"""The API a researcher reaches for: opponent overrides, set names, inferred tracks, seeds,
track-folder scenario sets, the one random sampler, and the RL ergonomics of the envs."""
from __future__ import annotations

import inspect
import pydoc
import re
import warnings

import gymnasium
import numpy as np
import pytest

import f1tenth_h2h
from f1tenth_h2h.agents.follow_the_gap import FollowTheGap
from f1tenth_h2h.agents.pure_pursuit import PurePursuit
from f1tenth_h2h.envs import H2HEnv, H2HParallelEnv, H2HVecEnv
from f1tenth_h2h.envs.scenario_source import ScenarioSource
from f1tenth_h2h.errors import ScenarioError, ScenarioParameterWarning
from f1tenth_h2h.evaluation import evaluate
from f1tenth_h2h.limits import STEER_LIMIT
from f1tenth_h2h.scenarios import ScenarioSampler, load_scenario_set, save_scenario_set
from f1tenth_h2h.scenarios.sampler import PAPER_ALPHAS
from test_envs import TRACK, scenario, track  # noqa: F401 (the envs' test track, scenario helper and fixture)

def opponent_agent(env, sc):
    return env.opponents.agent_for(sc).agent


# ------------------------------------------------------------ opponent= / opponent_kwargs=
def test_gym_make_vecenv_take_an_opponent_override(track):
    sc = scenario()
    env = gymnasium.make("f1tenth_h2h/H2H-v0", track=TRACK, scenarios=[sc], opponent="follow_the_gap")
    env.reset(seed=0)
    assert isinstance(opponent_agent(env.unwrapped, sc), FollowTheGap)
    assert isinstance(opponent_agent(H2HEnv(track, [sc]), sc), PurePursuit)  # the scenario's own
    venv = H2HVecEnv(track, 2, [sc], opponent="pure_pursuit", opponent_kwargs={"line": "right"})
    venv.reset()
    assert opponent_agent(venv, sc).line == "right"  # opponent_kwargs win over the scenario's r_opp


def test_evaluate_takes_an_opponent_override_and_records_it(track):
    scs = [scenario(s0=5.0 + 10 * i, seed=i, scenario_id=f"o/{i}") for i in range(2)]
    base = evaluate("pure_pursuit", scs, progress=False)
    ftg = evaluate("pure_pursuit", scs, progress=False, opponent="follow_the_gap")
    assert {r["opponent"] for r in base.records} == {"pure_pursuit"}
    assert {r["opponent"] for r in ftg.records} == {"follow_the_gap"}
    assert [r["opponent_progress"] for r in ftg.records] != [r["opponent_progress"] for r in base.records]


def test_bad_opponent_arguments_are_refused(track):
    from f1tenth_h2h.errors import AgentError

    with pytest.raises(AgentError, match=re.escape("opponent_kwargs: expected a dict of constructor arguments, got list")):
        H2HEnv(track, [scenario()], opponent="pure_pursuit", opponent_kwargs=["line"])
    with pytest.raises(AgentError, match=re.escape("unknown agent 'folow_the_gap'. Did you mean 'follow_the_gap'?")):
        evaluate("pure_pursuit", [scenario()], progress=False, opponent="folow_the_gap")


# ---------------------------------------------------------- α_opp an opponent cannot honour
class ConstantOpponent:
    """Declares no speed_scale: it drives the same whatever α_opp says."""

    def __init__(self, track=None) -> None:
        pass

    def reset(self, seed=None) -> None:
        pass

    def act(self, obs):
        return (0.0, 1.0)


def test_opponent_without_speed_scale_warns_once(track):
    class Unscaled(ConstantOpponent):
        pass

    scs = [scenario(alpha_opp=a, seed=i) for i, a in enumerate((0.4, 0.6))]
    with pytest.warns(ScenarioParameterWarning) as caught:
        evaluate("pure_pursuit", scs, progress=False, opponent=Unscaled)
        H2HEnv(track, scs, opponent=Unscaled).reset(seed=0)
    msgs = [str(w.message) for w in caught if w.category is ScenarioParameterWarning]
    assert len(msgs) == 1
    assert "Unscaled' does not declare a 'speed_scale' constructor argument, so it ignores the scenarios' alpha_opp=0.4" in msgs[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", ScenarioParameterWarning)
        evaluate("pure_pursuit", scs[:1], progress=False, opponent="follow_the_gap")  # declares it: silent
        evaluate("pure_pursuit", [scenario(alpha_opp=1.0)], progress=False, opponent=ConstantOpponent)  # α = 1: nothing to honour


# ------------------------------------------------------- scenario-set names, inferred tracks
def test_set_name_or_file_and_the_track_is_inferred(tmp_path, track):
    scs = [scenario(s0=float(s), scenario_id=f"t/{s}") for s in (5, 15)]
    path = save_scenario_set(scs, tmp_path / "mine_v1.json", version=1, track_lengths={TRACK: track.length})
    env = H2HParallelEnv(scenarios=str(path))  # no track=: the set's one track
    assert env.track is track and len(env.source) == 2
    venv = H2HVecEnv(n_envs=2, scenarios=path)
    assert venv.track is track
    assert gymnasium.make("f1tenth_h2h/H2H-v0", scenarios=str(path)).unwrapped.track is track
    assert H2HParallelEnv().track.name == "procedural:0"  # neither: the default track
    many = load_scenario_set("procedural_grid_v1")
    with pytest.raises(ScenarioError, match=re.escape("track: not given, and the scenarios are on 10 tracks")):
        H2HParallelEnv(scenarios=many)


@pytest.mark.paper_tracks
def test_paper_set_by_name():
    env = gymnasium.make("f1tenth_h2h/H2H-v0", scenarios="austin_grid_v1")
    assert env.unwrapped.track.name == "Austin" and len(env.unwrapped.parallel.source) == 720


# ---------------------------------------------------------------------- same seed, same episode
def test_seeded_reset_replays_the_same_scenario(track):
    scs = [scenario(s0=float(s), seed=s) for s in (5, 25, 45)]
    par = H2HParallelEnv(track, scs, beam_stride=8)
    gym_env = H2HEnv(track, scs)
    for env in (par, gym_env):
        first = env.reset(seed=0)
        sc0 = (env.parallel if env is gym_env else env).scenario
        env.reset()
        second = env.reset(seed=0)
        assert (env.parallel if env is gym_env else env).scenario == sc0 == scs[0]
        obs_a = first[0]["ego"] if env is par else first[0]
        obs_b = second[0]["ego"] if env is par else second[0]
        np.testing.assert_array_equal(obs_a["scan"] if env is par else obs_a, obs_b["scan"] if env is par else obs_b)


def test_parallel_seed_test_on_a_scenario_list(track):
    from pettingzoo.test import parallel_seed_test

    scs = [scenario(s0=float(s), seed=s) for s in (5, 25, 45)]
    parallel_seed_test(lambda: H2HParallelEnv(track, scs, beam_stride=8), num_cycles=20)


# ------------------------------------------------------------------------ track-folder sets
def test_track_folder_path_to_scenario_set_to_evaluation(tmp_path, track):
    from f1tenth_h2h.scenarios.standard_sets import make_standard_sets
    from f1tenth_h2h.sim import SimConfig
    from f1tenth_h2h.track.files import write_track_dir

    from f1tenth_h2h.cli import main as cli_main

    folder = write_track_dir(track, tmp_path / "maps" / "MyRing")
    [path] = make_standard_sets([folder], tmp_path / "sets", kinds=("grid",))
    assert path.name == "myring_grid_v1.json"
    assert cli_main(["scenarios", str(folder), "--out", str(tmp_path / "cli_sets")]) == 0  # the same from the CLI
    assert sorted(p.name for p in (tmp_path / "cli_sets").iterdir()) == ["myring_ftg_v1.json", "myring_grid_v1.json"]
    sset = load_scenario_set(path)
    assert sset.tracks == [str(folder.resolve())]
    env = H2HParallelEnv(scenarios=sset[:3], beam_stride=8)  # inferred: the folder
    env.reset(seed=0)
    assert env.track.name == "MyRing"
    H2HParallelEnv(track=folder, scenarios=sset[:3])  # the same folder given by the user
    short = [sc.replace(duration=0.5) for sc in sset[:2]]
    result = evaluate("pure_pursuit", short, progress=False, sim_config=SimConfig(beam_stride=8))
    assert result.summary["episodes"] == 2


# ---------------------------------------------------------------------- one random sampler
def test_envs_draw_random_scenarios_with_the_public_sampler(track):
    source = ScenarioSource(track)
    sampler = ScenarioSampler([track.name], track_lengths={track.name: track.length}, id_prefix=f"{track.name}/random")
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    drawn = [source.sample(a) for _ in range(200)]
    assert drawn == [sampler.draw_with(b) for _ in range(200)]
    assert {sc.alpha_opp for sc in drawn} == set(PAPER_ALPHAS)  # the paper's α values, SPEC §3
    assert {sc.duration for sc in drawn} == {8.0} and {sc.delta_s0 for sc in drawn} == {3.0}
    assert {sc.alpha_opp for sc in ScenarioSampler(["x"], track_lengths={"x": 10.0}).sample(100)} == set(PAPER_ALPHAS)


# ------------------------------------------------------------------------- RL ergonomics
def test_normalised_actions_map_to_steer_limits_and_speed(track):
    from stable_baselines3.common.env_checker import check_env

    par = H2HParallelEnv(track, [scenario()], beam_stride=8, normalize_actions=True, v_max=8.0)
    assert par.action_space("ego") == gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    par.reset(seed=0)
    par.step({"ego": np.array([1.0, 1.0]), "opponent": np.array([-1.0, -1.0])})
    np.testing.assert_allclose(par._actions[0], [[STEER_LIMIT, 8.0], [-STEER_LIMIT, 0.0]])
    env = H2HEnv(track, [scenario()], normalize_actions=True)
    check_env(env, warn=True)
    venv = H2HVecEnv(track, 2, [scenario()], normalize_actions=True, v_max=4.0)
    venv.reset()
    venv.step(np.array([[0.5, 0.0], [-1.0, 3.0]]))  # out of range: clipped
    np.testing.assert_allclose(venv._actions[:, 0], [[0.5 * STEER_LIMIT, 2.0], [-STEER_LIMIT, 4.0]])
    with pytest.raises(ValueError, match=re.escape("v_max: expected a speed in (0, 17.9] m/s, got 30.0")):
        H2HParallelEnv(track, normalize_actions=True, v_max=30.0)


def test_pettingzoo_api_test_with_the_new_options(track):
    from pettingzoo.test import parallel_api_test

    env = H2HParallelEnv(track, [scenario()], beam_stride=8, normalize_actions=True, duration=0.5)
    parallel_api_test(env, num_cycles=30)


def test_step_infos_carry_progress_gap_and_final_is_success(track):
    env = H2HEnv(track, [scenario(duration=0.5)])
    _, info = env.reset(seed=0)
    assert info["gap"] == pytest.approx(-3.0, abs=0.05) and info["progress"] == 0.0
    for _ in range(30):
        _, _, term, trunc, info = env.step(np.array([0.0, 3.0]))
        if term or trunc:
            break
        assert set(info) == {"progress", "opponent_progress", "gap", "time"} and info["progress"] > 0
    assert trunc and info["is_success"] is (info["outcome"] == "overtake")
    venv = H2HVecEnv(track, 2, [scenario(duration=0.25), scenario(duration=0.5)])
    venv.reset()
    for _ in range(10):
        _, _, dones, infos = venv.step(np.tile([0.0, 3.0], (2, 1)))
    assert dones[0] and "is_success" in infos[0] and not dones[1] and infos[1]["gap"] < 0


def test_duration_argument_sets_every_episode_length(track):
    env = H2HParallelEnv(track, [scenario(duration=5.0)], beam_stride=8, duration=0.25)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        env.step({"ego": np.array([0.0, 1.0]), "opponent": np.array([0.0, 1.0])})
        steps += 1
    assert steps == 10
    venv = H2HVecEnv(track, 1, [scenario(duration=5.0)], duration=0.1)
    venv.reset()
    assert [venv.step(np.array([[0.0, 1.0]]))[2][0] for _ in range(4)] == [False, False, False, True]
    with pytest.raises(ValueError, match=re.escape("duration: expected a positive number of seconds or None, got 0")):
        H2HParallelEnv(track, duration=0)


def test_state_space_holds_state(track):
    env = H2HParallelEnv(track, [scenario()], beam_stride=8)
    env.reset(seed=0)
    assert env.state_space.shape == env.state().shape == (14,) and env.state_space.contains(env.state())


def test_vecenv_set_options_starts_the_given_scenario_or_refuses(track):
    scs = [scenario(s0=5.0, seed=1), scenario(s0=40.0, seed=2)]
    venv = H2HVecEnv(track, 2, scs)
    chosen = scenario(s0=70.0, seed=9)
    venv.set_options({"scenario": chosen})
    venv.reset()
    assert [info["scenario"]["s0"] for info in venv.reset_infos] == [70.0, 70.0]
    venv.set_options([{}, {"scenario": chosen}])
    venv.reset()
    assert [info["scenario"]["s0"] for info in venv.reset_infos] == [5.0, 70.0]
    venv.set_options({"sceanrio": chosen})
    with pytest.raises(ValueError, match=re.escape("set_options: H2HVecEnv understands only {'scenario': Scenario}, "
                                                   "got keys ['sceanrio'] for env 0")):
        venv.reset()


def test_beam_stride_applies_to_a_given_sim_config(track):
    from f1tenth_h2h.sim import SimConfig

    env = H2HParallelEnv(track, [scenario()], sim_config=SimConfig(control_dt=0.05, physics_dt=0.01), beam_stride=8)
    assert env.worlds.config.beam_stride == 8 and env.worlds.config.control_dt == 0.05
    assert env.observation_space("ego")["scan"].shape == (180,)
    assert H2HEnv(track, sim_config=SimConfig(beam_stride=4)).observation_space.shape == (361,)


def test_parallel_env_help_shows_the_real_signature():
    params = inspect.signature(f1tenth_h2h.parallel_env).parameters
    assert {"track", "scenarios", "view", "beam_stride", "normalize_actions", "duration"} <= set(params)
    text = pydoc.render_doc(f1tenth_h2h.parallel_env, renderer=pydoc.plaintext)
    assert "normalize_actions" in text and "Head-to-head F1TENTH racing" in text
