"""LearnedAgent: TorchScript and SB3 policy files, file errors; torch stays unimported until needed."""
from __future__ import annotations

import re
import subprocess
import sys
from typing import Optional

import numpy as np
import pytest
from agent_helpers import agent_obs, stack_obs

from f1tenth_h2h.agents import make_agent, obs_to_vector
from f1tenth_h2h.agents.checks import check_agent
from f1tenth_h2h.agents.learned import LearnedAgent
from f1tenth_h2h.errors import AgentError


def test_importing_agents_does_not_import_torch():
    code = "import sys, f1tenth_h2h.agents as a; a.make_agent; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _scripted_modules(torch):
    class Linear(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.n_beams = 180
            self.net = torch.nn.Linear(181, 2)

        def forward(self, obs):
            return torch.tanh(self.net(obs)) * 0.3

    class Counter(torch.nn.Module):
        """Recurrent: the steering is 0.01 × the number of steps since the episode start."""

        def forward(self, obs, h: Optional[torch.Tensor]):
            if h is None:
                h = torch.zeros(obs.shape[0], 1)
            h = h + 1.0
            return torch.cat([0.01 * h, obs[:, -1:]], dim=1), h

    torch.manual_seed(0)
    return torch.jit.script(Linear()), torch.jit.script(Counter())


@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_learned_torchscript(tmp_path):
    torch = pytest.importorskip("torch")
    linear, counter = _scripted_modules(torch)
    linear.save(str(tmp_path / "linear.pt"))
    counter.save(str(tmp_path / "counter.ts"))
    agent = make_agent("learned", path=tmp_path / "linear.pt", track=None)
    obs = agent_obs(1440, (0, 0.3, 0.1), 3.0)
    expected = linear(torch.as_tensor(obs_to_vector(obs))[None])[0].detach().numpy()
    np.testing.assert_allclose(agent.act(obs), expected, rtol=1e-6)
    np.testing.assert_allclose(agent.act(agent_obs(180, (0, 0.3, 0.1), 3.0)), expected, rtol=1e-6)
    rnn = LearnedAgent(tmp_path / "counter.ts")
    steps = [rnn.act(obs)[0] for _ in range(3)]
    assert steps == pytest.approx([0.01, 0.02, 0.03])
    rnn.reset()
    assert rnn.act(obs).tolist() == pytest.approx([0.01, 3.0])
    rnn.reset()
    assert rnn.act_batch(stack_obs([obs, obs]))[:, 0].tolist() == pytest.approx([0.01, 0.01])
    check_agent(rnn, n_steps=5)


@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_learned_speed_scale_honours_alpha_opp(tmp_path):
    """A learned opponent drives at the scenario's α_opp of its own pace, as every grid opponent does."""
    torch = pytest.importorskip("torch")
    linear, _ = _scripted_modules(torch)
    linear.save(str(tmp_path / "linear.pt"))
    obs = agent_obs(1440, (0, 0.3, 0.1), 3.0)
    full = make_agent("learned", path=tmp_path / "linear.pt")
    slow = make_agent("learned", path=tmp_path / "linear.pt", speed_scale=0.6)  # what the env passes
    np.testing.assert_allclose(slow.act(obs), full.act(obs) * [1.0, 0.6], rtol=1e-6)
    batch = stack_obs([obs, obs])
    np.testing.assert_allclose(slow.act_batch(batch), full.act_batch(batch) * [1.0, 0.6], rtol=1e-6)
    for bad in (0.0, 2.0, True, "fast"):
        with pytest.raises(AgentError, match="speed_scale must be in"):
            LearnedAgent(tmp_path / "linear.pt", speed_scale=bad)


class _FlatEnv:
    """A dummy env with the flat observation and physical action boxes."""

    def __new__(cls):
        import gymnasium as gym

        class Env(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, (181,), np.float32)
            action_space = gym.spaces.Box(np.array([-0.4189, -5.0], np.float32), np.array([0.4189, 17.9], np.float32))

            def reset(self, seed=None, options=None):
                return np.zeros(181, np.float32), {}

            def step(self, action):
                return np.zeros(181, np.float32), 0.0, False, False, {}

        return Env()


def test_learned_sb3_ppo_and_recurrent_ppo(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    contrib = pytest.importorskip("sb3_contrib")
    obs = agent_obs(1440, (0, 0.2, 0.0), 2.5)
    vec = obs_to_vector(obs)[None]
    ppo = sb3.PPO("MlpPolicy", _FlatEnv(), policy_kwargs={"net_arch": [8]}, n_steps=8, batch_size=8, seed=0, device="cpu")
    ppo.save(tmp_path / "ppo.zip")
    agent = LearnedAgent(tmp_path / "ppo.zip")
    np.testing.assert_allclose(agent.act(obs), ppo.predict(vec, deterministic=True)[0][0], rtol=1e-6)
    rec = contrib.RecurrentPPO("MlpLstmPolicy", _FlatEnv(), n_steps=8, batch_size=8, seed=0, device="cpu",
                               policy_kwargs={"net_arch": [8], "lstm_hidden_size": 8})
    rec.save(tmp_path / "rec.zip")
    agent = LearnedAgent(tmp_path / "rec.zip")
    first, state = rec.predict(vec, state=None, episode_start=np.ones(1, bool), deterministic=True)
    second, _ = rec.predict(vec, state=state, episode_start=np.zeros(1, bool), deterministic=True)
    assert not np.allclose(first, second)  # the LSTM state matters, so keeping it is tested
    np.testing.assert_allclose([agent.act(obs), agent.act(obs)], [first[0], second[0]], rtol=1e-5)
    agent.reset()
    np.testing.assert_allclose(agent.act(obs), first[0], rtol=1e-5)


def test_learned_file_errors(tmp_path):
    with pytest.raises(AgentError, match="does not exist"):
        LearnedAgent(tmp_path / "missing.zip")
    (tmp_path / "model.xyz").write_bytes(b"")
    with pytest.raises(AgentError, match="cannot tell the format"):
        LearnedAgent(tmp_path / "model.xyz")
    (tmp_path / "model.onnx").write_bytes(b"not onnx")
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        with pytest.raises(AgentError, match=re.escape("needs 'onnxruntime', which is not installed; pip install onnxruntime")):
            LearnedAgent(tmp_path / "model.onnx")
    else:
        with pytest.raises(AgentError, match="cannot load ONNX model"):
            LearnedAgent(tmp_path / "model.onnx")
    (tmp_path / "bad.pt").write_bytes(b"junk")
    with pytest.raises(AgentError, match="cannot load .* as TorchScript"):
        LearnedAgent(tmp_path / "bad.pt")

