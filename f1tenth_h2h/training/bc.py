"""Behaviour cloning of the expert's demonstrations (SPEC §6 "BC", paper §III-D/§IV-A).

Whole episodes (8 s = 320 steps) go through `End2RaceNet` from the zero state; the loss
is ``speed_weight · MSE(speed) + MSE(steer)`` over the real steps only (padding after a
short episode is masked out); Adam. Episodes, not steps, are split into training and
validation sets (seeded), so the validation loss measures unseen scenarios.

An output folder holds one run::

    config.json   BCConfig, network config, dataset identity and split
    curve.csv     one row per finished epoch (rewritten atomically every epoch)
    last.pt       training state: model, optimizer, best weights, curve (every
                  ``checkpoint_every`` epochs, atomically; ``torch.load(weights_only=True)``)
    policy.ckpt   the best-validation network (`f1tenth_h2h.policies.checkpoint`)
    tb/           TensorBoard events, when tensorboard is installed

Rerunning `train_bc` on the same folder resumes after the last saved epoch. All
randomness of epoch ``e`` (shuffle order, speed-mask draws) is seeded from
``(seed, e)``, so no RNG state has to be carried over and a resumed CPU run equals an
uninterrupted one bit for bit.
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.errors import DatasetError, PolicyError, TrainingError
from f1tenth_h2h.policies.checkpoint import load_policy, save_policy
from f1tenth_h2h.policies.network import VARIANTS, End2RaceNet, NetworkConfig, lerp_parameters_, variant_config
from f1tenth_h2h.training.dataset import CombinedDataset, DemonstrationDataset
from f1tenth_h2h.training.mirror import check_mirrorable, mirror_beam_order, mirror_inputs, mirror_targets
from f1tenth_h2h.training.windows import episode_windows, gather_windows, window_forward
from f1tenth_h2h.training.runs import (RunFolder, config_differences, config_from_dict, resolve_device, with_defaults,
                                       write_curve)

STATE_FORMAT = "f1tenth_h2h.bc_state"
STATE_VERSION = 1
CURVE_COLUMNS = ("epoch", "train_loss", "val_loss", "train_steer_mse", "train_speed_mse",
                 "val_steer_mse", "val_speed_mse", "lr", "seconds")
RESUMABLE_CHANGES = ("epochs", "device", "checkpoint_every", "num_threads")
"""BCConfig fields a resumed run may change: they do not alter what an epoch computes."""


@dataclass(frozen=True)
class BCConfig:
    """Behaviour-cloning settings (defaults: the paper's, SPEC §6).

    Args:
        variant: network variant, a name in `VARIANTS` (``gru`` = the paper's).
        network: `NetworkConfig` field overrides on top of the variant, e.g. ``{"hidden": 64}``.
        epochs: passes over the training episodes (paper: 500).
        lr: Adam learning rate (paper: 1e-4), of the first epoch.
        lr_final: if set, the rate decays along a cosine from ``lr`` (first epoch) to this
            (last epoch); None = constant (the paper's). A high start with a decay learns
            in far fewer epochs than a constant rate, which is what CPU presets need.
        batch_size: whole episodes per optimiser step (windows, with ``chunk_steps``).
        chunk_steps: if set, train on windows of this many steps instead of whole episodes
            (truncated backpropagation through time, `f1tenth_h2h.training.windows`): about
            twice the samples/s of whole episodes on a CPU. Validation stays on whole episodes.
        burn_in: with ``chunk_steps``, steps run without gradients before each window to
            rebuild its recurrent state (at most ``chunk_steps``).
        val_fraction: share of the (kept) episodes held out for validation, split by a
            seeded shuffle; 0 = no validation set (the best epoch is then the lowest train loss).
        speed_weight: weight of the speed MSE against the steering MSE (paper: 0.05).
        grad_clip: max gradient norm, or None for no clipping.
        seed: network init, split, shuffle order and speed-mask draws.
        device: ``auto`` (CUDA if available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``.
        checkpoint_every: epochs between training-state saves (a crash loses at most this many).
        num_threads: torch CPU threads during training (None = torch's default).
        drop_collisions: train without the episodes that ended in a collision (the paper does).
        collided_tail: with ``drop_collisions``, keep collided episodes but leave their last
            ``collided_tail`` seconds out of the loss (None = drop them whole, the paper's).
            DAgger rounds hold the teacher's labels where the learner went wrong, and many
            of those episodes end in a collision the teacher could no longer avoid.
        near_weight, near_distance: loss weight of the steps where the cars' centres are
            within ``near_distance`` metres (1.0 = every step alike, the paper's). Passing is
            a small share of the steps but where a student crashes.
        toward_weight: on the steps within ``near_distance``, a steering error toward the other
            car weighs this much, one away from it 1 (1.0 = the symmetric MSE, the paper's).
            On its teacher's own states a quick BC student, level with the car, steers toward
            it by 0.023 rad on average (76 % of those steps; docs/results.md, seventh round):
            the pull back to the racing line leaks into the pass. An asymmetric loss moves the
            student's errors there to the side away from the car.
        init_from: an End2Race ``.ckpt`` of this architecture to start from instead of a
            fresh network (fine-tuning, e.g. after a DAgger round); None = fresh.
        ema_decay: if set, a running (Polyak) average of the weights, updated after every
            optimiser step with this decay (0.998: about the last 500 steps), is what is
            validated, chosen as the best epoch and saved as the policy. None = the weights
            as trained (the paper's). Three seeds of the quick BC span 6.6 points of Austin
            safety; an average over many steps damps that (docs/results.md, fifth round).
        mirror: the share of training sequences (windows, or whole episodes) drawn afresh
            each epoch to be trained on as their left-right mirror image (the scan reversed,
            the steering negated; `f1tenth_h2h.training.mirror`). 0 = never (the paper's).
            Austin turns mostly left, so the mirror shows the student right-handers as sharp
            as its left ones. Validation stays on the demonstrations as recorded.
        mirror_distance: with ``mirror``, only sequences in which the cars' centres stay
            farther apart than this (metres, burn-in included) can be mirrored, so that the
            passes keep the teacher's pass side (`side_bias`); None = any sequence. Mirroring
            passes too cost 12.8 points of Austin safety; from 3 m it cost 1.0 and completed
            every lap (docs/results.md, ninth round).
    """

    variant: str = "gru"
    network: dict = field(default_factory=dict)
    epochs: int = 500
    lr: float = 1e-4
    lr_final: float | None = None
    batch_size: int = 32
    val_fraction: float = 0.1
    speed_weight: float = 0.05
    grad_clip: float | None = 1.0
    seed: int = 0
    device: str = "auto"
    checkpoint_every: int = 1
    num_threads: int | None = None
    drop_collisions: bool = True
    collided_tail: float | None = None
    near_weight: float = 1.0
    near_distance: float = 1.5
    toward_weight: float = 1.0
    chunk_steps: int | None = None
    burn_in: int = 40
    init_from: str | None = None
    ema_decay: float | None = None
    mirror: float = 0.0
    mirror_distance: float | None = None

    def __post_init__(self) -> None:
        def positive_int(name: str) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise TrainingError(f"BCConfig.{name} must be a positive integer, got {v!r}")

        for name in ("epochs", "batch_size", "checkpoint_every"):
            positive_int(name)
        if self.num_threads is not None:
            positive_int("num_threads")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise TrainingError(f"BCConfig.seed must be an integer, got {self.seed!r}")
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and self.lr > 0):
            raise TrainingError(f"BCConfig.lr must be a positive finite number, got {self.lr!r}")
        if self.lr_final is not None and not (isinstance(self.lr_final, (int, float))
                                              and math.isfinite(self.lr_final) and self.lr_final > 0):
            raise TrainingError(f"BCConfig.lr_final must be None or a positive finite number, got {self.lr_final!r}")
        if not (isinstance(self.val_fraction, (int, float)) and 0.0 <= self.val_fraction < 1.0):
            raise TrainingError(f"BCConfig.val_fraction must be in [0, 1), got {self.val_fraction!r}")
        if not (isinstance(self.speed_weight, (int, float)) and math.isfinite(self.speed_weight)
                and self.speed_weight >= 0):
            raise TrainingError(f"BCConfig.speed_weight must be a finite number >= 0, got {self.speed_weight!r}")
        if self.grad_clip is not None and not (isinstance(self.grad_clip, (int, float))
                                               and math.isfinite(self.grad_clip) and self.grad_clip > 0):
            raise TrainingError(f"BCConfig.grad_clip must be None or a positive number, got {self.grad_clip!r}")
        if self.collided_tail is not None and not (
                isinstance(self.collided_tail, (int, float)) and not isinstance(self.collided_tail, bool)
                and math.isfinite(self.collided_tail) and self.collided_tail >= 0):
            raise TrainingError(f"BCConfig.collided_tail must be None or a number of seconds >= 0, "
                                f"got {self.collided_tail!r}")
        if self.ema_decay is not None and not (isinstance(self.ema_decay, float) and 0.0 < self.ema_decay < 1.0):
            raise TrainingError(f"BCConfig.ema_decay must be None or a float in (0, 1), got {self.ema_decay!r}")
        if isinstance(self.mirror, bool) or not (isinstance(self.mirror, (int, float))
                                                 and 0.0 <= self.mirror <= 1.0):
            raise TrainingError(f"BCConfig.mirror must be a share in [0, 1], got {self.mirror!r}")
        if self.mirror_distance is not None and (
                isinstance(self.mirror_distance, bool) or not isinstance(self.mirror_distance, (int, float))
                or not math.isfinite(self.mirror_distance) or self.mirror_distance <= 0):
            raise TrainingError(f"BCConfig.mirror_distance must be None or a positive number of metres, "
                                f"got {self.mirror_distance!r}")
        if self.chunk_steps is not None:
            positive_int("chunk_steps")
        longest = self.chunk_steps if self.chunk_steps is not None else self.burn_in
        if isinstance(self.burn_in, bool) or not isinstance(self.burn_in, int) or not 0 <= self.burn_in <= longest:
            raise TrainingError(f"BCConfig.burn_in must be an integer in [0, chunk_steps], got {self.burn_in!r}")
        if self.toward_weight != 1.0 and isinstance(self.network, dict) and self.network.get("mixture"):
            raise TrainingError("BCConfig.toward_weight needs the paper's head; a mixture head is trained by "
                                "its likelihood")
        for name in ("near_weight", "near_distance", "toward_weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise TrainingError(f"BCConfig.{name} must be a positive finite number, got {v!r}")
        if self.variant not in VARIANTS:
            raise TrainingError(f"BCConfig.variant: unknown End2Race variant {self.variant!r}; "
                                f"known: {', '.join(VARIANTS)}")
        if not isinstance(self.network, dict):
            raise TrainingError(f"BCConfig.network must be a dict of NetworkConfig overrides, got {self.network!r}")
        self.network_config()  # raises on unknown or invalid overrides
        if not (self.device in ("auto", "cpu", "cuda") or str(self.device).startswith("cuda:")):
            raise TrainingError(f"BCConfig.device must be 'auto', 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")

    def network_config(self) -> NetworkConfig:
        """The architecture to train: the variant with the ``network`` overrides applied."""
        unknown = sorted(set(self.network) - set(NetworkConfig.__dataclass_fields__))
        if unknown:
            raise TrainingError(f"BCConfig.network: unknown NetworkConfig fields {unknown}")
        try:
            return variant_config(self.variant, **self.network)
        except PolicyError as err:
            raise TrainingError(f"BCConfig.network: {err}") from err

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "BCConfig":
        return config_from_dict(cls, d)


@dataclass
class BCResult:
    """What `train_bc` did: files written, epochs run now, the best epoch and the last losses."""

    out_dir: Path
    policy_path: Path
    curve_path: Path
    state_path: Path
    epochs_run: int
    epochs_done: int
    best_epoch: int
    best_val_loss: float
    final_train_loss: float
    final_val_loss: float
    seconds: float


# ------------------------------------------------------------------ loss
def masked_bc_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                   speed_weight: float = 0.05,
                   toward_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(loss, steer_mse, speed_mse)`` over the steps where ``mask`` is True.

    Args:
        pred: ``(E, T, 2)`` = (steer [rad], speed [m/s]).
        target: ``(E, T, 2)`` likewise, or ``(E, T, 3)`` with the side of a near other car
            (+1 left, −1 right, 0 none) in the last column.
        mask: ``(E, T)`` bool, True on real steps; padded steps do not count at all. Float
            weights work too: the losses are then weighted means.
        speed_weight: loss = ``speed_weight · speed_mse + steer_mse``.
        toward_weight: with the side column, a steering error toward the near car counts this
            many times in the loss (`BCConfig.toward_weight`); ``steer_mse`` stays unweighted.
    """
    m = mask.to(pred.dtype)
    n = m.sum().clamp(min=1.0)
    err = pred - target[..., :2]
    se = err.square() * m[..., None]
    steer_mse, speed_mse = se[..., 0].sum() / n, se[..., 1].sum() / n
    steer_loss = steer_mse
    if toward_weight != 1.0 and target.shape[-1] == 3:
        toward = (err[..., 0] * target[..., 2] > 0).to(pred.dtype)
        steer_loss = (se[..., 0] * (1.0 + (toward_weight - 1.0) * toward)).sum() / n
    return speed_weight * speed_mse + steer_loss, steer_mse, speed_mse


def mixture_loss(logits: torch.Tensor, means: torch.Tensor, log_std: torch.Tensor, target: torch.Tensor,
                 mask: torch.Tensor) -> torch.Tensor:
    """Masked mean negative log-likelihood of ``target (E, T, 2)`` under a `MixtureHead`, with the
    components competing on the steering only.

    The steering's likelihood is the mixture's; each component's speed Gaussian then counts
    as much as that component owns the step (its posterior given the steering, held fixed).
    Each std sets its own scale, so steer (rad) and speed (m/s) need no weight against each
    other. Measured on the quick demonstrations: with a joint mixture over both, one broad
    component took all the weight (the speed, alike in every mode, decided who owned each
    step); with a squared-error speed term beside the likelihood, the speed was still 0.7 m/s
    off after 15 epochs (its gradient is tiny against the likelihood's).
    """
    half_log_2pi = 0.5 * math.log(2.0 * math.pi)
    z = (target.unsqueeze(-2) - means) * torch.exp(-log_std)
    nll_parts = 0.5 * z.square() + log_std + half_log_2pi  # (E, T, K, 2)
    joint = torch.log_softmax(logits, dim=-1) - nll_parts[..., 0]
    owner = torch.softmax(joint, dim=-1).detach()
    loss = -torch.logsumexp(joint, dim=-1) + (owner * nll_parts[..., 1]).sum(dim=-1)
    m = mask.to(loss.dtype)
    return (loss * m).sum() / m.sum().clamp(min=1.0)


def network_bc_loss(net: End2RaceNet, features: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
                    speed_weight: float = 0.05,
                    toward_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(loss, steer_mse, speed_mse)`` of ``net``'s head on the core's ``features``.

    The paper's head is trained by `masked_bc_loss`; a mixture head by `mixture_loss`, its
    MSEs (of the action it drives, the most probable mode) then only reported. An epoch's
    curve row and the best-epoch choice use those MSEs for every head, so curves compare.
    """
    if not net.config.mixture:
        return masked_bc_loss(net.head(features), target, mask, speed_weight, toward_weight)
    head = net.head[2]
    logits, means, log_std = head.parameters_of(net.head[:2](features))
    loss = mixture_loss(logits, means, log_std, target[..., :2], mask)
    with torch.no_grad():
        _, steer_mse, speed_mse = masked_bc_loss(head.action_of(logits, means), target[..., :2], mask, speed_weight)
    return loss, steer_mse, speed_mse


def _as_arrays(data: Any, drop_collisions: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(data, tuple) and len(data) == 3:
        return tuple(np.asarray(a) for a in data)  # type: ignore[return-value]
    ds = data if isinstance(data, DemonstrationDataset) else DemonstrationDataset(data)
    return ds.as_padded_arrays(drop_collisions=drop_collisions)


def _batches(n: int, batch_size: int, order: np.ndarray | None = None):
    order = np.arange(n) if order is None else order
    for lo in range(0, n, batch_size):
        yield order[lo:lo + batch_size]


def _to_device(arrays: tuple[torch.Tensor, ...], idx: np.ndarray, device: torch.device):
    """One batch on ``device``, cut to its longest episode (shorter batches run fewer GRU steps)."""
    x, y, m = (a[torch.from_numpy(idx)] for a in arrays)
    t = int((m > 0).sum(dim=1).max())  # the mask may hold loss weights
    return tuple(a[:, :t].to(device) for a in (x, y, m))


@torch.no_grad()
def evaluate_bc_loss(net: End2RaceNet, data: Any, speed_weight: float = 0.05, batch_size: int = 64,
                     device: str | torch.device | None = None) -> dict[str, float]:
    """Masked BC loss of ``net`` (eval mode: no speed masking) on a dataset, its path, or arrays.

    Args:
        net: the network; left in the mode it was in.
        data: a `DemonstrationDataset`, its folder, or ``(inputs, targets, mask)`` as from
            `DemonstrationDataset.as_padded_arrays` (collided episodes dropped).
        speed_weight: as in `masked_bc_loss`.
        batch_size: episodes per forward pass.
        device: where to run (default: the network's device).

    Returns ``{"loss", "steer_mse", "speed_mse", "steps"}``, means over all real steps.
    """
    inputs, targets, mask = _as_arrays(data)
    arrays = tuple(torch.from_numpy(np.ascontiguousarray(a)) for a in (inputs, targets, mask))
    device = torch.device(device) if device is not None else next(net.parameters()).device
    was_training = net.training
    net.eval()
    try:
        sums = _run_epoch(net, arrays, np.arange(len(inputs)), batch_size, device, speed_weight)
    finally:
        net.train(was_training)
    return {**sums, "steps": int(mask.sum())}


class _Mirror:
    """Which sequences of an epoch's batches train as their mirror image (`BCConfig.mirror`).

    The draws come from the epoch's own generator, so a resumed epoch draws the same. With
    ``near`` (``(E, T + 1)`` running counts of the steps with the other car near, see
    `BCConfig.mirror_distance`), a sequence touching such a step is never mirrored.
    """

    def __init__(self, share: float, seed: int, epoch: int, order: torch.Tensor,
                 near: np.ndarray | None = None) -> None:
        self.share, self.rng, self.order, self.near = share, np.random.default_rng([seed, epoch, 1]), order, near

    def draw(self, rows: np.ndarray, first: np.ndarray | int, last: np.ndarray | int) -> torch.Tensor:
        """Mirror flags of the sequences ``rows``, steps ``first`` to ``last`` (exclusive)."""
        flip = self.rng.random(len(rows)) < self.share
        if self.near is not None:
            first, last = np.clip(first, 0, self.near.shape[1] - 1), np.clip(last, 0, self.near.shape[1] - 1)
            flip &= self.near[rows, last] == self.near[rows, first]
        return torch.from_numpy(flip).to(self.order.device)


@dataclass(frozen=True)
class _Mirroring:
    """A run's `BCConfig.mirror` settings (`build` gives None when it is off); `epoch` gives that
    epoch's `_Mirror`."""

    share: float
    seed: int
    order: torch.Tensor
    near: np.ndarray | None

    @classmethod
    def build(cls, config: BCConfig, ds: Any, n_beams: int, device: torch.device) -> "_Mirroring | None":
        if config.mirror <= 0:
            return None
        check_mirrorable(ds.config.get("sim_config", {}))
        near = None
        if config.mirror_distance is not None:
            steps = ds.near_opponent_weights(config.mirror_distance, 2.0, config.drop_collisions,
                                             config.collided_tail) > 1.0
            near = np.concatenate([np.zeros((len(steps), 1), np.int64), np.cumsum(steps, axis=1)], axis=1)
        return cls(config.mirror, config.seed, torch.from_numpy(mirror_beam_order(n_beams)).to(device), near)

    def epoch(self, epoch: int) -> _Mirror:
        return _Mirror(self.share, self.seed, epoch, self.order, self.near)


def _run_epoch(net: End2RaceNet, arrays: tuple[torch.Tensor, ...], order: np.ndarray, batch_size: int,
               device: torch.device, speed_weight: float, optimizer: torch.optim.Optimizer | None = None,
               grad_clip: float | None = None, after_step: Any = None, toward_weight: float = 1.0,
               mirror: _Mirror | None = None) -> dict[str, float]:
    """One pass over the whole episodes ``order``; trains when ``optimizer`` is given.

    Returns step-weighted mean losses over the pass (for training: as the weights moved).
    """
    def batches():
        for idx in _batches(len(order), batch_size, order):
            x, y, m = _to_device(arrays, idx, device)
            if mirror is not None:
                flip = mirror.draw(idx, 0, arrays[2].shape[1])
                x, y = mirror_inputs(x, flip, mirror.order), mirror_targets(y, flip)
            yield (lambda: net.features(x)[0]), y, m

    return _run_batches(net, batches(), speed_weight, optimizer, grad_clip, after_step, toward_weight)


def _run_window_epoch(net: End2RaceNet, arrays: tuple[torch.Tensor, ...], rows: np.ndarray, config: BCConfig,
                      device: torch.device, optimizer: torch.optim.Optimizer, epoch: int,
                      after_step: Any = None, mirror: _Mirror | None = None) -> dict[str, float]:
    """One training pass over the windows of the episodes ``rows`` (`f1tenth_h2h.training.windows`)."""
    lengths = (arrays[2] > 0).sum(dim=1).numpy()
    win_rows, starts = episode_windows(lengths, rows, config.chunk_steps, _epoch_seed(config.seed, epoch))

    def batches():
        for lo in range(0, len(win_rows), config.batch_size):
            burn, x, y, m, at_start = gather_windows(arrays, win_rows[lo:lo + config.batch_size],
                                                     starts[lo:lo + config.batch_size], config.chunk_steps,
                                                     config.burn_in, device)
            if mirror is not None:
                first = starts[lo:lo + config.batch_size]
                flip = mirror.draw(win_rows[lo:lo + config.batch_size], first - config.burn_in,
                                   first + config.chunk_steps)
                burn, x = mirror_inputs(burn, flip, mirror.order), mirror_inputs(x, flip, mirror.order)
                y = mirror_targets(y, flip)
            yield (lambda: window_forward(net, burn, x, at_start)), y, m

    return _run_batches(net, batches(), config.speed_weight, optimizer, config.grad_clip, after_step,
                        config.toward_weight)


def _run_batches(net: End2RaceNet, batches, speed_weight: float, optimizer: torch.optim.Optimizer | None,
                 grad_clip: float | None, after_step: Any = None, toward_weight: float = 1.0) -> dict[str, float]:
    """The loss (and, with ``optimizer``, a step) of each ``(predict, targets, mask)`` batch, ``predict``
    giving the core's features; the pass's step-weighted mean losses."""
    steer_sum = speed_sum = steps = 0.0
    for predict, y, m in batches:
        with torch.set_grad_enabled(optimizer is not None):
            loss, steer, speed = network_bc_loss(net, predict(), y, m, speed_weight, toward_weight)
        if optimizer is not None:
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
            optimizer.step()
            if after_step is not None:
                after_step()
        n = float(m.sum())
        steer_sum += float(steer.detach()) * n
        speed_sum += float(speed.detach()) * n
        steps += n
    if steps == 0:
        return {"loss": math.nan, "steer_mse": math.nan, "speed_mse": math.nan}
    steer_mse, speed_mse = steer_sum / steps, speed_sum / steps
    return {"loss": speed_weight * speed_mse + steer_mse, "steer_mse": steer_mse, "speed_mse": speed_mse}


# ------------------------------------------------------------------ training
def _epoch_seed(seed: int, epoch: int) -> int:
    return int(np.random.SeedSequence([seed, epoch]).generate_state(1, dtype=np.uint64)[0] >> 1)


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Training and validation episode rows: a seeded shuffle, ``round(val_fraction·n)`` (≥ 1 if > 0) held out."""
    n_val = 0 if val_fraction == 0 else max(1, round(val_fraction * n))
    if n - n_val < 1:
        raise TrainingError(f"{n} episodes leave none for training with val_fraction={val_fraction}")
    perm = np.random.default_rng([seed, 0x5B1]).permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def _dataset_identity(ds: DemonstrationDataset, kept: list[int], val_rows: np.ndarray) -> dict[str, Any]:
    ids = [e["scenario_id"] for e in ds.outcomes()]
    return {"path": str(ds.path.resolve()), "fingerprint": ds.index.get("fingerprint"),
            "scenario_set": ds.config.get("scenario_set"), "expert": ds.config.get("expert"),
            "complete": ds.complete, "n_episodes": len(ds), "n_kept": len(kept),
            "val_scenarios": [ids[kept[i]] for i in val_rows]}


def _run_doc(config: BCConfig, dataset: dict[str, Any]) -> dict[str, Any]:
    from f1tenth_h2h import __version__

    return {"bc_config": config.to_dict(), "network": config.network_config().to_dict(), "dataset": dataset,
            "package_version": __version__, "torch_version": str(torch.__version__)}


def _same_bc_run(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What makes a stored BC run another one: its config, network or dataset (`RunFolder.differences`)."""
    stored = with_defaults(BCConfig().to_dict(), old.get("bc_config"))
    diff = config_differences(stored, new["bc_config"], RESUMABLE_CHANGES)
    if with_defaults(NetworkConfig().to_dict(), old.get("network")) != new["network"]:
        diff.append("network config")
    old_ds, new_ds = old.get("dataset", {}), new["dataset"]
    for k in ("fingerprint", "n_episodes", "n_kept", "val_scenarios"):
        if old_ds.get(k) != new_ds[k]:
            shown = "differs" if k == "val_scenarios" else f"{old_ds.get(k)!r} there vs {new_ds[k]!r} now"
            diff.append(f"dataset {k}: {shown}")
    return diff


def _run_folder(out: Path, run: dict[str, Any]) -> RunFolder:
    return RunFolder(out, run, "config.json", what="a BC run with another config",
                     advice="use a new out_dir or delete the old one", differences=_same_bc_run)


def _save_state(path: Path, doc: dict[str, Any]) -> None:
    buffer = io.BytesIO()
    torch.save(doc, buffer)
    atomic_write(path, lambda f: f.write(buffer.getvalue()))


def _load_state(path: Path, device: torch.device) -> dict[str, Any]:
    try:
        doc = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:
        raise TrainingError(f"{path}: unreadable BC training state ({type(err).__name__}: {err}); "
                            "delete it to start over") from err
    if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT or doc.get("version") != STATE_VERSION:
        raise TrainingError(f"{path} is not a BC training state ({STATE_FORMAT} v{STATE_VERSION})")
    return doc


def _tensorboard(path: Path, purge_step: int):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(str(path), purge_step=purge_step)


def epoch_lr(config: BCConfig, epoch: int) -> float:
    """The learning rate of ``epoch`` (1-based): constant, or the cosine from ``lr`` to ``lr_final``."""
    if config.lr_final is None or config.epochs == 1:
        return float(config.lr)
    t = (epoch - 1) / (config.epochs - 1)
    return float(config.lr_final + 0.5 * (config.lr - config.lr_final) * (1.0 + math.cos(math.pi * t)))


def train_bc(dataset: DemonstrationDataset | str | os.PathLike, out_dir: str | os.PathLike,
             config: BCConfig | None = None, progress: bool = True) -> BCResult:
    """Train an End2Race network on demonstrations by behaviour cloning; resumable.

    Args:
        dataset: a `DemonstrationDataset` or its folder; collided episodes are dropped
            unless ``config.drop_collisions`` is False.
        out_dir: run folder (see the module docstring). If it holds a run, training
            continues after its last saved epoch; a run of another config or dataset
            raises `TrainingError` (raising ``epochs`` to train longer is allowed).
        config: the settings (default `BCConfig()`, the paper's).
        progress: show a tqdm bar over epochs with the train/val loss.
    """
    t_start = time.perf_counter()
    config = config or BCConfig()
    if not isinstance(config, BCConfig):
        raise TrainingError(f"config must be a BCConfig, got {type(config).__name__}")
    ds = _open_dataset(dataset)
    kept = _kept_episodes(ds, config)
    train_rows, val_rows = split_episodes(len(kept), config.val_fraction, config.seed)
    folder = _run_folder(Path(out_dir), _run_doc(config, _dataset_identity(ds, kept, val_rows)))
    device = torch.device(resolve_device(config.device, "BCConfig"))
    with _torch_threads(config.num_threads):
        run = _open_run(folder, config, device)
        inputs, targets, mask = ds.as_padded_arrays(config.drop_collisions, config.collided_tail)
        if config.near_weight != 1.0:  # the mask becomes per-step loss weights
            mask = mask * ds.near_opponent_weights(config.near_distance, config.near_weight,
                                                   config.drop_collisions, config.collided_tail)
        if config.toward_weight != 1.0:  # the side of a near other car rides along as a third target
            sides = ds.near_opponent_sides(config.near_distance, config.drop_collisions, config.collided_tail)
            targets = np.concatenate([targets, sides[..., None]], axis=-1)
        arrays = tuple(torch.from_numpy(a) for a in (inputs, targets, mask))
        mirroring = _Mirroring.build(config, ds, run.net.config.n_beams, device)
        saved_epoch = _train_epochs(run, folder, config, arrays, train_rows, val_rows, device, progress, mirroring)
        if not folder.file("policy.ckpt").exists() and run.best["weights"] is not None:
            # e.g. epochs not raised on a finished run
            _checkpoint(folder.path, run, saved_epoch, folder.identity, config)
    last = run.curve[-1] if run.curve else {"train_loss": math.nan, "val_loss": math.nan}
    return BCResult(out_dir=folder.path, policy_path=folder.file("policy.ckpt"), curve_path=folder.file("curve.csv"),
                    state_path=folder.file("last.pt"), epochs_run=max(0, config.epochs - run.start),
                    epochs_done=len(run.curve), best_epoch=run.best["epoch"], best_val_loss=run.best["loss"],
                    final_train_loss=last["train_loss"], final_val_loss=last["val_loss"],
                    seconds=time.perf_counter() - t_start)


def _open_dataset(dataset: Any) -> DemonstrationDataset | CombinedDataset:
    """The dataset to train on: as given, several folders combined, or one folder opened."""
    try:
        if isinstance(dataset, (DemonstrationDataset, CombinedDataset)):
            return dataset
        if isinstance(dataset, (list, tuple)):
            return CombinedDataset(dataset)
        return DemonstrationDataset(dataset)
    except DatasetError as err:
        raise TrainingError(f"cannot train BC: {err}") from err


def _kept_episodes(ds: DemonstrationDataset | CombinedDataset, config: BCConfig) -> list[int]:
    """The episodes training uses, once the dataset's scans are known to fit the network."""
    net_cfg = config.network_config()
    if int(ds.config["n_beams"]) != net_cfg.n_beams:
        raise TrainingError(f"{ds.path} has {ds.config['n_beams']} beams per scan but the network expects "
                            f"{net_cfg.n_beams}; collect with beam_stride={1440 // net_cfg.n_beams} "
                            f"or set BCConfig.network={{'n_beams': {ds.config['n_beams']}}}")
    kept = ds.kept(config.drop_collisions, config.collided_tail)
    if not kept:
        raise TrainingError(f"{ds.path}: no episodes to train on ({len(ds)} recorded, "
                            f"none kept with drop_collisions={config.drop_collisions})")
    return kept


@contextlib.contextmanager
def _torch_threads(n: int | None):
    """Run with ``n`` torch CPU threads (None = as they are), and put the old count back after."""
    old_threads = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old_threads)


@dataclass
class _Run:
    """Where training stands: the network, its optimizer, the curve, the best epoch so far."""

    net: End2RaceNet
    optimizer: torch.optim.Optimizer
    curve: list[dict[str, float]]
    best: dict[str, Any]
    start: int  # epochs done before this call
    average: End2RaceNet | None = None  # the running average of the weights (BCConfig.ema_decay)

    def policy_net(self) -> End2RaceNet:
        """The weights that are validated and saved: the average if one is kept."""
        return self.average if self.average is not None else self.net

    def update_average(self, decay: float) -> None:
        lerp_parameters_(self.average, self.net, 1.0 - decay)


def _open_run(folder: RunFolder, config: BCConfig, device: torch.device) -> _Run:
    """Check the folder holds this run (or none), record its identity, and build or restore the training."""
    state_path = folder.file("last.pt")
    state = None
    if state_path.exists():
        state = _load_state(state_path, device)
        folder.check_resume(json.loads(state["run"]))
    else:  # started, but no epoch saved yet
        folder.check_resume(folder.stored_identity())
    folder.write_identity()

    net_cfg = config.network_config()
    torch.manual_seed(config.seed)
    net = End2RaceNet(net_cfg).to(device)
    if config.init_from is not None and state is None:
        start_net, _ = load_policy(config.init_from, expect=net_cfg)
        net.load_state_dict(start_net.state_dict())
    optimizer = torch.optim.Adam(net.parameters(), lr=config.lr)
    average = copy.deepcopy(net).eval().requires_grad_(False) if config.ema_decay is not None else None
    if state is None:
        return _Run(net, optimizer, [], {"epoch": 0, "loss": math.inf, "weights": None}, 0, average)
    net.load_state_dict(state["model"])
    if average is not None:
        if not state.get("average"):
            raise TrainingError(f"{state_path} holds no weight average, but ema_decay is set")
        average.load_state_dict(state["average"])
    optimizer.load_state_dict(state["optimizer"])
    curve = [dict(zip(CURVE_COLUMNS, row)) for row in state["curve"]]
    best = {"epoch": int(state["best_epoch"]), "loss": float(state["best_loss"]),
            "weights": state["best_model"] or None}
    write_curve(folder.file("curve.csv"), CURVE_COLUMNS, curve)  # drop rows of epochs lost since the last save
    return _Run(net, optimizer, curve, best, int(state["epoch"]), average)


def _train_epochs(run: _Run, folder: RunFolder, config: BCConfig, arrays: tuple[torch.Tensor, ...],
                  train_rows: np.ndarray, val_rows: np.ndarray, device: torch.device, progress: bool,
                  mirroring: _Mirroring | None = None) -> int:
    """The epochs after ``run.start``, each logged and, every ``checkpoint_every``, saved; returns the last saved."""
    from tqdm.auto import tqdm

    writer = _tensorboard(folder.file("tb"), purge_step=run.start + 1)
    bar = tqdm(total=config.epochs, initial=min(run.start, config.epochs), desc="BC", unit="epoch",
               disable=not progress)
    saved_epoch = run.start
    try:
        for epoch in range(run.start + 1, config.epochs + 1):
            row = _train_epoch(run, config, arrays, train_rows, val_rows, device, epoch, mirroring)
            write_curve(folder.file("curve.csv"), CURVE_COLUMNS, run.curve)
            if writer is not None:
                for k in CURVE_COLUMNS[1:]:
                    writer.add_scalar(f"bc/{k}", row[k], epoch)
                writer.flush()
            bar.update(1)
            bar.set_postfix(train=f"{row['train_loss']:.4g}", val=f"{row['val_loss']:.4g}", best=run.best["epoch"])
            if epoch % config.checkpoint_every == 0 or epoch == config.epochs:
                _checkpoint(folder.path, run, epoch, folder.identity, config)
                saved_epoch = epoch
    finally:
        bar.close()
        if writer is not None:
            writer.close()
    return saved_epoch


def _train_epoch(run: _Run, config: BCConfig, arrays: tuple[torch.Tensor, ...], train_rows: np.ndarray,
                 val_rows: np.ndarray, device: torch.device, epoch: int,
                 mirroring: _Mirroring | None = None) -> dict[str, float]:
    """One epoch: train on a seeded shuffle, validate, append the curve row, keep the best weights."""
    t0 = time.perf_counter()
    torch.manual_seed(_epoch_seed(config.seed, epoch))
    order = train_rows[np.random.default_rng([config.seed, epoch]).permutation(len(train_rows))]
    for group in run.optimizer.param_groups:
        group["lr"] = epoch_lr(config, epoch)
    run.net.train()
    after_step = (lambda: run.update_average(config.ema_decay)) if run.average is not None else None
    mirror = mirroring.epoch(epoch) if mirroring is not None else None
    if config.chunk_steps:
        tr = _run_window_epoch(run.net, arrays, order, config, device, run.optimizer, epoch, after_step, mirror)
    else:
        tr = _run_epoch(run.net, arrays, order, config.batch_size, device, config.speed_weight,
                        run.optimizer, config.grad_clip, after_step, config.toward_weight, mirror)
    run.net.eval()
    va = _run_epoch(run.policy_net(), arrays, val_rows, config.batch_size, device, config.speed_weight)
    row = {"epoch": epoch, "train_loss": tr["loss"], "val_loss": va["loss"],
           "train_steer_mse": tr["steer_mse"], "train_speed_mse": tr["speed_mse"],
           "val_steer_mse": va["steer_mse"], "val_speed_mse": va["speed_mse"],
           "lr": epoch_lr(config, epoch), "seconds": time.perf_counter() - t0}
    run.curve.append(row)
    score = va["loss"] if len(val_rows) else tr["loss"]
    if score < run.best["loss"]:
        run.best = {"epoch": epoch, "loss": score,
                    "weights": {k: v.detach().cpu().clone() for k, v in run.policy_net().state_dict().items()}}
    return row


def _checkpoint(out: Path, training: _Run, epoch: int, run: dict[str, Any], config: BCConfig) -> None:
    """Write policy.ckpt (best weights so far), then last.pt: both describe the same epoch."""
    net, optimizer, curve, best = training.net, training.optimizer, training.curve, training.best
    if best["weights"] is not None:
        best_net = End2RaceNet(net.config)
        best_net.load_state_dict(best["weights"])
        best_row = next(r for r in curve if r["epoch"] == best["epoch"])
        save_policy(out / "policy.ckpt", best_net, info={
            "stage": "bc", "epoch": best["epoch"], "val_loss": best_row["val_loss"],
            "train_loss": best_row["train_loss"], "epochs_trained": epoch, "seed": config.seed,
            "bc_config": run["bc_config"], "dataset": {k: v for k, v in run["dataset"].items() if k != "val_scenarios"},
            "package_version": run["package_version"], "torch_version": run["torch_version"],
        })
    _save_state(out / "last.pt", {
        "format": STATE_FORMAT, "version": STATE_VERSION, "epoch": epoch, "run": json.dumps(run),
        "model": {k: v.detach().cpu() for k, v in net.state_dict().items()}, "optimizer": optimizer.state_dict(),
        "best_epoch": best["epoch"], "best_loss": best["loss"], "best_model": best["weights"] or {},
        "curve": [[r[c] for c in CURVE_COLUMNS] for r in curve],
        "average": ({k: v.detach().cpu() for k, v in training.average.state_dict().items()}
                    if training.average is not None else {}),
    })
