"""End2Race deployment: the .ckpt runner in LearnedAgent (ego and opponent), TorchScript/ONNX exports."""
from __future__ import annotations

import functools
import re
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from f1tenth_h2h.agents import make_agent  # noqa: E402
from f1tenth_h2h.agents.learned import LearnedAgent  # noqa: E402
from f1tenth_h2h.agents.registry import register_agent  # noqa: E402
from f1tenth_h2h.errors import AgentError, PolicyError  # noqa: E402
from f1tenth_h2h.evaluation.head_to_head import run_chunk  # noqa: E402
from f1tenth_h2h.policies import export  # noqa: E402
from f1tenth_h2h.policies.checkpoint import save_policy  # noqa: E402
from f1tenth_h2h.policies.network import End2RaceNet, variant_config  # noqa: E402
from f1tenth_h2h.policies.runner import PolicyRunner, load_runner  # noqa: E402
from f1tenth_h2h.scenarios import Scenario  # noqa: E402

TRACK = "procedural:3"
CORES = ("gru", "lstm", "mlp", "transformer")


def tiny_net(core: str, seed: int = 0, gentle: bool = False) -> End2RaceNet:
    """A small network of each core; ``gentle`` = actions near (0 rad, 2 m/s), always in range."""
    torch.manual_seed(seed)
    net = End2RaceNet(variant_config(core, hidden=24, ff=24, head_hidden=16, history=6, layers=1))
    if gentle:
        with torch.no_grad():
            net.head[-1].weight.mul_(0.05)
            net.head[-1].bias.copy_(torch.tensor([0.0, 2.0]))
    return net.eval()


def scenarios(n: int, **kw) -> list[Scenario]:
    return [Scenario(track=TRACK, s0=15.0 * i, delta_s0=4.0, r_opp=("left", "center", "right")[i % 3],
                     alpha_opp=0.5, duration=0.75, seed=i, scenario_id=f"x/{i}", **kw) for i in range(n)]


@pytest.fixture(scope="module")
def real_obs() -> list[dict]:
    """30 steps of the ego's batched observations (2 worlds, 1440 beams) behind Pure Pursuit."""
    frames: list[dict] = []
    run_chunk("pure_pursuit", scenarios(2),
              on_step=lambda obs, actions, active: frames.append({k: v[:, 0].copy() for k, v in obs.items()}))
    assert len(frames) >= 30 and frames[0]["scan"].shape == (2, 1440)
    return frames[:30]


def rollout(agent, frames: list[dict]) -> np.ndarray:
    agent.reset()
    return np.stack([agent.act_batch(f) for f in frames])


# --- the .ckpt runner ----------------------------------------------------------------------
def test_ckpt_drives_as_ego_and_as_opponent(tmp_path):
    ckpt = save_policy(tmp_path / "gru.ckpt", tiny_net("gru", gentle=True))
    register_agent("ckpt_test_opponent", functools.partial(LearnedAgent, ckpt), overwrite=True)
    seen: list[tuple] = []
    records = run_chunk("learned", scenarios(2, opponent="ckpt_test_opponent"), ego_kwargs={"path": ckpt},
                        on_step=lambda obs, actions, active: seen.append(
                            ({k: v.copy() for k, v in obs.items()}, actions.copy(), active.copy())))
    assert len(records) == 2 and all(r["outcome"] != "opponent_fault" for r in records)
    assert all(r["progress"] > 0 for r in records)
    # replay both cars' observations through fresh runners: the run kept each world's state, and
    # the opponent drove at the scenarios' α_opp (0.5) of the policy's speed
    for car, speed_scale in ((0, 1.0), (1, 0.5)):
        runner = load_runner(ckpt)
        for obs, actions, active in seen:
            want = runner.act({k: v[:, car] for k, v in obs.items()}) * [1.0, speed_scale]
            np.testing.assert_allclose(actions[active, car], want[active], rtol=1e-6, atol=1e-7)
    steer = np.array([a[:, 0, 0] for _, a, _ in seen])
    assert np.ptp(steer) > 0  # the policy reacts to its input, so the replay check is not vacuous


def test_make_agent_learned_ckpt_and_state_reset(tmp_path, real_obs):
    ckpt = save_policy(tmp_path / "p.ckpt", tiny_net("gru"), info={"stage": "test"})
    agent = make_agent("learned", path=ckpt, track=None)
    assert agent.runner.info == {"stage": "test"} and agent.runner.n_beams == 180
    first = [agent.act_batch(f) for f in real_obs[:3]]
    agent.reset()
    again = agent.act_batch(real_obs[0])
    np.testing.assert_array_equal(again, first[0])
    stale = PolicyRunner(agent.runner.net)  # same net, but no reset: the GRU state matters
    stale.act(real_obs[0])
    assert not np.allclose(stale.act(real_obs[0]), first[0], atol=1e-6)
    # reset only world 1: world 0 goes on, world 1 starts over
    runner = PolicyRunner(agent.runner.net)
    runner.act(real_obs[0])
    runner.reset(worlds=[1])
    out = runner.act(real_obs[1])
    np.testing.assert_allclose(out[0], first[1][0], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(out[1], PolicyRunner(runner.net).act(real_obs[1])[1], rtol=1e-6, atol=1e-7)
    # a new batch size starts a new set of episodes; one car through act()
    single = {k: v[0] for k, v in real_obs[0].items()}
    np.testing.assert_allclose(agent.act(single), first[0][0], rtol=1e-6)


def test_importing_learned_does_not_import_torch():
    code = "import sys, f1tenth_h2h.agents.learned; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_ckpt_errors(tmp_path):
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(AgentError, match=re.escape(f"cannot load End2Race checkpoint {junk}")):
        LearnedAgent(junk)
    other = tmp_path / "dict.ckpt"
    torch.save({"format": "something.else", "state_dict": {}}, other)
    with pytest.raises(AgentError, match="format 'something.else', expected an End2Race checkpoint"):
        make_agent("learned", path=other)
    lstm = save_policy(tmp_path / "lstm.ckpt", tiny_net("lstm"))
    with pytest.raises(AgentError, match=r"another End2Race architecture: core='lstm' \(expected 'gru'\)"):
        load_runner(lstm, expect="gru")
    with pytest.raises(AgentError, match="reads 180 beams; n_beams=90 was asked for"):
        LearnedAgent(lstm, n_beams=90)
    # a GRU config with LSTM weights: caught at load, not as a shape error later
    doc = torch.load(lstm, weights_only=True)
    doc["config"]["core"] = "gru"
    torch.save(doc, tmp_path / "mixed.ckpt")
    with pytest.raises(AgentError, match="weights do not fit a gru network"):
        LearnedAgent(tmp_path / "mixed.ckpt")
    with pytest.raises(PolicyError, match="wants an End2RaceNet or a .ckpt path, got dict"):
        export.export_torchscript({}, tmp_path / "x.pt")


# --- exports -------------------------------------------------------------------------------
@pytest.mark.parametrize("core", CORES)
def test_exports_match_the_checkpoint_runner(tmp_path, real_obs, core):
    ckpt = save_policy(tmp_path / f"{core}.ckpt", tiny_net(core, seed=3))
    want = rollout(LearnedAgent(ckpt), real_obs)
    ts = LearnedAgent(export.export_torchscript(ckpt, tmp_path / f"{core}.pt"))
    onnx = LearnedAgent(export.export_onnx(ckpt, tmp_path / f"{core}.onnx"))
    stateful = core != "mlp"
    assert ts.runner.recurrent == stateful and ts.runner.n_beams == 180
    assert [i.name for i in onnx.runner.inputs] == ["obs", "h"][: 1 + stateful]
    assert onnx.runner.inputs[0].shape == ["batch", 181]
    for agent in (ts, onnx):
        got = rollout(agent, real_obs)
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=0, err_msg=agent.name)
    if stateful:  # the state is carried: step 30 differs from what a fresh start gives on that input
        assert not np.allclose(want[-1], LearnedAgent(ckpt).act_batch(real_obs[-1]), atol=1e-6)


def test_a_mixture_head_exports_its_chosen_mode(tmp_path, real_obs):
    torch.manual_seed(4)
    net = End2RaceNet(variant_config("gru", hidden=24, head_hidden=16, mixture=3)).eval()
    ckpt = save_policy(tmp_path / "mixture.ckpt", net)
    want = rollout(LearnedAgent(ckpt), real_obs)
    for agent in (LearnedAgent(export.export_torchscript(ckpt, tmp_path / "m.pt")),
                  LearnedAgent(export.export_onnx(ckpt, tmp_path / "m.onnx"))):
        np.testing.assert_allclose(rollout(agent, real_obs), want, atol=1e-5, rtol=0, err_msg=agent.name)


def test_export_leaves_the_net_alone_and_rejects_a_wrong_export(tmp_path, monkeypatch):
    net = tiny_net("gru")
    net.train()
    export.export_torchscript(net, tmp_path / "ok.pt")
    assert net.training  # the export worked on a copy
    original = export._Step.forward
    monkeypatch.setattr(export._Step, "forward", lambda self, obs, h: (original(self, obs, h)[0] + 1e-3, h))
    with pytest.raises(PolicyError, match="TorchScript export of the gru network differs from the eager network"):
        export.export_torchscript(net, tmp_path / "bad.pt")
    assert not (tmp_path / "bad.pt").exists()
