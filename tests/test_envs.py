"""API conformance and behaviour of the ParallelEnv, the gymnasium env and the VecEnv."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import f1tenth_h2h
from f1tenth_h2h.agents import make_agent
from f1tenth_h2h.envs import H2HEnv, H2HParallelEnv
from f1tenth_h2h.envs.outcomes import episode_outcome
from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.errors import ScenarioError, SimulationError
from f1tenth_h2h.scenarios import Scenario

TRACK = "procedural:3"


def scenario(**kw) -> Scenario:
    base = dict(track=TRACK, s0=5.0, delta_s0=3.0, r_opp="left", alpha_opp=0.5, duration=2.0, seed=1)
    base.update(kw)
    return Scenario(**base)


@pytest.fixture(scope="module")
def track():
    return f1tenth_h2h.load_track(TRACK)


# --------------------------------------------------------------------- PettingZoo
def test_parallel_api_test(track):
    from pettingzoo.test import parallel_api_test

    env = H2HParallelEnv(track, [scenario(duration=1.0)], beam_stride=8)
    parallel_api_test(env, num_cycles=60)


def test_parallel_seed_test(track):
    from pettingzoo.test import parallel_seed_test

    parallel_seed_test(lambda: H2HParallelEnv(track, beam_stride=8), num_cycles=30)


def test_aec_api_and_render_test(track):
    from pettingzoo.test import api_test, render_test

    from f1tenth_h2h.envs import h2h_v0

    api_test(h2h_v0.env(track=track, scenarios=[scenario(duration=0.5)], beam_stride=8), num_cycles=30)
    render_test(lambda render_mode=None: h2h_v0.env(track=track, beam_stride=8, render_mode=render_mode))


def test_rgb_array_frame(track):
    env = H2HParallelEnv(track, [scenario()], render_mode="rgb_array", beam_stride=8)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    # both car colours are in the frame
    assert (np.abs(frame.astype(int) - [30, 90, 230]).sum(-1) == 0).any()
    assert (np.abs(frame.astype(int) - [220, 40, 40]).sum(-1) == 0).any()


def test_human_mode_opens_no_window_before_a_frame(track, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    env = H2HParallelEnv(track, [scenario()], render_mode="human", beam_stride=8)
    env.reset(seed=0)
    assert env._renderer is None  # nothing drawn yet, so no window either
    # the Agg backend cannot show a window: the env says so, once
    no_window = "(?i)render_mode='human': matplotlib's backend is the non-interactive 'agg'.*no window can open"
    with pytest.warns(RuntimeWarning, match=no_window):
        env.step({"ego": np.array([0.0, 1.0]), "opponent": np.array([0.0, 1.0])})
    assert env._renderer is not None and env._renderer._figure is not None
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.step({"ego": np.array([0.0, 1.0]), "opponent": np.array([0.0, 1.0])})
    env.close()


# ---------------------------------------------------------------- gymnasium / SB3
def test_gymnasium_registered_and_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make("f1tenth_h2h/H2H-v0", track=TRACK)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (181,)


def test_sb3_check_env(track):
    from stable_baselines3.common.env_checker import check_env

    check_env(H2HEnv(track, [scenario()]), warn=True)
    check_env(H2HEnv(track, [scenario()], view="full", beam_stride=8), warn=True)


def test_timeout_reaches_sb3_as_truncation(track):
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: H2HEnv(track, [scenario(duration=0.25, alpha_opp=0.3)])])
    venv.reset()
    for _ in range(10):
        _, _, dones, infos = venv.step(np.array([[0.0, 0.5]]))
        if dones[0]:
            break
    assert dones[0] and infos[0]["TimeLimit.truncated"] is True
    assert infos[0]["outcome"] in ("follow", "overtake")


# ----------------------------------------------------------------- behaviour
def test_start_poses_follow_the_scenario(track):
    env = H2HParallelEnv(track, [scenario(s0=10.0, delta_s0=3.0)])
    obs, _ = env.reset(seed=0)
    s_ego, d_ego = obs["ego"]["frenet"]
    s_opp, d_opp = obs["opponent"]["frenet"]
    assert s_ego == pytest.approx(10.0, abs=0.05)
    assert s_opp == pytest.approx(13.0, abs=0.05)
    wl, wr = track.widths_at(13.0)
    assert d_opp == pytest.approx(wl - 0.35 * (wl + wr), abs=0.08)  # left line: 35 % from the left
    assert abs(d_ego) < 0.08
    # the opponent, 3 m ahead along the track, shows up in the scan where its pose says
    ex, ey, eyaw = obs["ego"]["pose"]
    ox, oy, _ = obs["opponent"]["pose"]
    bearing = np.angle(np.exp(1j * (np.arctan2(oy - ey, ox - ex) - eyaw)))
    beam = int(round(bearing / (2 * np.pi / 1440))) + 720
    assert obs["ego"]["scan"][beam] == pytest.approx(np.hypot(ox - ex, oy - ey) - 0.29, abs=0.15)


def test_start_pose_cache_is_bounded_and_keeps_the_recent_poses(track, monkeypatch):
    from f1tenth_h2h.envs import core

    monkeypatch.setattr(core, "START_POSE_CACHE_SIZE", 8)
    worlds = core.HeadToHeadWorlds(track, 1)
    for i in range(30):  # random scenarios: every reset a new start
        worlds.reset_worlds([0], [scenario(s0=0.5 * i)])
    assert len(worlds._start_cache) == 8
    worlds.reset_worlds([0], [scenario(s0=11.0)])  # the oldest entry, used again: moved to the back
    worlds.reset_worlds([0], [scenario(s0=20.0)])  # evicts the least recently used one instead
    assert (11.0, 3.0, "center", "left", TRACK) in worlds._start_cache
    assert (11.5, 3.0, "center", "left", TRACK) not in worlds._start_cache
    assert len(worlds._start_cache) == 8
    np.testing.assert_allclose(worlds._start_poses(scenario(s0=11.0)), core.start_poses(track, scenario(s0=11.0)))


def test_reward_is_progress_minus_collision():
    r = RewardConfig()
    np.testing.assert_allclose(r(np.array([1.0, 2.0]), np.array([False, True])), [0.01, 0.02 - 3.0])


def test_in_ego_frame_known_answer():
    from f1tenth_h2h.observations import in_ego_frame

    ahead, left = in_ego_frame(np.array([[1.0, 1.0, np.pi / 2]]), np.array([[1.0, 3.0]]))  # facing +y, 2 m up
    np.testing.assert_allclose([ahead[0], left[0]], [2.0, 0.0], atol=1e-12)
    ahead, left = in_ego_frame(np.array([0.0, 0.0, 0.0]), np.array([-1.0, 0.5]))  # behind, on the left
    assert (float(ahead), float(left)) == (-1.0, 0.5)


def test_near_penalty_falls_linearly_with_the_cars_separation():
    r = RewardConfig(near=0.1, near_distance=0.8)
    got = r(np.zeros(3), np.zeros(3, bool), np.array([0.0, 0.4, 1.0]))
    np.testing.assert_allclose(got, [-0.1, -0.05, 0.0])
    with pytest.raises(ValueError, match="separation"):
        r(np.zeros(3), np.zeros(3, bool))
    with pytest.raises(ValueError, match="near_distance"):
        RewardConfig(near=0.1, near_distance=0.0)
    np.testing.assert_allclose(RewardConfig()(np.ones(2), np.zeros(2, bool)), [0.01, 0.01])  # the paper's


def test_env_rewards_closeness_to_the_other_car(track):
    """Two cars 0.5 m apart side by side at rest: each step costs both ``near·(1 − 0.5/0.7)``."""
    sc = [scenario(delta_s0=0.0, r_opp="left", duration=1.0)]
    plain = H2HParallelEnv(track, sc, beam_stride=8)
    near = H2HParallelEnv(track, sc, beam_stride=8, reward=RewardConfig(near=0.07, near_distance=2.0))
    stop = {"ego": np.zeros(2), "opponent": np.zeros(2)}
    for env in (plain, near):
        env.reset(seed=0)
    _, r0, *_ = plain.step(stop)
    _, r1, *_ = near.step(stop)
    poses = near.worlds.sim.state[0, :, :2]
    gap = float(np.hypot(*(poses[0] - poses[1])))
    assert 0.0 < gap < 2.0
    for agent in ("ego", "opponent"):
        assert r1[agent] - r0[agent] == pytest.approx(-0.07 * (1 - gap / 2.0), abs=1e-9)


def test_lead_bonus_is_paid_for_taking_the_lead_and_taken_back_for_losing_it():
    r = RewardConfig(lead=0.5)
    got = r(np.zeros((2, 2)), np.zeros((2, 2), bool), lead_change=np.array([[1, -1], [0, 0]]))
    np.testing.assert_allclose(got, [[0.5, -0.5], [0.0, 0.0]])
    with pytest.raises(ValueError, match="lead change"):
        r(np.zeros(2), np.zeros(2, bool))
    with pytest.raises(ValueError, match="lead must be"):
        RewardConfig(lead=-1.0)


def test_env_pays_the_lead_bonus_once_for_passing_a_parked_car(track):
    """The ego drives past a parked opponent 1 m ahead on the right-hand line: over the episode its
    rewards exceed the paper's by ``lead`` exactly (paid when it leads by a car length), the
    opponent's fall short by as much, and the episode ends as an overtake."""
    sc = [scenario(delta_s0=1.0, r_opp="right", duration=1.2)]
    plain = H2HParallelEnv(track, sc, beam_stride=8)
    lead = H2HParallelEnv(track, sc, beam_stride=8, reward=RewardConfig(lead=0.25))
    totals = []
    for env in (plain, lead):
        env.reset(seed=0)
        total, infos = {"ego": 0.0, "opponent": 0.0}, {}
        while env.agents:
            _, rew, _, _, infos = env.step({"ego": np.array([0.0, 2.0]), "opponent": np.zeros(2)})
            for agent in total:
                total[agent] += rew[agent]
        totals.append(total)
        assert infos["ego"]["outcome"] == "overtake"
    assert totals[1]["ego"] - totals[0]["ego"] == pytest.approx(0.25)
    assert totals[1]["opponent"] - totals[0]["opponent"] == pytest.approx(-0.25)


def test_outcome_rules():
    assert episode_outcome(gap=0.6, collision_kinds=(None, None))["outcome"] == "overtake"
    assert episode_outcome(gap=0.5, collision_kinds=(None, None))["outcome"] == "follow"
    out = episode_outcome(gap=2.0, collision_kinds=("car", "car"))
    assert out["outcome"] == "collision" and out["collision_kind"] == "car" and out["collided"] == "both"
    out = episode_outcome(gap=0.0, collision_kinds=(None, "wall"))
    assert out["collided"] == "opponent" and out["collision_kind"] == "wall"
    assert episode_outcome(gap=1.0, collision_kinds=(None, None), opponent_fault="boom")["outcome"] == "opponent_fault"


def test_rear_end_collision_terminates_with_car_kind(track):
    env = H2HParallelEnv(track, [scenario(delta_s0=1.5, r_opp="center", duration=3.0)], beam_stride=8)
    obs, _ = env.reset(seed=0)
    ego = make_agent("pure_pursuit", track=track, line="center")
    infos = {}
    for _ in range(200):
        obs, rew, term, trunc, infos = env.step({"ego": ego.act(obs["ego"]), "opponent": np.array([0.0, 0.0])})
        if not env.agents:
            break
    assert term["ego"] and infos["ego"]["outcome"] == "collision"
    assert infos["ego"]["collision_kind"] == "car"
    assert rew["ego"] < -2.9


def test_bad_actions_raise(track):
    env = H2HParallelEnv(track, [scenario()], beam_stride=8)
    env.reset(seed=0)
    with pytest.raises(SimulationError, match="non-finite action"):
        env.step({"ego": np.array([np.nan, 1.0]), "opponent": np.array([0.0, 1.0])})
    with pytest.raises(KeyError, match="missing action for agent 'opponent'"):
        env.step({"ego": np.array([0.0, 1.0])})


def test_scenario_for_another_track_is_rejected(track):
    with pytest.raises(ScenarioError, match="procedural:99"):
        H2HParallelEnv(track, [scenario(track="procedural:99")])


class _Faulty:
    def __init__(self, mode: str):
        self.mode, self.n = mode, 0

    def reset(self, seed=None):
        self.n = 0

    def act(self, obs):
        self.n += 1
        if self.n < 5:
            return (0.0, 1.0)
        return {"raise": lambda: 1 / 0, "nan": lambda: (np.nan, 1.0), "shape": lambda: (0.0, 1.0, 2.0),
                "range": lambda: (0.0, 99.0)}[self.mode]()


@pytest.mark.parametrize("mode", ["raise", "nan", "shape", "range"])
def test_faulty_opponent_ends_episode_as_opponent_fault(track, mode):
    from f1tenth_h2h.agents.registry import register_agent

    register_agent(f"faulty_{mode}", lambda: _Faulty(mode), overwrite=True)
    env = H2HEnv(track, [scenario(opponent=f"faulty_{mode}")])
    env.reset(seed=0)
    for step in range(20):
        _, _, term, trunc, info = env.step(np.array([0.0, 1.0]))
        if term or trunc:
            break
    assert term and info["outcome"] == "opponent_fault" and step == 4
    assert info["opponent_fault"]
    env.reset(seed=1)  # the env is usable afterwards


# -------------------------------------------------------------------- VecEnv
def test_vecenv_matches_single_world_env(track):
    from f1tenth_h2h.envs.vec_env import H2HVecEnv

    scs = [scenario(s0=s, r_opp=line, alpha_opp=a, duration=1.0, seed=i)
           for i, (s, line, a) in enumerate([(0.0, "left", 0.4), (20.0, "center", 0.6), (40.0, "right", 0.8)])]
    venv = H2HVecEnv(track, n_envs=3, scenarios=scs, seed=0)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    actions = np.stack([rng.uniform(-0.1, 0.1, (40, 3)), rng.uniform(1.0, 4.0, (40, 3))], -1)
    vec_obs, vec_rew = [obs], []
    for t in range(40):
        obs, rew, dones, infos = venv.step(actions[t])
        vec_obs.append(obs)
        vec_rew.append(rew)
    for k, sc in enumerate(scs):
        env = H2HEnv(track, [sc])
        o, _ = env.reset(seed=0)
        np.testing.assert_array_equal(o, vec_obs[0][k])
        for t in range(40):
            o, r, term, trunc, _ = env.step(actions[t, k])
            if term or trunc:
                break
            np.testing.assert_array_equal(o, vec_obs[t + 1][k])
            assert r == pytest.approx(vec_rew[t][k], abs=1e-6)


def test_vecenv_restart_replays_a_joint_start_and_goes_on_from_a_reset_point(track):
    from f1tenth_h2h.envs.vec_env import H2HVecEnv

    scs = [scenario(s0=4.0 * i, seed=i, duration=0.25) for i in range(5)]  # 10 steps each
    venv = H2HVecEnv(track, n_envs=2, scenarios=scs, seed=3)
    venv.reset()
    actions = np.tile([0.0, 2.0], (2, 1))
    for _ in range(10):  # both worlds end on step 10 and start their next scenarios together
        obs, _, dones, _ = venv.step(actions)
    assert dones.all()
    replay = venv.restart_state()
    twin = H2HVecEnv(track, n_envs=2, scenarios=scs, seed=99)
    np.testing.assert_array_equal(twin.restart(replay), obs)
    venv.step(actions)  # mid-episode now: the state is where the next reset begins
    ahead = venv.restart_state()
    np.testing.assert_array_equal(twin.restart(ahead), venv.reset())
    for _ in range(3):
        np.testing.assert_array_equal(twin.step(actions)[0], venv.step(actions)[0])


def test_vecenv_autoreset_each_world_on_its_own_step(track):
    from f1tenth_h2h.envs.vec_env import H2HVecEnv

    scs = [scenario(duration=d, seed=i) for i, d in enumerate((0.25, 0.5, 0.75))]
    venv = H2HVecEnv(track, n_envs=3, scenarios=scs, seed=0)
    venv.reset()
    done_at = {}
    for t in range(1, 31):
        _, _, dones, infos = venv.step(np.tile([0.0, 0.5], (3, 1)))
        for k in np.flatnonzero(dones):
            done_at.setdefault(int(k), t)
            assert infos[k]["TimeLimit.truncated"] and infos[k]["terminal_observation"].shape == (181,)
    assert done_at == {0: 10, 1: 20, 2: 30}


def test_sb3_ppo_and_recurrent_ppo_train_on_the_vecenv(track):
    """SB3 drives the batched VecEnv directly: no subprocesses, no DummyVecEnv."""
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import PPO

    from f1tenth_h2h.envs.vec_env import H2HVecEnv

    venv = H2HVecEnv(track, n_envs=4, scenarios=[scenario(duration=0.5, seed=i) for i in range(4)], seed=0)
    PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [16]}).learn(128)
    model = RecurrentPPO("MlpLstmPolicy", venv, n_steps=16, batch_size=32, n_epochs=1,
                         policy_kwargs={"net_arch": [16], "lstm_hidden_size": 16})
    model.learn(128)
    assert model.num_timesteps >= 128


class _Counter:
    """A stateful, unbatched opponent: drives straight at a speed set by its own step count."""

    def reset(self, seed=None):
        self.steps = 0

    def act(self, obs):
        self.steps += 1
        return (0.0, min(0.1 * self.steps, 2.0))


class _BadReset:
    def reset(self, seed=None):
        raise RuntimeError("no calibration file")

    def act(self, obs):
        return (0.0, 1.0)


def test_unbatched_opponents_get_one_instance_per_world(track):
    from f1tenth_h2h.agents.registry import register_agent
    from f1tenth_h2h.envs.opponents import OpponentPool
    from f1tenth_h2h.envs.vec_env import H2HVecEnv

    register_agent("counter_test_agent", _Counter, overwrite=True)
    scs = [scenario(opponent="counter_test_agent", seed=i) for i in range(3)]
    venv = H2HVecEnv(track, n_envs=3, scenarios=scs, seed=0)
    venv.reset()
    for _ in range(5):
        venv.step(np.tile([0.0, 1.0], (3, 1)))
    agents = [venv.opponents.agent_for(sc, w).agent for w, sc in enumerate(scs)]
    assert len({id(a) for a in agents}) == 3 and [a.steps for a in agents] == [5, 5, 5]
    # batched agents (Pure Pursuit) are shared by the worlds with the same configuration
    pool = OpponentPool(track, venv.worlds.config)
    assert pool.agent_for(scenario(), 0) is pool.agent_for(scenario(), 1)


def test_opponent_failing_at_reset_ends_the_first_step(track):
    from f1tenth_h2h.agents.registry import register_agent

    register_agent("bad_reset_test_agent", _BadReset, overwrite=True)
    env = H2HEnv(track, [scenario(opponent="bad_reset_test_agent")])
    env.reset(seed=0)
    _, _, term, _, info = env.step(np.array([0.0, 1.0]))
    assert term and info["outcome"] == "opponent_fault" and "no calibration file" in info["opponent_fault"]
