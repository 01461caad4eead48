"""Truncated BPTT for BC (f1tenth_h2h.training.windows): every step in one window, burn-in, training."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from f1tenth_h2h.errors import TrainingError
from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig
from f1tenth_h2h.training.bc import BCConfig, train_bc
from f1tenth_h2h.training.windows import episode_windows, gather_windows, window_forward

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # dataset_dir: tests/conftest.py
CPU = torch.device("cpu")


def _episodes(lengths, t_max=50, dim=181, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(len(lengths), t_max, dim, generator=g) * 5.0
    y = torch.rand(len(lengths), t_max, 2, generator=g)
    m = (torch.arange(t_max)[None] < torch.tensor(lengths)[:, None]).float()
    return x, y, m


def test_windows_cover_every_real_step_once():
    lengths = np.array([50, 17, 0, 31])
    rows, starts = episode_windows(lengths, np.array([0, 1, 3]), 10, seed=3)
    assert sorted(zip(rows.tolist(), starts.tolist())) == (
        [(0, s) for s in range(0, 50, 10)] + [(1, 0), (1, 10)] + [(3, s) for s in (0, 10, 20, 30)])
    again = episode_windows(lengths, np.array([0, 1, 3]), 10, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip((rows, starts), again))  # seeded
    _, _, y, m, at_start = gather_windows(_episodes(lengths), rows, starts, 10, 4, CPU)
    assert m.sum() == 50 + 17 + 31 and at_start.tolist() == (starts == 0).tolist()
    # the windows' masked targets are exactly the episodes' real steps
    x_full, y_full, m_full = _episodes(lengths)
    for i, (r, s) in enumerate(zip(rows, starts)):
        n = int(m[i].sum())
        assert n == min(10, lengths[r] - s)
        assert torch.equal(y[i, :n], y_full[r, s:s + n])


def test_burn_in_rebuilds_the_state_and_episode_starts_begin_from_zeros():
    """A window's actions (the head on its features) with a burn-in as long as its prefix equal the
    whole episode's; at an episode start the state is zeros whatever the burn-in holds."""
    torch.manual_seed(0)
    net = End2RaceNet(NetworkConfig(hidden=16)).eval()
    x, y, m = _episodes([40, 40], t_max=40)
    full, _ = net(x)
    rows, starts = np.array([0, 1, 1]), np.array([20, 0, 30])
    burn, xw, _, _, at_start = gather_windows((x, y, m), rows, starts, 10, 20, CPU)
    pred = net.head(window_forward(net, burn, xw, at_start))
    torch.testing.assert_close(pred[0], full[0, 20:30], atol=1e-6, rtol=0)  # 20-step burn-in = the whole prefix
    torch.testing.assert_close(pred[1], full[1, 0:10], atol=1e-6, rtol=0)  # episode start: zero state
    assert (pred[2] - full[1, 30:40]).abs().max() < 1e-2  # a 20-step burn-in of a 30-step prefix: close
    no_burn = net.head(window_forward(net, burn[:, :0], xw, at_start))
    assert (no_burn[0] - full[0, 20:30]).abs().max() > (pred[0] - full[0, 20:30]).abs().max()


def test_chunked_bc_trains_and_is_checked(dataset_dir, tmp_path):
    cfg = BCConfig(network={"hidden": 32}, epochs=3, lr=3e-3, batch_size=4, val_fraction=0.3, device="cpu",
                   chunk_steps=12, burn_in=6)
    res = train_bc(dataset_dir, tmp_path / "chunked", cfg, progress=False)
    plain = train_bc(dataset_dir, tmp_path / "plain", BCConfig(**{**cfg.to_dict(), "chunk_steps": None}),
                     progress=False)
    assert math.isfinite(res.best_val_loss) and res.final_train_loss < 0.5 * res_first_loss(res)
    assert res.final_train_loss != plain.final_train_loss
    for bad, match in (({"chunk_steps": 0}, "chunk_steps"), ({"chunk_steps": 10, "burn_in": 11}, "burn_in"),
                       ({"burn_in": -1}, "burn_in")):
        with pytest.raises(TrainingError, match=match):
            BCConfig(**bad)


def res_first_loss(res) -> float:
    import csv

    with open(res.curve_path) as f:
        return float(next(csv.DictReader(f))["train_loss"])
