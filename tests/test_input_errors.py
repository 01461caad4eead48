"""Damaged files a user can hand the package: each gives a package error naming the file."""
from __future__ import annotations

import re

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from f1tenth_h2h.errors import DatasetError, PolicyError  # noqa: E402
from f1tenth_h2h.policies.checkpoint import load_policy, save_policy  # noqa: E402
from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig, variant_config  # noqa: E402
from f1tenth_h2h.training import collect_demonstrations  # noqa: E402
from f1tenth_h2h.training.dataset import STEP_KEYS, read_shard  # noqa: E402
from test_demonstrations import _scenarios  # noqa: E402


@pytest.mark.parametrize("field, value, message", [
    ("hidden", "abc", "NetworkConfig.hidden must be a positive integer, got 'abc'"),
    ("hidden", 2.5, "NetworkConfig.hidden must be a positive integer, got 2.5"),
    ("k", "x", "NetworkConfig.k must be a finite number, got 'x'"),
    ("range_max", -1.0, "NetworkConfig.k and range_max must be > 0, got 0.3 and -1.0"),
])
def test_checkpoint_with_a_bad_config_value(tmp_path, field, value, message):
    """A .ckpt whose config holds a bad value: PolicyError naming file and field (raw ValueError before)."""
    path = save_policy(tmp_path / "p.ckpt", End2RaceNet(variant_config("mlp")))
    doc = torch.load(path, weights_only=True)
    doc["config"][field] = value
    torch.save(doc, path)
    with pytest.raises(PolicyError, match=re.escape(f"{path}: bad network config in checkpoint: {message}")):
        load_policy(path)
    with pytest.raises(PolicyError, match=re.escape(message)):
        NetworkConfig(**{field: value})


def test_truncated_shard_is_named_and_collected_again(tmp_path):
    kw = {"expert": "pure_pursuit", "workers": 1, "chunk_size": 1, "progress": False}
    scenarios = _scenarios()[:2]
    path = collect_demonstrations(scenarios, tmp_path / "ds", **kw)
    shard = path / "shard_00001.npz"
    good = read_shard(shard)
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])  # a full disk, a cut copy
    with pytest.raises(DatasetError, match=re.escape(f"{shard}: not a readable demonstration shard (BadZipFile")):
        read_shard(shard)
    with pytest.warns(UserWarning, match=re.escape(f"{shard}: not a readable demonstration shard")):
        collect_demonstrations(scenarios, path, **kw)  # died on BadZipFile before
    again = read_shard(shard)
    assert all(np.array_equal(good[k], again[k]) for k in STEP_KEYS)
