"""The mixture-density head: it drives its most probable mode, its likelihood has known values,
and unlike the squared-error head it copies a two-sided expert as one committed side."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from f1tenth_h2h.errors import PolicyError
from f1tenth_h2h.policies.network import End2RaceNet, MixtureHead, NetworkConfig, variant_config
from f1tenth_h2h.training.bc import BCConfig, mixture_loss, network_bc_loss, train_bc

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _set_head(head: MixtureHead, logits, means, log_std) -> None:
    """Zero weights, the outputs as biases: the head then gives these parameters for any input."""
    with torch.no_grad():
        head.linear.weight.zero_()
        head.linear.bias.copy_(torch.tensor([*logits, *np.ravel(means), *np.ravel(log_std)], dtype=torch.float32))


def test_the_head_drives_the_mean_of_its_most_probable_component():
    head = MixtureHead(4, 3)
    _set_head(head, [0.1, 2.0, -1.0], [[0.3, 5.0], [-0.2, 6.0], [0.0, 1.0]], np.zeros((3, 2)))
    logits, means, log_std = head.parameters_of(torch.randn(2, 5, 4))
    assert logits.shape == (2, 5, 3) and means.shape == log_std.shape == (2, 5, 3, 2)
    torch.testing.assert_close(head(torch.randn(2, 5, 4)), torch.tensor([-0.2, 6.0]).expand(2, 5, 2))
    head.drive = "mean"  # the weighted mean of the three
    w = torch.softmax(torch.tensor([0.1, 2.0, -1.0]), 0)
    want = w[0] * torch.tensor([0.3, 5.0]) + w[1] * torch.tensor([-0.2, 6.0]) + w[2] * torch.tensor([0.0, 1.0])
    torch.testing.assert_close(head(torch.randn(3, 4)), want.expand(3, 2))
    head.drive = "mode"
    _set_head(head, [0.0, 0.0, 0.0], np.zeros((3, 2)), [[-50.0, 0.0], [0.0, 0.0], [50.0, 0.0]])  # clamped
    low, high = MixtureHead.LOG_STD_RANGE
    assert head.parameters_of(torch.zeros(1, 4))[2][0, :, 0].tolist() == [low, 0.0, high]


def test_loss_known_answers():
    y = torch.tensor([[[0.5, 3.0]]])
    mask = torch.ones(1, 1, dtype=torch.bool)
    c = 0.5 * math.log(2 * math.pi)
    zeros, unit = torch.zeros(1, 1, 2), torch.zeros(1, 1, 2, 2)
    # two equal unit Gaussians at 0: steering N(0, 1) (0.125 + c); each owns half: speed 4.5 + c
    assert mixture_loss(zeros, unit, unit, y, mask).item() == pytest.approx(0.125 + c + 4.5 + c, rel=1e-6)
    # stds of e^-1: z = 0.5·e and 3·e, and log σ = -1 in each term
    got = mixture_loss(zeros, unit, unit - 1.0, y, mask)
    assert got.item() == pytest.approx((0.125 * math.e ** 2 - 1 + c) + (4.5 * math.e ** 2 - 1 + c), rel=1e-6)
    # one component at the target, the other far off: it owns nothing, so its speed does not count
    means = torch.tensor([[[[0.5, 3.0], [9.0, 99.0]]]])
    got = mixture_loss(zeros, means, unit, y, mask)
    assert got.item() == pytest.approx(math.log(2) + c + c, rel=1e-5)
    # masked steps do not count
    y2, m2 = torch.cat([y, torch.full((1, 1, 2), 1e3)], 1), torch.tensor([[True, False]])
    got2 = mixture_loss(torch.zeros(1, 2, 2), means.expand(1, 2, 2, 2), torch.zeros(1, 2, 2, 2), y2, m2)
    assert got2.item() == pytest.approx(got.item(), rel=1e-6)


def _bimodal_episodes(n: int = 64, t: int = 6, seed: int = 0):
    """One input; the 'expert' steers +0.3 rad in 60 % of the episodes, -0.3 in the rest."""
    rng = np.random.default_rng(seed)
    x = torch.full((n, t, 181), 5.0)
    side = np.where(rng.random(n) < 0.6, 0.3, -0.3)
    y = torch.stack([torch.tensor(side, dtype=torch.float32)[:, None].expand(n, t), torch.full((n, t), 4.0)], -1)
    return x, y, torch.ones(n, t, dtype=torch.bool)


@pytest.mark.parametrize("mixture", [0, 2])
def test_a_two_sided_expert_is_copied_as_one_side_not_the_average(mixture):
    """Seeded: a mixture's training can also settle on one broad component covering both sides
    (2 of 4 seeds of this toy), as the quick BC run's mixture left one of its 3 components unused."""
    torch.manual_seed(0)
    net = End2RaceNet(NetworkConfig(core="mlp", hidden=16, head_hidden=16, mask_p=0.0, mixture=mixture))
    x, y, m = _bimodal_episodes()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(600):
        loss, _, _ = network_bc_loss(net, net.features(x)[0], y, m, speed_weight=0.05)
        opt.zero_grad()
        loss.backward()
        opt.step()
    steer = net.eval()(x[:1])[0][0, :, 0]
    if mixture:
        assert 0.2 < steer.min().item() and steer.max().item() < 0.36  # the majority side (0.3), committed
    else:
        assert steer.abs().max().item() < 0.1  # squared error: the timid middle (mean 0.06)


def test_bc_trains_a_mixture_network_that_loads_and_drives(dataset_dir, tmp_path):
    from f1tenth_h2h.policies.checkpoint import load_policy

    cfg = BCConfig(network={"hidden": 16, "head_hidden": 16, "mixture": 2}, epochs=2, lr=3e-3, batch_size=2,
                   val_fraction=0.3, device="cpu", chunk_steps=12, burn_in=6)
    res = train_bc(dataset_dir, tmp_path / "mix", cfg, progress=False)
    assert math.isfinite(res.best_val_loss)
    net, _ = load_policy(res.policy_path)
    assert net.config.mixture == 2 and isinstance(net.head[2], MixtureHead)
    action, _ = net(torch.rand(1, 3, 181) * 5)
    assert action.shape == (1, 3, 2) and torch.isfinite(action).all()


@pytest.mark.parametrize("bad", [{"mixture": 1}, {"mixture": -1}, {"mixture": 2.0}, {"mixture": True},
                                 {"mixture": 2, "mixture_drive": "average"}, {"mixtures": 2}])
def test_bad_mixture_options_are_named(bad):
    with pytest.raises(PolicyError, match="mixture"):
        variant_config("gru", **bad)
