"""The End2Race network (paper §III-D) and its ablation variants.

Read as three stages, each its own module so that SB3 policies can reuse them:

1. `ObservationEncoder`: the flat observation (180 ranges in metres, then the own
   speed in m/s) → normalised ranges ‖ a 30-d speed embedding = 210 features. In
   training, with probability ``mask_p`` per step the speed embedding is replaced by a
   learnable mask embedding, so the policy learns to drive when speed is unreliable.
2. A temporal core: ``gru`` (the paper's: one GRU layer, 420 units), ``lstm``,
   ``mlp`` (no memory), or ``transformer`` (attention over the last 20 steps).
3. The head: Linear(→128) → ReLU → Linear(128→2) = (steer [rad], speed [m/s]); or, with
   ``mixture = K``, a mixture-density head (`MixtureHead`): K Gaussians over (steer, speed)
   trained by likelihood, driving with the mean of the most probable one: an expert that
   passes left in some starts and right in others is copied as one side at a time, not as
   the timid average a squared-error head learns (measured: it also switches side a few
   times an episode, and races worse; docs/results.md).

Every core keeps its recurrent state as one flat ``(batch, state_size)`` tensor whose
zeros are the initial state, so stepping, exporting (TorchScript, ONNX) and resetting
one world of a batch work the same way for every variant.
"""
from __future__ import annotations

import copy
import math
import numbers
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import torch
from torch import nn

from f1tenth_h2h.errors import PolicyError

CORES = ("gru", "lstm", "mlp", "transformer")
NORMALISATIONS = ("sigmoid", "linear", "none")
MIXTURE_DRIVES = ("mode", "mean")


@dataclass(frozen=True)
class NetworkConfig:
    """Architecture of an End2Race network (defaults: the paper's, 850,556 parameters).

    Args:
        core: temporal core, one of ``CORES``.
        normalisation: ``sigmoid`` ``2·(1 − 1/(1 + e^(−k·x)))``, ``linear`` ``x / range_max``, or ``none``.
        n_beams: LiDAR ranges in the input (180 = every 8th of 1440).
        k: sigmoid normalisation slope.
        range_max: LiDAR range used by the linear normalisation (m).
        speed_dim: size of the speed embedding.
        mask_p: probability, in training, of replacing the speed embedding by the mask embedding.
        hidden: GRU/LSTM units, MLP width.
        head_hidden: hidden width of the head.
        history: transformer context length (steps).
        layers, heads, ff: transformer encoder layers, attention heads, feed-forward width.
        mixture: 0 = the paper's head (one action, trained by squared error); ``K >= 2`` =
            a `MixtureHead` of K components (trained by their likelihood).
        mixture_drive: what a mixture head drives: ``mode`` (the mean of the most probable
            component) or ``mean`` (the weighted mean of all components).
    """

    core: str = "gru"
    normalisation: str = "sigmoid"
    n_beams: int = 180
    k: float = 0.3
    range_max: float = 10.0
    speed_dim: int = 30
    mask_p: float = 0.2
    hidden: int = 420
    head_hidden: int = 128
    history: int = 20
    layers: int = 2
    heads: int = 3
    ff: int = 420
    mixture: int = 0
    mixture_drive: str = "mode"

    def __post_init__(self) -> None:
        if self.core not in CORES:
            raise PolicyError(f"NetworkConfig.core must be one of {CORES}, got {self.core!r}")
        if self.normalisation not in NORMALISATIONS:
            raise PolicyError(f"NetworkConfig.normalisation must be one of {NORMALISATIONS}, got {self.normalisation!r}")
        for name in ("k", "range_max", "mask_p"):  # a checkpoint's config may hold anything
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise PolicyError(f"NetworkConfig.{name} must be a finite number, got {value!r}")
        if not 0.0 <= self.mask_p < 1.0:
            raise PolicyError(f"NetworkConfig.mask_p must be in [0, 1), got {self.mask_p}")
        if not (self.k > 0 and self.range_max > 0):
            raise PolicyError(f"NetworkConfig.k and range_max must be > 0, got {self.k!r} and {self.range_max!r}")
        for name in ("n_beams", "speed_dim", "hidden", "head_hidden", "history", "layers", "heads", "ff"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise PolicyError(f"NetworkConfig.{name} must be a positive integer, got {value!r}")
        if isinstance(self.mixture, bool) or not isinstance(self.mixture, numbers.Integral) or self.mixture < 0 \
                or self.mixture == 1:
            raise PolicyError(f"NetworkConfig.mixture must be 0 (no mixture) or an integer >= 2, got {self.mixture!r}")
        if self.mixture_drive not in MIXTURE_DRIVES:
            raise PolicyError(f"NetworkConfig.mixture_drive must be one of {MIXTURE_DRIVES}, got {self.mixture_drive!r}")
        if self.core == "transformer" and self.embed_dim % self.heads:
            raise PolicyError(f"transformer: {self.heads} heads do not divide the {self.embed_dim}-d embedding")

    @property
    def input_dim(self) -> int:
        """Width of the flat observation: ranges then speed."""
        return self.n_beams + 1

    @property
    def embed_dim(self) -> int:
        """Width of the encoder's output (210 for the paper)."""
        return self.n_beams + self.speed_dim

    def architecture(self) -> "NetworkConfig":
        """The config without its training-only option (``mask_p``): what two networks must
        share for their weights to be swapped, averaged or interpolated."""
        return replace(self, mask_p=0.0)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "NetworkConfig":
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise PolicyError(f"unknown NetworkConfig fields {sorted(unknown)}")
        return cls(**d)


VARIANTS: dict[str, NetworkConfig] = {
    "gru": NetworkConfig(),
    "no_norm": NetworkConfig(normalisation="none"),
    "linear_norm": NetworkConfig(normalisation="linear"),
    "mlp": NetworkConfig(core="mlp"),
    "transformer": NetworkConfig(core="transformer"),
    "lstm": NetworkConfig(core="lstm"),
}
"""The paper's network and its ablation variants (paper Table IV), by name."""


def variant_config(variant: str | NetworkConfig, **overrides: Any) -> NetworkConfig:
    """The `NetworkConfig` of a named variant (see `VARIANTS`), with field overrides."""
    unknown = set(overrides) - set(NetworkConfig.__dataclass_fields__)
    if unknown:
        raise PolicyError(f"unknown NetworkConfig fields {sorted(unknown)}")
    if isinstance(variant, NetworkConfig):
        return replace(variant, **overrides)
    if variant not in VARIANTS:
        raise PolicyError(f"unknown End2Race variant {variant!r}; known: {', '.join(VARIANTS)}")
    return replace(VARIANTS[variant], **overrides)


# ------------------------------------------------------------------ stage 1: encoder
class ObservationEncoder(nn.Module):
    """Flat observation ``(..., B + 1)`` → features ``(..., B + speed_dim)``."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.n_beams, self.k, self.range_max = config.n_beams, config.k, config.range_max
        self.normalisation, self.mask_p = config.normalisation, config.mask_p
        self.speed = nn.Linear(1, config.speed_dim)
        self.mask_embedding = nn.Parameter(torch.randn(config.speed_dim) * 0.1)

    def normalise(self, ranges: torch.Tensor) -> torch.Tensor:
        if self.normalisation == "sigmoid":  # 2·(1 − 1/(1 + e^(−kx))) = 2·sigmoid(−kx): 1 at 0 m, → 0 far away
            return 2.0 * torch.sigmoid(-self.k * ranges)
        if self.normalisation == "linear":
            return ranges / self.range_max
        return ranges

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.shape[-1] != self.n_beams + 1:
            raise PolicyError(f"End2Race input must be {self.n_beams} ranges then the speed "
                              f"(last dim {self.n_beams + 1}), got shape {tuple(obs.shape)}")
        ranges, speed = obs[..., : self.n_beams], obs[..., self.n_beams:]
        embedding = self.speed(speed)
        if self.training and self.mask_p > 0.0:
            masked = torch.rand(embedding.shape[:-1], device=obs.device) < self.mask_p
            embedding = torch.where(masked[..., None], self.mask_embedding.expand_as(embedding), embedding)
        return torch.cat([self.normalise(ranges), embedding], dim=-1)


# ------------------------------------------------------------------ stage 2: cores
class GRUCore(nn.Module):
    """One GRU layer; state = its hidden vector."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.rnn = nn.GRU(config.embed_dim, config.hidden, batch_first=True)
        self.output_dim = self.state_size = config.hidden

    def forward(self, x: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y, h = self.rnn(x, state.unsqueeze(0).contiguous())
        return y, h.squeeze(0)


class LSTMCore(nn.Module):
    """One LSTM layer; state = hidden ‖ cell."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.rnn = nn.LSTM(config.embed_dim, config.hidden, batch_first=True)
        self.output_dim = config.hidden
        self.state_size = 2 * config.hidden

    def forward(self, x: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state.chunk(2, dim=-1)
        y, (h, c) = self.rnn(x, (h.unsqueeze(0).contiguous(), c.unsqueeze(0).contiguous()))
        return y, torch.cat([h.squeeze(0), c.squeeze(0)], dim=-1)


class MLPCore(nn.Module):
    """Linear(210→420) → ReLU per step: the no-memory ablation; empty state."""

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.layer = nn.Sequential(nn.Linear(config.embed_dim, config.hidden), nn.ReLU())
        self.output_dim, self.state_size = config.hidden, 0

    def forward(self, x: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.layer(x), state


class TransformerCore(nn.Module):
    """A causal transformer over the last ``history`` steps.

    State = the last ``history`` encoder features, flattened, then how many of them are
    real (0 = start of the episode); sequences and single steps share one code path:
    each output step attends over the window ending at it.
    """

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.history, self.dim = config.history, config.embed_dim
        layer = nn.TransformerEncoderLayer(self.dim, config.heads, config.ff, dropout=0.0, batch_first=True)
        self.encoder = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.position = nn.Parameter(torch.zeros(self.history, self.dim))
        nn.init.normal_(self.position, std=0.02)
        self.output_dim = self.dim
        self.state_size = self.history * self.dim + 1

    def forward(self, x: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, t, e = x.shape
        h = self.history
        buffer = state[:, :-1].reshape(b, h, e)
        count = state[:, -1].round().clamp(0, h)
        seq = torch.cat([buffer, x], dim=1)  # (b, h + t, e)
        index = torch.arange(h + t, device=x.device)
        valid = torch.cat([index[None, :h] >= (h - count)[:, None], torch.ones(b, t, dtype=torch.bool, device=x.device)], 1)
        windows = seq.unfold(1, h, 1)[:, 1:].permute(0, 1, 3, 2).reshape(b * t, h, e)  # window j ends at x_j
        window_valid = valid.unfold(1, h, 1)[:, 1:].reshape(b * t, h)
        y = self.encoder(windows + self.position, src_key_padding_mask=~window_valid)[:, -1].reshape(b, t, e)
        new_count = (count + t).clamp(max=h)
        return y, torch.cat([seq[:, -h:].reshape(b, h * e), new_count[:, None]], dim=1)


_CORE_CLASSES = {"gru": GRUCore, "lstm": LSTMCore, "mlp": MLPCore, "transformer": TransformerCore}


# ------------------------------------------------------------------ stage 3: a mixture head
class MixtureHead(nn.Module):
    """The head's last layer as K components: a weight, and a Gaussian over (steer, speed) each.

    ``forward`` gives the mean of the most probable component, so the network drives one
    mode of what it learned (``drive="mode"``), or the weighted mean of all (``"mean"``);
    `parameters_of` gives what the BC loss needs (`f1tenth_h2h.training.bc.mixture_loss`).
    As the last layer of a deterministic head it is also SB3's ``action_net``: PPO's
    Gaussian is centred on what it drives.
    """

    LOG_STD_RANGE = (-6.0, 0.0)
    """Clamp of the log-stds: at most 1 rad or 1 m/s, since a wider std slows its mean's learning
    (the gradient is z / σ): with e² as the top, the quick BC's validation speed MSE after 3
    epochs was 1.40 (m/s)², with 1 it was 0.28."""

    def __init__(self, in_features: int, components: int, drive: str = "mode") -> None:
        super().__init__()
        self.components, self.drive = components, drive
        self.linear = nn.Linear(in_features, components * 5)

    def parameters_of(self, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(logits (..., K), means (..., K, 2), log_std (..., K, 2))`` of the components."""
        k = self.components
        out = self.linear(hidden)
        means = out[..., k:3 * k].unflatten(-1, (k, 2))
        log_std = out[..., 3 * k:].unflatten(-1, (k, 2)).clamp(*self.LOG_STD_RANGE)
        return out[..., :k], means, log_std

    def forward(self, hidden: torch.Tensor) -> torch.Tensor:
        logits, means, _ = self.parameters_of(hidden)
        return self.action_of(logits, means)

    def action_of(self, logits: torch.Tensor, means: torch.Tensor) -> torch.Tensor:
        """The ``(..., 2)`` action these components drive (see ``drive``)."""
        if self.drive == "mean":
            return (torch.softmax(logits, dim=-1).unsqueeze(-1) * means).sum(dim=-2)
        pick = logits.argmax(dim=-1, keepdim=True).unsqueeze(-1).expand(*logits.shape[:-1], 1, 2)
        return torch.gather(means, -2, pick).squeeze(-2)


# ------------------------------------------------------------------ the network
class End2RaceNet(nn.Module):
    """Flat observations in, ``(steer, speed)`` out, with a flat recurrent state.

    Args:
        config: the architecture (default: the paper's GRU network).

    ``forward(obs, state=None)`` takes ``(batch, time, B + 1)`` and returns actions
    ``(batch, time, 2)`` and the state after the last step; ``state=None`` is the zero
    (episode-start) state. `step` does one control step on ``(batch, B + 1)``.
    """

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__()
        self.config = config or NetworkConfig()
        self.encoder = ObservationEncoder(self.config)
        self.core = _CORE_CLASSES[self.config.core](self.config)
        c = self.config
        first = nn.Linear(self.core.output_dim, c.head_hidden)  # built first: the paper head's init order
        last = MixtureHead(c.head_hidden, c.mixture, c.mixture_drive) if c.mixture else nn.Linear(c.head_hidden, 2)
        self.head = nn.Sequential(first, nn.ReLU(), last)

    @property
    def state_size(self) -> int:
        return self.core.state_size

    def initial_state(self, batch: int, device: Any = None) -> torch.Tensor:
        """The episode-start state: zeros ``(batch, state_size)``."""
        return torch.zeros(batch, self.state_size, device=device)

    def features(self, obs: torch.Tensor, state: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Stages 1 and 2: ``(batch, time, B + 1)`` → the core's output ``(batch, time, H)`` and state."""
        if obs.dim() != 3:
            raise PolicyError(f"End2RaceNet.forward wants (batch, time, {self.config.input_dim}); got {tuple(obs.shape)}")
        if state is None:
            state = self.initial_state(obs.shape[0], obs.device)
        return self.core(self.encoder(obs), state)

    def forward(self, obs: torch.Tensor, state: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        features, state = self.features(obs, state)
        return self.head(features), state

    def step(self, obs: torch.Tensor, state: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """One control step: ``(batch, B + 1)`` → ``(batch, 2)`` actions and the new state."""
        action, state = self.forward(obs.unsqueeze(1), state)
        return action.squeeze(1), state


def interpolate_networks(start: End2RaceNet, end: End2RaceNet, weight: float) -> End2RaceNet:
    """A new network whose parameters are ``(1 − weight)·start + weight·end``.

    Interpolating a fine-tuned policy with the one it started from (WiSE-FT) keeps most
    of what fine-tuning gained where it trained and the start's behaviour where it did
    not; the two must share an architecture. Buffers (the LiDAR normalisation) are
    ``start``'s.
    """
    if isinstance(weight, bool) or not (isinstance(weight, (int, float)) and math.isfinite(weight)
                                        and 0.0 <= weight <= 1.0):
        raise PolicyError(f"interpolation weight must be a number in [0, 1], got {weight!r}")
    if start.config.architecture() != end.config.architecture():
        raise PolicyError(f"cannot interpolate networks of different architectures: {start.config} and {end.config}")
    return lerp_parameters_(copy.deepcopy(start), end, float(weight))


def average_networks(networks: Sequence[End2RaceNet]) -> End2RaceNet:
    """A new network whose parameters are the uniform mean of ``networks``' (a model soup).

    Fine-tuning runs from one start (PPO seeds) usually stay in one basin of the loss, so
    their mean is a policy too, and it averages out what each seed's rollouts happened to
    teach it. All must share an architecture; buffers are the first network's.
    """
    networks = list(networks)
    if not networks:
        raise PolicyError("average_networks needs at least one network")
    first = networks[0]
    for other in networks[1:]:
        if other.config.architecture() != first.config.architecture():
            raise PolicyError(f"cannot average networks of different architectures: {first.config} and {other.config}")
    soup = copy.deepcopy(first)
    for k, other in enumerate(networks[1:], start=2):
        lerp_parameters_(soup, other, 1.0 / k)  # the running mean of the first k
    return soup


def lerp_parameters_(moved: nn.Module, toward: nn.Module, weight: float) -> nn.Module:
    """Move ``moved``'s parameters ``weight`` of the way toward ``toward``'s (same layout), in
    place: the one step behind weight averages, interpolations and anchors."""
    with torch.no_grad():
        for mine, theirs in zip(moved.parameters(), toward.parameters()):
            mine.lerp_(theirs.detach().to(mine.device), weight)
    return moved


def count_parameters(module: nn.Module) -> int:
    """Trainable parameters of ``module``."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
