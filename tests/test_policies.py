"""The End2Race network, its variants and checkpoints: known answers and clear errors."""
from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from f1tenth_h2h.errors import PolicyError  # noqa: E402
from f1tenth_h2h.policies.checkpoint import load_policy, save_policy  # noqa: E402
from f1tenth_h2h.policies.network import (  # noqa: E402
    VARIANTS,
    End2RaceNet,
    NetworkConfig,
    ObservationEncoder,
    average_networks,
    count_parameters,
    interpolate_networks,
    variant_config,
)


def test_paper_network_has_850556_parameters():
    net = End2RaceNet()
    assert count_parameters(net) == 850_556
    # by hand: speed Linear(1→30) + mask 30 + GRU 3·(210·420 + 420·420 + 2·420) + head
    assert 60 + 30 + 3 * (210 * 420 + 420 * 420 + 2 * 420) + (420 * 128 + 128) + (128 * 2 + 2) == 850_556


@pytest.mark.parametrize("variant, expected", [
    ("no_norm", 850_556), ("linear_norm", 850_556),
    ("lstm", 60 + 30 + 4 * (210 * 420 + 420 * 420 + 2 * 420) + 53_888 + 258),
    ("mlp", 60 + 30 + (210 * 420 + 420) + 53_888 + 258),
])
def test_variant_parameter_counts(variant, expected):
    assert count_parameters(End2RaceNet(variant_config(variant))) == expected


def test_sigmoid_normalisation_known_values():
    enc = ObservationEncoder(NetworkConfig())
    x = torch.tensor([0.0, 10.0, 1e6])
    got = enc.normalise(x)
    assert got[0].item() == pytest.approx(1.0)
    assert got[1].item() == pytest.approx(2 * (1 - 1 / (1 + math.exp(-3.0))), rel=1e-6)  # 0.0949
    assert got[2].item() == pytest.approx(0.0, abs=1e-9)
    lin = ObservationEncoder(NetworkConfig(normalisation="linear"))
    assert lin.normalise(torch.tensor([5.0])).item() == pytest.approx(0.5)


def test_speed_mask_only_in_training():
    torch.manual_seed(0)
    enc = ObservationEncoder(NetworkConfig(mask_p=0.5))
    obs = torch.rand(4000, 181) * 5
    enc.eval()
    speed_part = enc(obs)[:, 180:]
    assert torch.allclose(speed_part, enc.speed(obs[:, 180:]))
    enc.train()
    masked = (enc(obs)[:, 180:] == enc.mask_embedding).all(dim=1).float().mean().item()
    assert masked == pytest.approx(0.5, abs=0.04)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_step_by_step_equals_whole_sequence(variant):
    torch.manual_seed(1)
    net = End2RaceNet(variant_config(variant)).eval()
    obs = torch.rand(3, 26, 181) * 8  # longer than the transformer's 20-step history
    with torch.no_grad():
        whole, final = net(obs)
        state, steps = None, []
        for t in range(obs.shape[1]):
            action, state = net.step(obs[:, t], state)
            steps.append(action)
    assert whole.shape == (3, 26, 2) and final.shape == (3, net.state_size)
    assert torch.allclose(torch.stack(steps, 1), whole, atol=1e-5)
    assert torch.allclose(state, final, atol=1e-5)


def test_transformer_sees_only_its_history():
    torch.manual_seed(2)
    net = End2RaceNet(variant_config("transformer", history=4)).eval()
    a, b = torch.rand(1, 10, 181) * 8, torch.rand(1, 10, 181) * 8
    b[:, -4:] = a[:, -4:]  # same last 4 steps, different past
    with torch.no_grad():
        assert torch.allclose(net(a)[0][:, -1], net(b)[0][:, -1], atol=1e-5)
        assert not torch.allclose(net(a)[0][:, -5], net(b)[0][:, -5], atol=1e-5)


def test_bad_config_and_input_raise_clear_errors():
    with pytest.raises(PolicyError, match="core"):
        NetworkConfig(core="rnn")
    with pytest.raises(PolicyError, match="normalisation"):
        NetworkConfig(normalisation="tanh")
    with pytest.raises(PolicyError, match="unknown End2Race variant"):
        variant_config("gpt")
    with pytest.raises(PolicyError, match="heads"):
        NetworkConfig(core="transformer", heads=4)
    with pytest.raises(PolicyError, match="181"):
        End2RaceNet()(torch.zeros(1, 5, 100))


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(3)
    net = End2RaceNet(variant_config("lstm"))
    path = save_policy(tmp_path / "p.ckpt", net, {"epoch": 7})
    loaded, info = load_policy(path, expect="lstm")
    assert info == {"epoch": 7}
    assert not loaded.training
    obs = torch.rand(2, 5, 181)
    with torch.no_grad():
        assert torch.equal(net.eval()(obs)[0], loaded(obs)[0])
    assert not list(tmp_path.glob(".*.tmp"))  # atomic write leaves no temporary file


def test_checkpoint_of_another_architecture_is_refused(tmp_path):
    path = save_policy(tmp_path / "mlp.ckpt", End2RaceNet(variant_config("mlp")))
    with pytest.raises(PolicyError, match="core='mlp' \\(expected 'gru'\\)"):
        load_policy(path, expect="gru")
    doc = torch.load(path, weights_only=True)
    doc["state_dict"]["head.0.weight"] = torch.zeros(3, 3)
    torch.save(doc, tmp_path / "bad.ckpt")
    with pytest.raises(PolicyError, match="wrong shape"):
        load_policy(tmp_path / "bad.ckpt")


def test_non_checkpoints_are_refused(tmp_path):
    with pytest.raises(PolicyError, match="does not exist"):
        load_policy(tmp_path / "missing.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"not a torch file")
    with pytest.raises(PolicyError, match="not a readable"):
        load_policy(tmp_path / "junk.ckpt")
    torch.save({"format": "something.else"}, tmp_path / "other.ckpt")
    with pytest.raises(PolicyError, match="format 'something.else'"):
        load_policy(tmp_path / "other.ckpt")


def test_average_networks_is_the_uniform_mean_of_the_weights():
    torch.manual_seed(0)
    nets = [End2RaceNet() for _ in range(3)]
    soup = average_networks(nets)
    for x, *members in zip(soup.parameters(), *(n.parameters() for n in nets)):
        torch.testing.assert_close(x, sum(members) / 3)
    alone = average_networks(nets[:1])
    assert all(torch.equal(x, y) for x, y in zip(alone.parameters(), nets[0].parameters()))
    assert next(alone.parameters()).data_ptr() != next(nets[0].parameters()).data_ptr()  # a new network
    with pytest.raises(PolicyError, match="architectures"):
        average_networks([nets[0], End2RaceNet(variant_config("lstm"))])
    with pytest.raises(PolicyError, match="at least one"):
        average_networks([])


def test_interpolate_networks_is_a_straight_line_in_weight_space():
    torch.manual_seed(0)
    a, b = End2RaceNet(), End2RaceNet()
    for w, want in ((0.0, a), (1.0, b)):
        got = interpolate_networks(a, b, w)
        assert all(torch.equal(x, y) for x, y in zip(got.parameters(), want.parameters()))
    mid = interpolate_networks(a, b, 0.25)
    for x, pa, pb in zip(mid.parameters(), a.parameters(), b.parameters()):
        torch.testing.assert_close(x, 0.75 * pa + 0.25 * pb)
    assert mid is not a and next(a.parameters()).data_ptr() != next(mid.parameters()).data_ptr()  # a new network
    assert not torch.equal(next(a.parameters()), next(mid.parameters()))
    with pytest.raises(PolicyError, match="architectures"):
        interpolate_networks(a, End2RaceNet(variant_config("lstm")), 0.5)
    for bad in (-0.5, 2.0, math.nan, True):
        with pytest.raises(PolicyError, match="weight"):
            interpolate_networks(a, b, bad)
