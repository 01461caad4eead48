"""No file a user loads runs code: planted pickle payloads in every format are refused or ignored.

The payload is a pickle whose ``__reduce__`` opens (creates) a marker file, so a test
sees at once whether anything unpickled it. SB3's own loader does run it
(``trust=True``), which shows the payload is live.
"""
from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile

import numpy as np
import pytest

from f1tenth_h2h.agents import make_agent
from f1tenth_h2h.agents.learned import LearnedAgent
from f1tenth_h2h.errors import AgentError, DatasetError

torch = pytest.importorskip("torch")


class _Plant:
    """Unpickling this creates ``marker``: the planted code."""

    def __init__(self, marker) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "PWNED"
    yield path


def _payload(marker) -> str:
    return base64.b64encode(pickle.dumps(_Plant(marker))).decode()


def _obs():
    return {"scan": np.full(1440, 5.0, np.float32), "speed": np.float32(2.0)}


@pytest.fixture(scope="module")
def end2race_zip(tmp_path_factory):
    """A real RecurrentPPO zip of the End2Race policy, and the actions its own model predicts."""
    pytest.importorskip("sb3_contrib")
    import gymnasium as gym

    from f1tenth_h2h.observations import obs_to_vector
    from f1tenth_h2h.policies.network import End2RaceNet
    from f1tenth_h2h.policies.sb3_policy import recurrent_ppo_from_network

    class Env(gym.Env):
        observation_space = gym.spaces.Box(0.0, 10.0, (181,), np.float32)
        action_space = gym.spaces.Box(np.array([-0.4189, -5.0], np.float32), np.array([0.4189, 17.9], np.float32))

        def reset(self, seed=None, options=None):
            return np.zeros(181, np.float32), {}

        def step(self, action):
            return np.zeros(181, np.float32), 0.0, False, False, {}

    torch.manual_seed(0)
    model = recurrent_ppo_from_network(End2RaceNet(), Env(), n_steps=8, batch_size=8, device="cpu", seed=0)
    path = tmp_path_factory.mktemp("sb3") / "end2race.zip"
    model.save(path)
    vec = obs_to_vector({k: np.asarray(v)[None] for k, v in _obs().items()})
    first, state = model.predict(vec, state=None, episode_start=np.ones(1, bool), deterministic=True)
    second, _ = model.predict(vec, state=state, episode_start=np.zeros(1, bool), deterministic=True)
    return path, np.concatenate([first, second])


def _rewrite(src, dst, data=None, files=None):
    """Copy an SB3 zip, replacing its ``data`` JSON and/or some member files."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            blob = zin.read(item.filename)
            if item.filename == "data" and data is not None:
                blob = json.dumps(data).encode()
            if files and item.filename in files:
                blob = files[item.filename]
            zout.writestr(item, blob)
    return dst


def _data(path) -> dict:
    with zipfile.ZipFile(path) as z:
        return json.loads(z.read("data"))


# ------------------------------------------------------------------------------ SB3 zips
def test_sb3_zip_with_planted_blobs_loads_without_running_them(end2race_zip, tmp_path, marker):
    src, want = end2race_zip
    data = _data(src)
    planted = 0
    for value in data.values():
        if isinstance(value, dict) and ":serialized:" in value:
            value[":serialized:"] = _payload(marker)
            planted += 1
    assert planted >= 3  # policy class, spaces, schedules
    path = _rewrite(src, tmp_path / "planted.zip", data=data)
    agent = make_agent("learned", path=path)
    assert not marker.exists()
    np.testing.assert_allclose([agent.act(_obs()), agent.act(_obs())], want, rtol=1e-5, atol=1e-6)
    assert agent.recurrent

    try:  # SB3's own loader unpickles the blobs: the payload is live
        LearnedAgent(path, trust=True)
    except AgentError:
        pass
    assert marker.exists()


def test_sb3_zip_with_pickled_policy_kwargs_needs_trust(end2race_zip, tmp_path, marker):
    src, _ = end2race_zip
    data = _data(src)
    data["policy_kwargs"] = {":type:": "<class 'dict'>", ":serialized:": _payload(marker), "network": "{}"}
    path = _rewrite(src, tmp_path / "kwargs.zip", data=data)
    with pytest.raises(AgentError, match=r"policy_kwargs \(network\) are stored pickled.*pass trust=True"):
        make_agent("learned", path=path)
    assert not marker.exists()


def test_sb3_zip_of_an_unknown_policy_class_needs_trust(end2race_zip, tmp_path, marker):
    src, _ = end2race_zip
    data = _data(src)
    data["policy_class"] = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": _payload(marker),
                            "__module__": "evil.policies", "__init__": "<function EvilPolicy.__init__ at 0x1>"}
    path = _rewrite(src, tmp_path / "class.zip", data=data)
    with pytest.raises(AgentError, match=r"policy class evil\.policies\.EvilPolicy is not one this package "
                                         r"rebuilds without unpickling.*pass trust=True"):
        LearnedAgent(path)
    assert not marker.exists()


def test_sb3_zip_whose_weights_are_a_pickle_is_refused(end2race_zip, tmp_path, marker):
    src, _ = end2race_zip
    buffer = io.BytesIO()
    torch.save({"weight": _Plant(marker)}, buffer)
    path = _rewrite(src, tmp_path / "weights.zip", files={"policy.pth": buffer.getvalue()})
    with pytest.raises(AgentError, match=r"policy.pth is not a plain state dict \(weights_only loading refused"):
        LearnedAgent(path)
    assert not marker.exists()


def test_trust_must_be_a_bool(end2race_zip):
    with pytest.raises(AgentError, match="trust must be True or False, got 'yes'"):
        LearnedAgent(end2race_zip[0], trust="yes")


# ------------------------------------------------------------------------------ other formats
def test_checkpoint_with_a_planted_pickle_is_refused(tmp_path, marker):
    from f1tenth_h2h.policies.checkpoint import FORMAT, VERSION
    from f1tenth_h2h.policies.network import NetworkConfig

    path = tmp_path / "policy.ckpt"
    torch.save({"format": FORMAT, "version": VERSION, "config": NetworkConfig().to_dict(), "state_dict": {},
                "info": _Plant(marker)}, path)
    with pytest.raises(AgentError, match=r"policy.ckpt is not a readable End2Race checkpoint \(UnpicklingError"):
        make_agent("learned", path=path)
    assert not marker.exists()


@pytest.mark.parametrize("save", ["torch", "pickle"])
def test_torchscript_suffix_with_a_planted_pickle_is_refused(tmp_path, marker, save):
    path = tmp_path / "model.pt"
    if save == "torch":
        torch.save(_Plant(marker), path)
    else:
        path.write_bytes(pickle.dumps(_Plant(marker)))
    with pytest.raises(AgentError, match="cannot load .*model.pt as TorchScript"):
        LearnedAgent(path)
    assert not marker.exists()


def test_onnx_suffix_with_a_planted_pickle_is_refused(tmp_path, marker):
    pytest.importorskip("onnxruntime")
    path = tmp_path / "model.onnx"
    path.write_bytes(pickle.dumps(_Plant(marker)))
    with pytest.raises(AgentError, match="cannot load ONNX model"):
        LearnedAgent(path)
    assert not marker.exists()


def test_demonstration_shard_with_a_planted_pickle_is_refused(tmp_path, marker):
    from f1tenth_h2h.training.dataset import STEP_KEYS, read_shard, read_shard_meta

    path = tmp_path / "shard_00000.npz"
    planted = np.array([_Plant(marker)], dtype=object)
    np.savez(path, **{key: planted for key in (*STEP_KEYS, "offsets", "meta")})
    for read in (read_shard, read_shard_meta):
        with pytest.raises(DatasetError, match="not a readable demonstration shard .*allow_pickle=False"):
            read(path)
    assert not marker.exists()
