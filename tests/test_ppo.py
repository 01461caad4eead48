"""PPO fine-tuning: the SB3 policy is the End2Race network, and the run resumes and logs.

Runs on a procedural track with 4 worlds × 32 steps and 0.8 s scenarios, so each
iteration is exactly one episode per world (``align_episodes``).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.errors import PolicyError, TrainingError
from f1tenth_h2h.policies.checkpoint import load_policy, save_policy
from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig, count_parameters, variant_config

sb3_policy = pytest.importorskip("f1tenth_h2h.policies.sb3_policy")
from f1tenth_h2h.training.ppo import CURVE_COLUMNS, PPOConfig, finetune_ppo, read_curve_rows  # noqa: E402

TRACK = "procedural:3"
N_ENVS, N_STEPS = 4, 32


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    from f1tenth_h2h.scenarios import Scenario, save_scenario_set
    from f1tenth_h2h.track.lookup import load_track

    track = load_track(TRACK)
    scenarios = [Scenario(track=track.name, s0=15.0 * i, delta_s0=3.0, r_opp=line, alpha_opp=0.6,
                          duration=N_STEPS * 0.025, seed=i)
                 for i, line in enumerate(("left", "center", "right", "center"))]
    path = tmp_path_factory.mktemp("sets") / "ppo_test_v1.json"
    save_scenario_set(scenarios, path, track_lengths={track.name: track.length})
    return str(path)


def _bc_checkpoint(path, variant="gru", seed=0, **network):
    torch.manual_seed(seed)
    net = End2RaceNet(variant_config(variant, **network))
    save_policy(path, net, info={"stage": "bc", "seed": seed})
    return path


@pytest.fixture(scope="module")
def gru_ckpt(tmp_path_factory):
    return _bc_checkpoint(tmp_path_factory.mktemp("bc") / "bc.ckpt")


def _config(scenario_file, **kw):
    base = dict(track=TRACK, scenarios=scenario_file, n_envs=N_ENVS, n_steps=N_STEPS, iterations=2,
                n_epochs=1, batch_size=64, device="cpu", seed=3, snapshot_every=0)
    base.update(kw)
    return PPOConfig(**base)


def _policy(net, critic="shared", **options):
    from f1tenth_h2h.envs.observations import action_space
    from gymnasium import spaces

    cls, kwargs = sb3_policy.policy_from_network(net, critic=critic, **options)
    obs_space = spaces.Box(0.0, 30.0, (net.config.input_dim,), np.float32)
    policy = cls(obs_space, action_space(), lambda _: 1e-5, **kwargs)
    return sb3_policy.load_network_into_policy(policy, net)


def _obs(batch, time_steps, seed=0):
    g = torch.Generator().manual_seed(seed)
    ranges = torch.rand(batch, time_steps, 180, generator=g) * 10.0
    speed = torch.rand(batch, time_steps, 1, generator=g) * 8.0
    return torch.cat([ranges, speed], dim=-1)


# ------------------------------------------------------------------ the policy
def test_actor_parameter_count_is_the_paper_network_plus_log_std():
    policy = _policy(End2RaceNet())
    assert policy.actor_parameter_count() == 850_556 + 2
    assert torch.allclose(policy.log_std.exp(), torch.tensor([0.05, 0.5]))


@pytest.mark.parametrize("variant,critic,mixture", [("gru", "shared", 0), ("lstm", "separate", 0), ("gru", "shared", 3)])
def test_policy_from_bc_gives_the_bc_actions_and_extracts_back(variant, critic, mixture):
    torch.manual_seed(1)
    net = End2RaceNet(variant_config(variant, mixture=mixture)).eval()
    policy = _policy(net, critic)
    obs = _obs(3, 25)
    with torch.no_grad():
        want, _ = net(obs)
        starts = torch.zeros(3 * 25)
        starts[::25] = 1.0  # every sequence starts an episode: states must be reset
        junk = torch.randn(1, 3, 420)
        dist, _ = policy.get_distribution(obs.reshape(-1, 181), (junk, junk.clone()), starts)
        mean = dist.distribution.mean.reshape(3, 25, 2)
        back, _ = sb3_policy.network_from_policy(policy)(obs)
    assert torch.allclose(mean, want, atol=1e-5)
    assert torch.allclose(back, mean, atol=1e-6)
    assert count_parameters(sb3_policy.network_from_policy(policy)) == count_parameters(net)


def test_mid_sequence_episode_start_falls_back_and_resets():
    torch.manual_seed(2)
    net = End2RaceNet().eval()
    policy = _policy(net)
    obs = _obs(2, 20, seed=1)
    starts = torch.zeros(2, 20)
    starts[:, 0] = 1.0
    starts[0, 7] = 1.0  # a second episode begins inside sequence 0
    state = torch.zeros(1, 2, 420)
    with torch.no_grad():
        dist, _ = policy.get_distribution(obs.reshape(-1, 181), (state, state), starts.reshape(-1))
        mean = dist.distribution.mean.reshape(2, 20, 2)
        fresh, _ = net(obs[:1, 7:])
        whole, _ = net(obs[1:])
    assert torch.allclose(mean[0, 7:], fresh[0], atol=1e-5)
    assert torch.allclose(mean[1], whole[0], atol=1e-5)


def test_predict_with_episode_start_equals_a_fresh_state():
    torch.manual_seed(3)
    policy = _policy(End2RaceNet())
    obs = _obs(2, 6, seed=2).numpy()
    state = None
    for t in range(5):  # build up some memory
        _, state = policy.predict(obs[:, t], state=state, deterministic=True)
    assert np.abs(state[0]).max() > 0
    after_reset, _ = policy.predict(obs[:, 5], state=state, episode_start=np.ones(2), deterministic=True)
    from_fresh, _ = policy.predict(obs[:, 5], state=None, deterministic=True)
    carried, _ = policy.predict(obs[:, 5], state=state, episode_start=np.zeros(2), deterministic=True)
    np.testing.assert_allclose(after_reset, from_fresh, atol=1e-6)
    assert np.abs(carried - from_fresh).max() > 1e-6


def _step_states(batch):
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    zeros = torch.zeros(1, batch, 420)
    return RNNStates((zeros, zeros.clone()), (zeros.clone(), zeros.clone()))


@pytest.mark.parametrize("critic", ["shared", "separate"])
def test_correlated_exploration_keeps_the_gaussian_and_its_log_probs(critic):
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

    torch.manual_seed(4)
    net = End2RaceNet().eval()
    rho, batch, steps = 0.9, 256, 30
    policy = _policy(net, critic, action_std=(0.02, 0.3), noise_correlation=rho)
    obs = _obs(batch, steps, seed=5)
    states = _step_states(batch)
    noise = []
    with torch.no_grad():
        for t in range(steps):
            starts = torch.zeros(batch)
            starts[: batch // 2] = float(t in (0, 15))  # half the worlds restart an episode at step 15
            starts[batch // 2:] = float(t == 0)
            actions, values, log_prob, next_states = policy(obs[:, t], states, starts)
            _, want_values, _, want_states = RecurrentActorCriticPolicy.forward(policy, obs[:, t], states, starts, True)
            dist, _ = policy.get_distribution(obs[:, t], states.pi, starts)
            mean, std = dist.distribution.mean, dist.distribution.stddev
            torch.testing.assert_close(values, want_values)  # the critic is the plain forward's
            torch.testing.assert_close(next_states.pi[0], want_states.pi[0])
            torch.testing.assert_close(next_states.vf[0], want_states.vf[0])
            torch.testing.assert_close(log_prob, torch.distributions.Normal(mean, std).log_prob(actions).sum(-1))
            noise.append((actions - mean) / std)
            states = next_states
    e = torch.stack(noise)  # (steps, batch, 2)
    assert abs(e.std().item() - 1.0) < 0.05  # the marginal is the policy's Gaussian
    lag1 = lambda a, b: torch.corrcoef(torch.stack([a.flatten(), b.flatten()]))[0, 1].item()
    assert abs(lag1(e[1:15], e[:14]) - rho) < 0.05
    assert abs(lag1(e[15, : batch // 2], e[14, : batch // 2])) < 0.15  # an episode start draws afresh
    assert abs(lag1(e[15, batch // 2:], e[14, batch // 2:]) - rho) < 0.1
    with torch.no_grad():  # deterministic actions stay the mean
        actions, *_ = policy(obs[:, 0], _step_states(batch), torch.ones(batch), deterministic=True)
        dist, _ = policy.get_distribution(obs[:, 0], _step_states(batch).pi, torch.ones(batch))
    torch.testing.assert_close(actions, dist.distribution.mean)


def test_uncorrelated_exploration_is_sb3s_own_sampling():
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

    policy = _policy(End2RaceNet().eval())
    obs, starts = _obs(8, 1, seed=6)[:, 0], torch.ones(8)
    with torch.no_grad():
        torch.manual_seed(7)
        ours = policy(obs, _step_states(8), starts)
        torch.manual_seed(7)
        theirs = RecurrentActorCriticPolicy.forward(policy, obs, _step_states(8), starts)
    torch.testing.assert_close(ours[0], theirs[0])
    torch.testing.assert_close(ours[2], theirs[2])
    with pytest.raises(PolicyError, match="noise_correlation"):
        _policy(End2RaceNet(), noise_correlation=1.0)


def test_unsupported_core_is_a_policy_error():
    with pytest.raises(PolicyError, match="mlp"):
        sb3_policy.policy_from_network(NetworkConfig(core="mlp"))


# ------------------------------------------------------------------ the training run
def test_run_resumes_writes_curve_and_a_policy_that_drives(gru_ckpt, scenario_file, tmp_path):
    out = tmp_path / "run"
    first = finetune_ppo(gru_ckpt, out, _config(scenario_file, iterations=1), progress=False)
    assert first.iterations == 1 and len(read_curve_rows(first.curve_path)) == 1
    result = finetune_ppo(gru_ckpt, out, _config(scenario_file, iterations=2), progress=False)
    assert result.iterations_this_run == 1  # resumed: only the missing iteration ran
    assert result.iterations == 2 and result.timesteps == 2 * N_ENVS * N_STEPS
    rows = read_curve_rows(result.curve_path)
    assert [r["iteration"] for r in rows] == [1, 2]
    assert set(CURVE_COLUMNS) <= set(rows[0])
    for r in rows:
        assert r["episodes"] == N_ENVS  # exactly one trajectory per world per iteration
        assert r["safety_pct"] + r["collision_pct"] == pytest.approx(100.0)
        assert np.isfinite(r["approx_kl"]) and r["seconds"] > 0

    net, info = load_policy(result.policy_path, expect="gru")
    assert info["stage"] == "ppo" and info["iterations"] == 2 and info["seed"] == 3
    bc, _ = load_policy(gru_ckpt)
    with torch.no_grad():
        moved = sum(float((a - b).abs().sum()) for a, b in zip(net.parameters(), bc.parameters()))
    assert moved > 0  # PPO changed the actor

    from f1tenth_h2h.envs.vec_env import H2HVecEnv
    from f1tenth_h2h.scenarios import load_scenario_set

    env = H2HVecEnv(TRACK, 2, load_scenario_set(scenario_file), seed=0)
    obs, state = env.reset(), None
    with torch.no_grad():
        for _ in range(5):
            action, state = net.step(torch.as_tensor(obs), state)
            obs, _, _, _ = env.step(action.numpy())
    assert np.isfinite(obs).all()

    again = finetune_ppo(gru_ckpt, out, _config(scenario_file, iterations=2), progress=False)
    assert again.iterations_this_run == 0 and len(read_curve_rows(again.curve_path)) == 2
    with pytest.raises(TrainingError, match="lr"):
        finetune_ppo(gru_ckpt, out, _config(scenario_file, iterations=3, lr=3e-4), progress=False)


def test_lstm_variant_runs_one_iteration(scenario_file, tmp_path):
    ckpt = _bc_checkpoint(tmp_path / "lstm.ckpt", variant="lstm")
    result = finetune_ppo(ckpt, tmp_path / "run", _config(scenario_file, iterations=1, variant="lstm"),
                          progress=False)
    net, _ = load_policy(result.policy_path, expect="lstm")
    assert net.config.core == "lstm" and len(read_curve_rows(result.curve_path)) == 1


def test_a_mixture_head_is_fine_tuned_on_its_chosen_mode(scenario_file, tmp_path):
    ckpt = _bc_checkpoint(tmp_path / "mix.ckpt", mixture=3)
    with pytest.raises(TrainingError, match=r"mixture=3 \(expected 0\)"):  # the variant alone is the plain head
        finetune_ppo(ckpt, tmp_path / "refused", _config(scenario_file, iterations=1, variant="gru"), progress=False)
    result = finetune_ppo(ckpt, tmp_path / "run", _config(scenario_file, iterations=1, variant="gru",
                                                            network={"mixture": 3}), progress=False)
    net, _ = load_policy(result.policy_path, expect=variant_config("gru", mixture=3))
    start, _ = load_policy(ckpt)
    assert not torch.equal(net.head[2].linear.weight, start.head[2].linear.weight)  # PPO moved the head


def test_checkpoint_of_another_variant_is_a_training_error(gru_ckpt, scenario_file, tmp_path):
    with pytest.raises(TrainingError, match="core"):
        finetune_ppo(gru_ckpt, tmp_path / "run", _config(scenario_file, variant="lstm"), progress=False)


def test_align_episodes_needs_rollouts_as_long_as_a_scenario(gru_ckpt, scenario_file, tmp_path):
    with pytest.raises(TrainingError, match="n_steps"):
        finetune_ppo(gru_ckpt, tmp_path / "run", _config(scenario_file, n_steps=16), progress=False)


def test_bad_config_values_are_named():
    with pytest.raises(TrainingError, match="n_steps"):
        PPOConfig(n_steps=0)
    with pytest.raises(TrainingError, match="critic"):
        PPOConfig(critic="none")
    with pytest.raises(TrainingError, match="sequence_steps"):
        PPOConfig(sequence_steps=0)


def test_episode_spanning_buffer_matches_sb3_contrib_buffer(gru_ckpt):
    """Sequences that run across episode starts give the stock buffer's log-probs and values."""
    from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer

    from f1tenth_h2h.envs.vec_env import H2HVecEnv
    from f1tenth_h2h.training.rollout_buffer import EpisodeSpanningRolloutBuffer, use_episode_spanning_buffer

    net, _ = load_policy(gru_ckpt)
    env = H2HVecEnv(TRACK, 3, None, seed=0)  # random 8 s scenarios; short rollouts: starts mid-way
    model = sb3_policy.recurrent_ppo_from_network(net, env, n_steps=40, batch_size=120, n_epochs=1, seed=0,
                                                  device="cpu")
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            return True

    model._setup_learn(120, Stop())
    cb = Stop()
    cb.init_callback(model)
    model.collect_rollouts(model.env, cb, model.rollout_buffer, n_rollout_steps=40)
    buf = model.rollout_buffer

    def copy_of(buffer, cls=EpisodeSpanningRolloutBuffer):
        new = cls.__new__(cls)
        new.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in buffer.__dict__.items()})
        return new

    whole, cut = copy_of(buf), copy_of(buf)  # the rollout as it was, for the sequence_steps check below
    cut.sequence_steps = 7
    starts = buf.episode_starts.copy()
    starts[0] = 0.0
    starts[13, 1] = 1.0  # force an episode start inside a sequence
    buf.episode_starts[:] = starts
    buf.episode_starts[0] = 1.0

    def totals(buffer):
        np.random.seed(0)
        batch = next(buffer.get(None))
        with torch.no_grad():
            values, log_prob, _ = model.policy.evaluate_actions(batch.observations, batch.actions,
                                                                batch.lstm_states, batch.episode_starts)
        m = batch.mask > 0
        return log_prob[m].sum().item(), values.flatten()[m].sum().item(), int(m.sum()), len(batch.mask)

    spanning = copy_of(buf)
    stock = totals(buf)
    ours = totals(spanning)
    assert ours[2] == stock[2] == 120
    assert ours[0] == pytest.approx(stock[0], rel=1e-5, abs=1e-4)
    assert ours[1] == pytest.approx(stock[1], rel=1e-5, abs=1e-4)
    assert ours[3] < stock[3]  # and less padding
    # sequences cut every 7 steps start from the states the rollout stored there: the same numbers
    in_one, in_pieces = totals(whole), totals(cut)
    assert in_pieces[2] == in_one[2] == 120
    assert in_pieces[0] == pytest.approx(in_one[0], rel=1e-5, abs=1e-4)
    assert in_pieces[1] == pytest.approx(in_one[1], rel=1e-5, abs=1e-4)
    assert len(cut.seq_start_indices) >= 120 // 7 > len(whole.seq_start_indices)
    use_episode_spanning_buffer(model)
    assert isinstance(model.rollout_buffer, EpisodeSpanningRolloutBuffer)
    assert isinstance(model.rollout_buffer, RecurrentRolloutBuffer)


def test_value_warmup_keeps_the_bc_actor_and_a_fixed_std_stays_fixed(gru_ckpt, scenario_file, tmp_path):
    bc, _ = load_policy(gru_ckpt)
    warm = finetune_ppo(gru_ckpt, tmp_path / "warm", _config(scenario_file, iterations=1, value_warmup=1, lr=1e-3),
                        progress=False)
    after, info = load_policy(warm.policy_path)
    for name, value in bc.state_dict().items():  # the actor did not move during the warm-up iteration
        assert torch.equal(value, after.state_dict()[name]), name
    fixed = finetune_ppo(gru_ckpt, tmp_path / "fixed", _config(scenario_file, iterations=1, learn_std=False,
                                                                  action_std=(0.03, 0.3), lr=1e-3), progress=False)
    _, info = load_policy(fixed.policy_path)
    assert info["action_std"] == pytest.approx([0.03, 0.3], rel=1e-6)
    moved, _ = load_policy(fixed.policy_path)
    assert any(not torch.equal(v, moved.state_dict()[k]) for k, v in bc.state_dict().items())


def test_critic_gets_its_own_learning_rate(gru_ckpt, scenario_file):
    from stable_baselines3.common.logger import configure

    from f1tenth_h2h.track.lookup import load_track
    from f1tenth_h2h.training import ppo
    from f1tenth_h2h.training.critic_optim import split_parameters

    config = _config(scenario_file, lr=2e-5, critic_lr_scale=30.0)
    track = load_track(TRACK)
    net, _ = ppo._load_bc(gru_ckpt, None)
    env = ppo._make_env(config, [(track, ppo._scenarios(config, track))], [N_ENVS])
    model = ppo._make_model(net, env, config, "cpu", N_ENVS * N_STEPS)
    policy = model.policy
    actor, critic = split_parameters(policy)
    want_actor = {id(p) for m in policy.actor_modules() for p in m.parameters()} | {id(policy.log_std)}
    assert {id(p) for p in actor} == want_actor and critic  # the value head (and anything else) is the critic's
    assert len(actor) + len(critic) == len(list(policy.parameters()))
    groups = {g["name"]: g for g in policy.optimizer.param_groups}
    assert [id(p) for p in groups["actor"]["params"]] == [id(p) for p in actor]
    assert [id(p) for p in groups["critic"]["params"]] == [id(p) for p in critic]
    assert (groups["actor"]["lr"], groups["critic"]["lr"]) == pytest.approx((2e-5, 6e-4))
    model.lr_schedule = lambda progress: 1e-5 * progress  # SB3 sets the rate every update: both groups follow
    model.set_logger(configure(None, []))
    model._current_progress_remaining = 0.5
    model._update_learning_rate(policy.optimizer)
    assert (groups["actor"]["lr"], groups["critic"]["lr"]) == pytest.approx((5e-6, 1.5e-4))
    env.close()


_TIMING = ("rollout_seconds", "train_seconds", "seconds")


def _untimed(rows):
    return [{k: v for k, v in r.items() if k not in _TIMING} for r in rows]


def test_a_run_of_an_older_version_resumes(gru_ckpt, scenario_file, tmp_path):
    """A run.json written before a PPOConfig or NetworkConfig field existed is the same run: the
    field then meant its default."""
    import json

    finetune_ppo(gru_ckpt, tmp_path / "r", _config(scenario_file, iterations=1), progress=False)
    path = tmp_path / "r" / "run.json"
    doc = json.loads(path.read_text())
    del doc["ppo_config"]["network"], doc["network"]["mixture"], doc["network"]["mixture_drive"]
    path.write_text(json.dumps(doc))
    again = finetune_ppo(gru_ckpt, tmp_path / "r", _config(scenario_file, iterations=2), progress=False)
    assert again.iterations_this_run == 1


def test_resume_equals_an_uninterrupted_run(gru_ckpt, scenario_file, tmp_path, monkeypatch):
    from f1tenth_h2h.training import ppo

    def cfg(iterations):  # 2 worlds walk the 4-scenario cycle: a resume must go on where it stood
        return _config(scenario_file, n_envs=2, iterations=iterations, n_epochs=2, batch_size=32, lr=1e-3)

    ref = finetune_ppo(gru_ckpt, tmp_path / "ref", cfg(3), progress=False)

    finetune_ppo(gru_ckpt, tmp_path / "a", cfg(1), progress=False)  # 1 iteration, then ask for 3
    assert finetune_ppo(gru_ckpt, tmp_path / "a", cfg(3), progress=False).iterations_this_run == 2

    real, calls = ppo._save_resume, []

    def interrupted(*args, **kw):  # Ctrl-C in iteration 3, after its curve row, before its resume state
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(ppo, "_save_resume", interrupted)
    with pytest.raises(KeyboardInterrupt):
        finetune_ppo(gru_ckpt, tmp_path / "b", cfg(3), progress=False)
    monkeypatch.setattr(ppo, "_save_resume", real)
    assert len(read_curve_rows(tmp_path / "b" / "curve.csv")) == 3  # one row ahead of last.pt
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=True)["iterations"] == 2
    assert finetune_ppo(gru_ckpt, tmp_path / "b", cfg(3), progress=False).iterations_this_run == 1

    want_curve = _untimed(read_curve_rows(ref.curve_path))
    want_policy = torch.load(ref.model_path, weights_only=True)["policy"]
    want_actor = load_policy(ref.policy_path)[0].state_dict()
    for run in ("a", "b"):
        assert _untimed(read_curve_rows(tmp_path / run / "curve.csv")) == want_curve  # bit for bit on the CPU
        got = torch.load(tmp_path / run / "last.pt", weights_only=True)["policy"]
        assert all(torch.equal(got[k], want_policy[k]) for k in want_policy)
        actor = load_policy(tmp_path / run / "policy.ckpt")[0].state_dict()
        assert all(torch.equal(actor[k], want_actor[k]) for k in want_actor)


def test_noise_tau_sets_the_rollouts_correlation_and_resumes(gru_ckpt, scenario_file, tmp_path, monkeypatch):
    import math

    from f1tenth_h2h.training import ppo

    made = []
    real_make = ppo._make_model
    monkeypatch.setattr(ppo, "_make_model", lambda *a, **kw: made.append(real_make(*a, **kw)) or made[-1])
    cfg = lambda n: _config(scenario_file, iterations=n, noise_tau=0.25)  # noqa: E731
    ref = finetune_ppo(gru_ckpt, tmp_path / "ref", cfg(2), progress=False)
    assert made[-1].policy.noise_correlation == pytest.approx(math.exp(-0.025 / 0.25))
    plain = finetune_ppo(gru_ckpt, tmp_path / "plain", _config(scenario_file, iterations=2), progress=False)
    assert made[-1].policy.noise_correlation == 0.0
    assert _untimed(read_curve_rows(plain.curve_path)) != _untimed(read_curve_rows(ref.curve_path))
    finetune_ppo(gru_ckpt, tmp_path / "a", cfg(1), progress=False)  # each rollout restarts the noise
    finetune_ppo(gru_ckpt, tmp_path / "a", cfg(2), progress=False)
    assert _untimed(read_curve_rows(tmp_path / "a" / "curve.csv")) == _untimed(read_curve_rows(ref.curve_path))
    with pytest.raises(TrainingError, match="noise_tau"):
        PPOConfig(noise_tau=-0.1)


def test_reward_options_reach_the_env_and_bad_ones_are_named():
    cfg = PPOConfig(reward_lead=0.5, reward_near=0.01)
    assert (cfg.reward().lead, cfg.reward().near) == (0.5, 0.01)
    assert PPOConfig().reward() == RewardConfig()  # the paper's reward by default
    with pytest.raises(TrainingError, match="reward_.*lead must be"):
        PPOConfig(reward_lead=-1.0)


def test_snapshots_do_not_change_the_run(gru_ckpt, scenario_file, tmp_path):
    """A snapshot builds a fresh network; its initialisation must not draw from the run's RNG."""
    plain = finetune_ppo(gru_ckpt, tmp_path / "plain", _config(scenario_file, iterations=3, lr=1e-3), progress=False)
    snaps = finetune_ppo(gru_ckpt, tmp_path / "snaps", _config(scenario_file, iterations=3, lr=1e-3, snapshot_every=1),
                         progress=False)
    assert len(list((tmp_path / "snaps" / "snapshots").glob("iter_*.ckpt"))) == 3
    assert _untimed(read_curve_rows(snaps.curve_path)) == _untimed(read_curve_rows(plain.curve_path))
    want = load_policy(plain.policy_path)[0].state_dict()
    got = load_policy(snaps.policy_path)[0].state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)


def test_resume_files_are_never_unpickled(gru_ckpt, scenario_file, tmp_path):
    import pickle

    marker = tmp_path / "PWNED"

    class Plant:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    out = tmp_path / "run"
    finetune_ppo(gru_ckpt, out, _config(scenario_file, iterations=1, n_epochs=1), progress=False)
    torch.save({"format": "f1tenth_h2h.ppo_resume", "version": 1, "policy": Plant()}, out / "last.pt")
    with pytest.raises(TrainingError, match=r"last.pt is not a readable PPO resume file \(UnpicklingError.*"
                                            r"weights_only=True"):
        finetune_ppo(gru_ckpt, out, _config(scenario_file, iterations=2, n_epochs=1), progress=False)
    assert not marker.exists()

    old = tmp_path / "old"  # a run folder of an older version: its SB3 last.zip is not loaded
    old.mkdir()
    (old / "last.zip").write_bytes(pickle.dumps(Plant()))
    with pytest.raises(TrainingError, match=r"last.zip is the resume file of an older version.*not loaded"):
        finetune_ppo(gru_ckpt, old, _config(scenario_file, iterations=1), progress=False)
    assert not marker.exists()


def test_weight_average_changes_the_saved_policy_not_the_run(gru_ckpt, scenario_file, tmp_path):
    """``average_decay``: the rollouts are the plain run's; the saved actor is d·(start) + ... per iteration."""
    def cfg(out_snap=0, **kw):
        return _config(scenario_file, iterations=3, lr=1e-3, snapshot_every=out_snap, **kw)

    plain = finetune_ppo(gru_ckpt, tmp_path / "plain", cfg(1), progress=False)
    avg = finetune_ppo(gru_ckpt, tmp_path / "avg", cfg(0, average_decay=0.5), progress=False)
    assert _untimed(read_curve_rows(avg.curve_path)) == _untimed(read_curve_rows(plain.curve_path))
    start = load_policy(gru_ckpt)[0].state_dict()
    iterates = [load_policy(tmp_path / "plain" / "snapshots" / f"iter_{i:04d}.ckpt")[0].state_dict() for i in (1, 2, 3)]
    got = load_policy(avg.policy_path)[0].state_dict()
    for k in start:  # three actor updates, each halfway towards the iterate
        want = ((start[k] * 0.5 + iterates[0][k] * 0.5) * 0.5 + iterates[1][k] * 0.5) * 0.5 + iterates[2][k] * 0.5
        torch.testing.assert_close(got[k], want, rtol=1e-5, atol=1e-6)
    assert not all(torch.equal(got[k], iterates[2][k]) for k in got)


def test_weight_average_skips_value_warmup_and_resumes(gru_ckpt, scenario_file, tmp_path):
    def cfg(iterations):
        return _config(scenario_file, iterations=iterations, lr=1e-3, value_warmup=1, average_decay=0.9)

    ref = finetune_ppo(gru_ckpt, tmp_path / "ref", cfg(3), progress=False)
    finetune_ppo(gru_ckpt, tmp_path / "a", cfg(1), progress=False)
    # after the value-only warm-up the average is still the start
    start = load_policy(gru_ckpt)[0].state_dict()
    first = load_policy(tmp_path / "a" / "policy.ckpt")[0].state_dict()
    assert all(torch.equal(first[k], start[k]) for k in start)
    assert finetune_ppo(gru_ckpt, tmp_path / "a", cfg(3), progress=False).iterations_this_run == 2
    want = load_policy(ref.policy_path)[0].state_dict()
    got = load_policy(tmp_path / "a" / "policy.ckpt")[0].state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)  # resumed with its average, bit for bit

    with pytest.raises(TrainingError, match="average_decay"):
        PPOConfig(average_decay=1.0)
    with pytest.raises(TrainingError, match="average_decay"):  # a plain run's folder has no average to resume
        finetune_ppo(gru_ckpt, tmp_path / "ref", dataclasses.replace(cfg(3), average_decay=None, iterations=4),
                     progress=False)


def test_start_weight_leans_the_saved_policy_back_to_its_start(gru_ckpt, scenario_file, tmp_path):
    """``start_weight``: the rollouts are the plain run's; the saved actor is (1 - w)·actor + w·start,
    and re-running a finished run with another weight re-saves it without training."""
    def cfg(**kw):
        return _config(scenario_file, iterations=2, lr=1e-3, **kw)

    plain = finetune_ppo(gru_ckpt, tmp_path / "plain", cfg(), progress=False)
    half = finetune_ppo(gru_ckpt, tmp_path / "half", cfg(start_weight=0.25), progress=False)
    assert _untimed(read_curve_rows(half.curve_path)) == _untimed(read_curve_rows(plain.curve_path))
    start = load_policy(gru_ckpt)[0].state_dict()
    actor = load_policy(plain.policy_path)[0].state_dict()
    got, info = load_policy(half.policy_path)
    for k, v in got.state_dict().items():
        torch.testing.assert_close(v, 0.75 * actor[k] + 0.25 * start[k], rtol=1e-5, atol=1e-6)
    assert info["ppo_config"]["start_weight"] == 0.25
    assert not all(torch.equal(actor[k], start[k]) for k in start)  # the run moved: the test can fail

    again = finetune_ppo(gru_ckpt, tmp_path / "plain", cfg(start_weight=1.0), progress=False)
    assert again.iterations_this_run == 0
    resaved = load_policy(again.policy_path)[0].state_dict()
    assert all(torch.equal(resaved[k], start[k]) for k in start)

    for bad in (-0.1, 1.5, float("nan"), "half", True):
        with pytest.raises(TrainingError, match="start_weight"):
            PPOConfig(start_weight=bad)


def test_anchor_weight_pulls_the_actor_itself_back_to_its_start(gru_ckpt, scenario_file, tmp_path):
    """``anchor_weight``: after each actor update the actor moves that far back toward the BC start, so
    at 1 it is the start again (and the later rollouts drive it), while the first rollout is the plain run's."""
    def cfg(**kw):
        return _config(scenario_file, **{"iterations": 2, "lr": 1e-3, **kw})

    plain = finetune_ppo(gru_ckpt, tmp_path / "plain", cfg(), progress=False)
    held = finetune_ppo(gru_ckpt, tmp_path / "held", cfg(anchor_weight=1.0), progress=False)
    first_plain, first_held = _untimed(read_curve_rows(plain.curve_path)), _untimed(read_curve_rows(held.curve_path))
    assert first_held[0] == first_plain[0]
    start = load_policy(gru_ckpt)[0].state_dict()
    got = load_policy(held.policy_path)[0].state_dict()
    assert all(torch.equal(got[k], start[k]) for k in start)
    moved = load_policy(plain.policy_path)[0].state_dict()
    assert not all(torch.equal(moved[k], start[k]) for k in start)  # without the anchor the run moved

    half = finetune_ppo(gru_ckpt, tmp_path / "half", cfg(anchor_weight=0.5, iterations=1), progress=False)
    one = finetune_ppo(gru_ckpt, tmp_path / "one", cfg(iterations=1), progress=False)
    a, b = load_policy(one.policy_path)[0].state_dict(), load_policy(half.policy_path)[0].state_dict()
    for k in start:  # one update, then half way back
        torch.testing.assert_close(b[k], 0.5 * a[k] + 0.5 * start[k], rtol=1e-5, atol=1e-6)
    with pytest.raises(TrainingError, match="anchor_weight"):
        PPOConfig(anchor_weight=-0.2)


def test_the_ppo_stage_with_several_seeds_saves_the_mean_of_their_policies(gru_ckpt, scenario_file, tmp_path):
    """``Preset.ppo_seeds``: one PPO run per seed beside each other, the final policy their model soup."""
    import shutil

    from f1tenth_h2h.fingerprints import sha256_file
    from f1tenth_h2h.training.pipeline import RunPaths, get_preset, ppo_curves, stage_ppo

    paths = RunPaths(tmp_path / "run")
    (paths.bc("gru")).mkdir(parents=True)
    shutil.copyfile(gru_ckpt, paths.bc("gru") / "policy.ckpt")
    preset = dataclasses.replace(get_preset("smoke"), dagger_rounds=0, ppo_lstm=None, ppo_seeds=2,
                                 ppo=_config(scenario_file, iterations=1, lr=1e-3))
    stage_ppo(preset, paths, progress=False)
    members = [paths.ppo_seed(s) / "policy.ckpt" for s in (3, 4)]  # _config's seed is 3
    got, info = load_policy(paths.ppo("gru") / "policy.ckpt")
    a, b = (load_policy(m)[0].state_dict() for m in members)
    assert any(not torch.equal(a[k], b[k]) for k in a)  # two seeds, two policies
    for k, v in got.state_dict().items():
        torch.testing.assert_close(v, (a[k] + b[k]) / 2)
    assert info["seeds"] == [3, 4] and [m["sha256"] for m in info["soup"]] == [sha256_file(m) for m in members]
    assert list(ppo_curves(preset, paths)) == ["PPO gru seed 3", "PPO gru seed 4"]
    for bad in (0, 1.5, True):
        with pytest.raises(TrainingError, match="ppo_seeds"):
            dataclasses.replace(preset, ppo_seeds=bad)


@pytest.fixture(scope="module")
def mixed_scenario_file(tmp_path_factory):
    """Two scenarios with the other car ahead (a 0.8 s episode cannot pass it: a follow) and two
    with it behind (the ego stays ahead: an overtake), so a start policy fails some, not all."""
    from f1tenth_h2h.scenarios import Scenario, save_scenario_set
    from f1tenth_h2h.track.lookup import load_track

    track = load_track(TRACK)
    scenarios = [Scenario(track=track.name, s0=15.0 * i, delta_s0=gap, r_opp="center", alpha_opp=0.6,
                          duration=N_STEPS * 0.025, seed=i, scenario_id=f"mixed/{i}")
                 for i, gap in enumerate((3.0, -4.0, 3.0, -4.0))]
    path = tmp_path_factory.mktemp("sets") / "ppo_mixed_v1.json"
    save_scenario_set(scenarios, path, track_lengths={track.name: track.length})
    return str(path)


def test_focus_visits_the_scenarios_the_start_fails_more_often(gru_ckpt, mixed_scenario_file, tmp_path):
    """``focus``: the scenarios the BC start collides in or only follows through are visited
    ``focus`` times per pass, the rest once; ``focus.json`` names them."""
    import json

    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.training.ppo import _visiting_order

    scenarios = list(load_scenario_set(mixed_scenario_file))
    outcomes = [r["outcome"] for r in evaluate("learned", scenarios, ego_kwargs={"path": str(gru_ckpt)},
                                               progress=False).records]
    failed = {sc.scenario_id for sc, o in zip(scenarios, outcomes) if o in ("collision", "follow")}
    assert 0 < len(failed) < len(scenarios)  # the set tells the two apart: the test can fail

    config = _config(mixed_scenario_file, focus=3, shuffle_scenarios=True)
    order = _visiting_order(config, scenarios, gru_ckpt, tmp_path / "focus.json")
    counts = {sc.scenario_id: sum(o.scenario_id == sc.scenario_id for o in order) for sc in scenarios}
    assert counts == {i: 3 if i in failed else 1 for i in counts}
    assert [o.scenario_id for o in order] != sorted(o.scenario_id for o in order)  # shuffled after repeating
    assert _visiting_order(dataclasses.replace(config, focus=1, shuffle_scenarios=False), scenarios, gru_ckpt,
                           tmp_path / "unused.json") == scenarios

    # a resume reads the failures back for the same start and set (here edited, to tell the two apart) ...
    record = tmp_path / "focus.json"
    doc = json.loads(record.read_text())
    kept = next(i for i, sc in enumerate(scenarios) if sc.scenario_id not in failed)
    record.write_text(json.dumps({**doc, "failed_index": [kept]}))
    plain = dataclasses.replace(config, shuffle_scenarios=False)
    assert [o.scenario_id for o in _visiting_order(plain, scenarios, gru_ckpt, record)].count(
        scenarios[kept].scenario_id) == 3
    # ... and evaluates the start again for another order of the set, or a record it cannot use
    expected = {i: 3 if i in failed else 1 for i in counts}
    for stored, visited in ((json.dumps({**doc, "failed_index": [kept]}), scenarios[::-1]),
                            (json.dumps({**doc, "failed_index": [len(scenarios)]}), scenarios),
                            ("not json", scenarios)):
        record.write_text(stored)
        order = _visiting_order(plain, visited, gru_ckpt, record)
        assert {sc.scenario_id: [o.scenario_id for o in order].count(sc.scenario_id) for sc in scenarios} == expected

    run = finetune_ppo(gru_ckpt, tmp_path / "run", _config(mixed_scenario_file, focus=3, iterations=1),
                       progress=False)
    doc = json.loads((run.out_dir / "focus.json").read_text())
    assert doc["focus"] == 3 and doc["scenarios"] == 4 and set(doc["failed_ids"]) == failed
    assert read_curve_rows(run.curve_path)[0]["episodes"] == N_ENVS

    for bad in (0, 1.5, True, "2"):
        with pytest.raises(TrainingError, match="focus"):
            PPOConfig(focus=bad)


def test_mirror_puts_a_share_of_the_worlds_on_the_mirror_image_and_resumes(gru_ckpt, mixed_scenario_file, tmp_path):
    """``mirror``: half the worlds drive the mirrored track on the mirrored scenarios, each part
    with its own focus record, and a resumed run is the uninterrupted one bit for bit."""
    import json

    from f1tenth_h2h.training import ppo

    def cfg(iterations):
        return _config(mixed_scenario_file, mirror=0.5, focus=3, iterations=iterations, lr=1e-3)

    ref = finetune_ppo(gru_ckpt, tmp_path / "ref", cfg(2), progress=False)
    assert all(r["episodes"] == N_ENVS for r in read_curve_rows(ref.curve_path))
    record = json.loads((tmp_path / "ref" / "focus_mirror.json").read_text())
    assert record["scenarios"] == 4 and (tmp_path / "ref" / "focus.json").is_file()

    finetune_ppo(gru_ckpt, tmp_path / "a", cfg(1), progress=False)
    assert finetune_ppo(gru_ckpt, tmp_path / "a", cfg(2), progress=False).iterations_this_run == 1
    assert _untimed(read_curve_rows(tmp_path / "a" / "curve.csv")) == _untimed(read_curve_rows(ref.curve_path))
    got = load_policy(tmp_path / "a" / "policy.ckpt")[0].state_dict()
    want = load_policy(ref.policy_path)[0].state_dict()
    assert all(torch.equal(got[k], want[k]) for k in want)

    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.track.lookup import load_track

    scenarios = list(load_scenario_set(mixed_scenario_file))
    parts = [(load_track(TRACK), scenarios), (load_track(TRACK + ":mirror"), ppo._mirrored(scenarios, TRACK))]
    env = ppo._make_env(cfg(1), parts, ppo._world_split(cfg(1), N_ENVS))
    assert [t.name for t in env.get_attr("track")] == [TRACK] * 2 + [TRACK + ":mirror"] * 2
    assert {sc.track for sc in parts[1][1]} == {TRACK + ":mirror"}
    assert ppo._mirrored([dataclasses.replace(scenarios[0], scenario_id=f"{TRACK}/grid/7")],
                         TRACK)[0].scenario_id == f"{TRACK}:mirror/grid/7"

    with pytest.raises(TrainingError, match="mirror"):
        _config(mixed_scenario_file, mirror=1.5)
    with pytest.raises(TrainingError, match="without a world"):
        finetune_ppo(gru_ckpt, tmp_path / "one", _config(mixed_scenario_file, mirror=0.5, n_envs=1), progress=False)
    assert not (tmp_path / "one").exists()  # refused before any work or any file
