"""Behaviour cloning on a tiny real dataset: Pure Pursuit on 1 s procedural scenarios."""
from __future__ import annotations

import csv
import json
import math
import re
import shutil

import numpy as np
import pytest
import torch

from f1tenth_h2h.errors import TrainingError
from f1tenth_h2h.policies.checkpoint import load_policy
from f1tenth_h2h.policies.network import End2RaceNet, variant_config
from f1tenth_h2h.training import DemonstrationDataset
from f1tenth_h2h.training import bc
from f1tenth_h2h.training.bc import BCConfig, evaluate_bc_loss, masked_bc_loss, train_bc

SMALL = {"hidden": 16, "head_hidden": 16}  # a fast GRU for the mechanics tests
pytestmark = pytest.mark.usefixtures("one_torch_thread")  # dataset_dir: tests/conftest.py


def _cfg(**kw) -> BCConfig:
    return BCConfig(**{"network": SMALL, "epochs": 2, "lr": 3e-3, "batch_size": 2, "val_fraction": 0.3,
                       "device": "cpu", **kw})


def _curve(path) -> list[dict[str, float]]:
    with open(path) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _weights(path) -> dict[str, torch.Tensor]:
    return load_policy(path)[0].state_dict()


def test_masked_loss_known_answer():
    """Steer errors 1, 2, 3 and speed errors 10, 20, 30 on the real steps: 14/3 + 0.05·1400/3 = 28."""
    target = torch.tensor([[[1.0, 10.0], [2.0, 20.0], [0.0, 0.0]], [[3.0, 30.0], [0.0, 0.0], [0.0, 0.0]]])
    mask = torch.tensor([[True, True, False], [True, False, False]])
    pred = torch.where(mask[..., None], torch.zeros(2, 3, 2), torch.full((2, 3, 2), 1e6))  # padding is way off
    loss, steer, speed = masked_bc_loss(pred, target, mask, speed_weight=0.05)
    assert steer.item() == pytest.approx(14 / 3) and speed.item() == pytest.approx(1400 / 3)
    assert loss.item() == pytest.approx(28.0)
    assert masked_bc_loss(pred, target, mask, speed_weight=0.0)[0].item() == pytest.approx(14 / 3)
    weights = mask * torch.tensor([[1.0, 2.0, 1.0], [1.0, 1.0, 1.0]])  # step 2 counts twice: (1 + 8 + 9) / 4
    assert masked_bc_loss(pred, target, weights, speed_weight=0.0)[0].item() == pytest.approx(18 / 4)


def test_toward_weight_weighs_steering_errors_toward_a_near_car():
    """Steer errors +1, −2, +3: the car is on the left of step 1 (error toward it), on the left of
    step 2 (away) and nowhere near step 3. With toward_weight 5: (5·1 + 4 + 9) / 3; the reported
    steer MSE stays (1 + 4 + 9) / 3, and without the side column the loss is the plain one."""
    target = torch.tensor([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]])
    pred = torch.tensor([[[1.0, 0.0], [-2.0, 0.0], [3.0, 0.0]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    loss, steer, _ = masked_bc_loss(pred, target, mask, speed_weight=0.0, toward_weight=5.0)
    assert loss.item() == pytest.approx(18 / 3) and steer.item() == pytest.approx(14 / 3)
    right = target * torch.tensor([1.0, 1.0, -1.0])  # the car on the right: step 2's error is toward it
    assert masked_bc_loss(pred, right, mask, 0.0, 5.0)[0].item() == pytest.approx((1 + 5 * 4 + 9) / 3)
    assert masked_bc_loss(pred, target[..., :2], mask, 0.0, 5.0)[0].item() == pytest.approx(14 / 3)


def test_toward_weight_trains_and_refuses_a_mixture_head(dataset_dir, tmp_path):
    res = train_bc(dataset_dir, tmp_path / "t", _cfg(epochs=1, toward_weight=4.0, near_distance=3.0),
                   progress=False)
    plain = train_bc(dataset_dir, tmp_path / "p", _cfg(epochs=1), progress=False)
    assert math.isfinite(res.final_train_loss) and res.final_train_loss != plain.final_train_loss
    with pytest.raises(TrainingError, match="toward_weight needs the paper's head"):
        BCConfig(toward_weight=4.0, network={"mixture": 3})
    with pytest.raises(TrainingError, match="toward_weight must be a positive finite number"):
        BCConfig(toward_weight=0.0)


@pytest.mark.parametrize("windows", [{}, {"chunk_steps": 20, "burn_in": 10}])
def test_mirror_trains_on_mirror_images_and_validates_on_the_data(dataset_dir, tmp_path, windows):
    res = train_bc(dataset_dir, tmp_path / "m", _cfg(epochs=1, mirror=0.5, toward_weight=4.0, **windows),
                   progress=False)
    plain = train_bc(dataset_dir, tmp_path / "p", _cfg(epochs=1, toward_weight=4.0, **windows), progress=False)
    assert math.isfinite(res.final_train_loss) and res.final_train_loss != plain.final_train_loss
    again = train_bc(dataset_dir, tmp_path / "m2", _cfg(epochs=1, mirror=0.5, toward_weight=4.0, **windows),
                     progress=False)
    assert again.final_train_loss == res.final_train_loss  # the draws are seeded
    far = train_bc(dataset_dir, tmp_path / "f", _cfg(epochs=1, mirror=0.5, mirror_distance=0.5, toward_weight=4.0,
                                                     **windows), progress=False)
    assert math.isfinite(far.final_train_loss)
    with pytest.raises(TrainingError, match="mirror_distance"):
        BCConfig(mirror=0.5, mirror_distance=-1.0)


def test_near_weight_trains_on_weighted_steps(dataset_dir, tmp_path):
    res = train_bc(dataset_dir, tmp_path / "w", _cfg(epochs=1, near_weight=5.0, near_distance=3.0), progress=False)
    plain = train_bc(dataset_dir, tmp_path / "p", _cfg(epochs=1), progress=False)
    assert math.isfinite(res.final_train_loss) and res.final_train_loss != plain.final_train_loss


def test_padding_does_not_change_the_evaluated_loss(dataset_dir):
    """Garbage after an episode's end (mask False) changes nothing: the net is causal and the loss masked."""
    torch.manual_seed(0)
    net = End2RaceNet(variant_config("gru", **SMALL))
    x, y, m = DemonstrationDataset(dataset_dir).as_padded_arrays()
    ref = evaluate_bc_loss(net, (x, y, m))
    pad = lambda a, v: np.concatenate([a, np.full((a.shape[0], 7, *a.shape[2:]), v, a.dtype)], axis=1)  # noqa: E731
    got = evaluate_bc_loss(net, (pad(x, 99.0), pad(y, -50.0), pad(m, False)))
    assert got["steps"] == ref["steps"] == 7 * 40
    assert got["loss"] == pytest.approx(ref["loss"], rel=1e-6) and math.isfinite(ref["loss"])
    assert ref["loss"] == pytest.approx(0.05 * ref["speed_mse"] + ref["steer_mse"])


def test_bc_fits_the_demonstrations_and_writes_its_files(dataset_dir, tmp_path):
    out = tmp_path / "run"
    cfg = BCConfig(epochs=4, lr=1e-3, batch_size=1, val_fraction=0.3, device="cpu", seed=1)  # the paper's GRU
    res = train_bc(dataset_dir, out, cfg, progress=False)
    curve = _curve(res.curve_path)
    assert [r["epoch"] for r in curve] == list(range(1, 5)) and list(curve[0]) == list(bc.CURVE_COLUMNS)
    assert res.final_train_loss < 0.2 * curve[0]["train_loss"], [r["train_loss"] for r in curve]
    assert res.epochs_run == res.epochs_done == 4
    best = min(curve, key=lambda r: r["val_loss"])
    assert (res.best_epoch, res.best_val_loss) == (best["epoch"], pytest.approx(best["val_loss"]))
    net, info = load_policy(res.policy_path, expect="gru")
    assert (info["stage"], info["epoch"], info["seed"]) == ("bc", best["epoch"], 1)
    assert info["val_loss"] == pytest.approx(best["val_loss"]) and info["bc_config"]["lr"] == 1e-3
    run = json.loads((out / "config.json").read_text())
    assert info["dataset"]["fingerprint"] == run["dataset"]["fingerprint"] == DemonstrationDataset(dataset_dir).index[
        "fingerprint"]
    assert (run["dataset"]["n_episodes"], run["dataset"]["n_kept"], len(run["dataset"]["val_scenarios"])) == (8, 7, 2)
    # the stored network is the best epoch's: its validation loss, recomputed, is the curve's
    x, y, m = DemonstrationDataset(dataset_dir).as_padded_arrays()
    val = np.array([f"t/{i}" in run["dataset"]["val_scenarios"] for i in range(7)])
    assert evaluate_bc_loss(net, (x[val], y[val], m[val]))["loss"] == pytest.approx(best["val_loss"], rel=1e-5)
    assert list((out / "tb").glob("events.out.tfevents.*"))
    state = torch.load(res.state_path, weights_only=True)
    assert state["epoch"] == 4 and len(state["curve"]) == 4


def test_resume_equals_an_uninterrupted_run(dataset_dir, tmp_path, monkeypatch):
    ref = train_bc(dataset_dir, tmp_path / "ref", _cfg(epochs=4), progress=False)

    # 2 epochs, then ask for 4: only 2 more run
    train_bc(dataset_dir, tmp_path / "a", _cfg(epochs=2), progress=False)
    res = train_bc(dataset_dir, tmp_path / "a", _cfg(epochs=4), progress=False)
    assert (res.epochs_run, res.epochs_done) == (2, 4)

    # Ctrl-C in epoch 4 with a save every 2 epochs: epoch 3 is lost and redone
    real, calls = bc._run_epoch, []

    def interrupted(*args, **kw):
        calls.append(1)
        if len(calls) == 7:  # train + val per epoch: the 7th call is epoch 4's training
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(bc, "_run_epoch", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train_bc(dataset_dir, tmp_path / "b", _cfg(epochs=4, checkpoint_every=2), progress=False)
    monkeypatch.setattr(bc, "_run_epoch", real)
    assert len(_curve(tmp_path / "b" / "curve.csv")) == 3
    assert torch.load(tmp_path / "b" / "last.pt", weights_only=True)["epoch"] == 2
    res_b = train_bc(dataset_dir, tmp_path / "b", _cfg(epochs=4, checkpoint_every=2), progress=False)
    assert res_b.epochs_run == 2

    drop = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    for run in ("a", "b"):
        assert drop(_curve(tmp_path / run / "curve.csv")) == drop(_curve(ref.curve_path))  # bit for bit on CPU
        got, want = _weights(tmp_path / run / "policy.ckpt"), _weights(ref.policy_path)
        assert all(torch.equal(got[k], want[k]) for k in want)
        last = torch.load(tmp_path / run / "last.pt", weights_only=True)["model"]
        ref_last = torch.load(ref.state_path, weights_only=True)["model"]
        assert all(torch.equal(last[k], ref_last[k]) for k in ref_last)

    # a finished run asked for no more epochs does nothing
    again = train_bc(dataset_dir, tmp_path / "a", _cfg(epochs=4), progress=False)
    assert again.epochs_run == 0 and again.best_epoch == ref.best_epoch


def test_resume_with_another_config_is_refused(dataset_dir, tmp_path):
    train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=1), progress=False)
    with pytest.raises(TrainingError, match=re.escape("lr: 0.003 there vs 0.01 now")):
        train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=2, lr=1e-2), progress=False)
    with pytest.raises(TrainingError, match="network config"):
        train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=2, network={"hidden": 8}), progress=False)
    with pytest.raises(TrainingError, match="dataset n_kept: 7 there vs 8 now"):
        train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=2, drop_collisions=False), progress=False)
    train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=2, checkpoint_every=3), progress=False)  # allowed changes


def test_a_run_of_an_older_version_resumes(dataset_dir, tmp_path):
    """A run folder written before a BCConfig or NetworkConfig field existed resumes: the field then
    meant its default."""
    train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=1), progress=False)

    def older(run: dict) -> None:
        del run["bc_config"]["burn_in"], run["bc_config"]["chunk_steps"]
        del run["network"]["mixture"], run["network"]["mixture_drive"]

    for path in (tmp_path / "r" / "config.json", tmp_path / "r" / "last.pt"):
        if path.suffix == ".json":
            doc = json.loads(path.read_text())
            older(doc)
            path.write_text(json.dumps(doc))
        else:
            state = torch.load(path, weights_only=True)
            run = json.loads(state["run"])
            older(run)
            state["run"] = json.dumps(run)
            torch.save(state, path)
    assert train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=2), progress=False).epochs_run == 1


@pytest.mark.parametrize("variant, net", [
    ("mlp", {"hidden": 16, "head_hidden": 16}),
    ("lstm", {"hidden": 16, "head_hidden": 16}),
    ("transformer", {"history": 4, "layers": 1, "ff": 16, "head_hidden": 16}),
])
def test_variants_train(dataset_dir, tmp_path, variant, net):
    res = train_bc(dataset_dir, tmp_path / variant, _cfg(variant=variant, network=net, epochs=1), progress=False)
    policy, _ = load_policy(res.policy_path, expect=variant_config(variant, **net))
    assert policy.config.core == variant and math.isfinite(res.final_val_loss)


def test_bad_input_is_a_clear_error(dataset_dir, tmp_path):
    for kw, msg in [({"epochs": 0}, "BCConfig.epochs must be a positive integer, got 0"),
                    ({"lr": -1.0}, "BCConfig.lr must be a positive finite number"),
                    ({"val_fraction": 1.0}, "BCConfig.val_fraction must be in [0, 1)"),
                    ({"variant": "gruu"}, "unknown End2Race variant 'gruu'"),
                    ({"network": {"hiden": 3}}, "unknown NetworkConfig fields ['hiden']"),
                    ({"network": {"core": "rnn"}}, "NetworkConfig.core must be one of"),
                    ({"device": "tpu"}, "BCConfig.device must be"),
                    ({"grad_clip": 0.0}, "BCConfig.grad_clip must be None or a positive number"),
                    ({"near_weight": 0.0}, "BCConfig.near_weight must be a positive finite number, got 0.0"),
                    ({"collided_tail": -1.0}, "BCConfig.collided_tail must be None or a number of seconds >= 0")]:
        with pytest.raises(TrainingError, match=re.escape(msg)):
            BCConfig(**kw)
    with pytest.raises(TrainingError, match=re.escape("has 180 beams per scan but the network expects 90")):
        train_bc(dataset_dir, tmp_path / "x", _cfg(network={"n_beams": 90}), progress=False)
    with pytest.raises(TrainingError, match="no index.json"):
        train_bc(tmp_path, tmp_path / "y", _cfg(), progress=False)
    crashed = shutil.copytree(dataset_dir, tmp_path / "crashed")  # every episode a collision: nothing to learn
    index = json.loads((crashed / "index.json").read_text())
    for e in index["episodes"]:
        e["outcome"] = "collision"
    (crashed / "index.json").write_text(json.dumps(index))
    with pytest.raises(TrainingError, match=re.escape("no episodes to train on (8 recorded")):
        train_bc(crashed, tmp_path / "z", _cfg(), progress=False)
    with pytest.raises(TrainingError, match="leave none for training"):
        bc.split_episodes(1, 0.5, 0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu(dataset_dir, tmp_path):
    net = {**SMALL, "mask_p": 0.0}  # the speed-mask draws come from another RNG on the GPU
    cpu = train_bc(dataset_dir, tmp_path / "cpu", _cfg(epochs=2, network=net), progress=False)
    gpu = train_bc(dataset_dir, tmp_path / "gpu", _cfg(epochs=2, network=net, device="cuda"), progress=False)
    assert gpu.final_train_loss == pytest.approx(cpu.final_train_loss, rel=1e-2)
    assert gpu.final_val_loss == pytest.approx(cpu.final_val_loss, rel=1e-2)


def test_cosine_learning_rate_known_values():
    from f1tenth_h2h.training.bc import epoch_lr

    cfg = BCConfig(epochs=3, lr=1e-3, lr_final=1e-4)
    assert [epoch_lr(cfg, e) for e in (1, 2, 3)] == pytest.approx([1e-3, 5.5e-4, 1e-4])
    assert epoch_lr(BCConfig(epochs=3, lr=2e-4), 3) == 2e-4  # no lr_final: constant (the paper's)
    with pytest.raises(TrainingError, match="lr_final"):
        BCConfig(lr_final=-1.0)


def test_a_weight_average_is_what_is_validated_saved_and_resumed(dataset_dir, tmp_path):
    plain = train_bc(dataset_dir, tmp_path / "plain", _cfg(epochs=3), progress=False)
    # a decay of ~0 averages over the last step only: the plain run, bit for bit
    nearly_none = train_bc(dataset_dir, tmp_path / "d0", _cfg(epochs=3, ema_decay=1e-12), progress=False)
    assert _curve(nearly_none.curve_path)[-1]["val_loss"] == _curve(plain.curve_path)[-1]["val_loss"]
    assert all(torch.equal(a, b) for a, b in zip(_weights(nearly_none.policy_path).values(),
                                                  _weights(plain.policy_path).values()))
    # a real average: the train losses (of the raw weights) are the plain run's, the validation is not
    ema = train_bc(dataset_dir, tmp_path / "ema", _cfg(epochs=3, ema_decay=0.9), progress=False)
    got, want = _curve(ema.curve_path), _curve(plain.curve_path)
    assert [r["train_loss"] for r in got] == [r["train_loss"] for r in want]
    assert [r["val_loss"] for r in got] != [r["val_loss"] for r in want]
    state = torch.load(ema.state_path, weights_only=True)
    assert any(not torch.equal(state["average"][k], state["model"][k]) for k in state["model"])
    if ema.best_epoch == 3:  # the policy is the average, not the raw weights
        assert all(torch.equal(v, state["average"][k]) for k, v in _weights(ema.policy_path).items())
    # resuming keeps the average: 1 epoch then 3 equals 3 at once
    train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=1, ema_decay=0.9), progress=False)
    resumed = train_bc(dataset_dir, tmp_path / "r", _cfg(epochs=3, ema_decay=0.9), progress=False)
    assert _curve(resumed.curve_path) == [{**r, "seconds": s["seconds"]} for r, s in
                                          zip(got, _curve(resumed.curve_path))]


@pytest.mark.parametrize("bad", [0.0, 1.0, 1.5, "0.9", True, 1])
def test_a_bad_ema_decay_is_named(bad):
    with pytest.raises(TrainingError, match="ema_decay"):
        BCConfig(ema_decay=bad)
