"""The End2Race network as an sb3-contrib recurrent policy, for PPO fine-tuning (paper §III-E).

`End2RacePolicy` is a `RecurrentActorCriticPolicy` whose actor *is* the End2Race
network, piece by piece:

=====================================  =============================================
End2RaceNet                            End2RacePolicy
=====================================  =============================================
``encoder`` (ObservationEncoder)       ``features_extractor.encoder`` (mask_p = 0)
``core.rnn`` (nn.GRU / nn.LSTM)        ``lstm_actor`` (`GRUAsLSTM` / nn.LSTM)
``head[0]`` Linear(420→128) + ReLU     ``mlp_extractor.policy_net``
``head[2]`` Linear(128→2)              ``action_net`` (the Gaussian's mean)
  or a `MixtureHead`                     the same `MixtureHead` (its chosen mode)
=====================================  =============================================

plus a learnable per-dimension ``log_std`` and a freshly initialised value head, so
`load_network_into_policy` / `network_from_policy` copy weights both ways exactly.

The speed mask (``mask_p``) is a BC regulariser; PPO runs with it off, otherwise the
log-probabilities of the rollout and of the update would come from different networks.

Critic (``critic=`` option):

* ``"shared"`` (default): the value head reads the actor's GRU features, detached.
  One recurrent pass serves both, which halves the recurrent compute, and the critic
  cannot pull the BC features around (its gradient stops at the head).
* ``"separate"``: the critic has its own encoder and recurrent core, initialised from
  the BC weights; more capacity for the value, twice the recurrent compute.

Exploration (``noise_correlation=`` option): SB3 samples the rollout's Gaussian afresh at
every step. At 40 Hz such noise averages out within a fraction of a second, so it barely
moves the car off the policy's own line: the lane change, which decides a pass, is never
explored. With a correlation ``rho`` each world's standard normal draw follows
``e_t = rho * e_(t-1) + sqrt(1 - rho**2) * n_t`` (an Ornstein-Uhlenbeck process, restarted
at every episode start), so every step keeps the same Gaussian marginal, and with it the
log-probabilities PPO's ratio uses, while the deviations last ``-dt / ln(rho)`` seconds.
"""
from __future__ import annotations

import math
from typing import Any

import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from f1tenth_h2h.errors import PolicyError
from f1tenth_h2h.policies.network import (
    End2RaceNet,
    MixtureHead,
    NetworkConfig,
    ObservationEncoder,
    lerp_parameters_,
)

SUPPORTED_CORES = ("gru", "lstm")
CRITICS = ("shared", "separate")
DEFAULT_ACTION_STD = (0.05, 0.5)
"""Initial exploration std: 0.05 rad of steering, 0.5 m/s of speed."""


class GRUAsLSTM(nn.Module):
    """An ``nn.GRU`` behind the ``nn.LSTM`` call interface, so sb3-contrib can drive it.

    ``forward(x, (h, c)) -> (y, (h', c))``: the cell state ``c`` is carried unchanged
    (it only keeps sb3-contrib's state tuples the shape they expect).
    Input is ``(time, batch, features)``, as sb3-contrib feeds its LSTMs.
    """

    def __init__(self, input_size: int, hidden_size: int, num_layers: int = 1) -> None:
        super().__init__()
        self.input_size, self.hidden_size, self.num_layers = input_size, hidden_size, num_layers
        self.gru = nn.GRU(input_size, hidden_size, num_layers=num_layers)

    def forward(self, x: th.Tensor, states: tuple[th.Tensor, th.Tensor] | None = None):
        if states is None:
            h = x.new_zeros(self.num_layers, x.shape[1], self.hidden_size)
            states = (h, h)
        y, h = self.gru(x, states[0].contiguous())
        return y, (h, states[1])


class End2RaceFeatures(BaseFeaturesExtractor):
    """The End2Race `ObservationEncoder` (speed mask off) as an SB3 features extractor."""

    def __init__(self, observation_space: spaces.Space, network: dict[str, Any]) -> None:
        config = NetworkConfig.from_dict(network).architecture()
        shape = getattr(observation_space, "shape", None)
        if shape != (config.input_dim,):
            raise PolicyError(f"End2Race policy needs a flat Box observation of {config.n_beams} ranges + speed "
                              f"(shape ({config.input_dim},)), got {observation_space}")
        super().__init__(observation_space, features_dim=config.embed_dim)
        self.encoder = ObservationEncoder(config)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.encoder(observations)


def _rnn(module: nn.Module) -> nn.Module:
    """The torch RNN inside a recurrent core (``GRUAsLSTM`` wraps one)."""
    return module.gru if isinstance(module, GRUAsLSTM) else module


class End2RacePolicy(RecurrentActorCriticPolicy):
    """A RecurrentPPO policy whose actor is the End2Race network (see the module docstring).

    Args:
        observation_space, action_space, lr_schedule: given by the algorithm.
        network: the `NetworkConfig` as a dict (core ``gru`` or ``lstm``).
        critic: ``"shared"`` (value head on the detached actor features) or ``"separate"``.
        action_std: initial Gaussian std per action dimension (steer rad, speed m/s).
        noise_correlation: step-to-step correlation of the rollout's exploration noise, in
            ``[0, 1)`` (0 = a fresh draw every step, SB3's; see the module docstring).
        **kwargs: passed on to `RecurrentActorCriticPolicy` (not the architecture ones).
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, lr_schedule,
                 network: dict[str, Any] | None = None, critic: str = "shared",
                 action_std: tuple[float, float] = DEFAULT_ACTION_STD, noise_correlation: float = 0.0,
                 **kwargs: Any) -> None:
        config = NetworkConfig.from_dict(network) if network is not None else NetworkConfig()
        if config.core not in SUPPORTED_CORES:
            raise PolicyError(f"PPO fine-tuning supports End2Race cores {SUPPORTED_CORES}; "
                              f"this network's core is {config.core!r}")
        if critic not in CRITICS:
            raise PolicyError(f"critic must be one of {CRITICS}, got {critic!r}")
        std = tuple(float(s) for s in action_std)
        if len(std) != 2 or not all(math.isfinite(s) and s > 0 for s in std):
            raise PolicyError(f"action_std must be two positive numbers (steer rad, speed m/s), got {action_std!r}")
        fixed = {"net_arch", "activation_fn", "features_extractor_class", "features_extractor_kwargs",
                 "lstm_hidden_size", "n_lstm_layers", "shared_lstm", "enable_critic_lstm",
                 "share_features_extractor", "log_std_init"}
        clash = sorted(fixed & set(kwargs))
        if clash:
            raise PolicyError(f"End2RacePolicy sets {clash} itself (the End2Race architecture); do not pass them")
        if kwargs.get("use_sde"):
            raise PolicyError("End2RacePolicy explores with a plain Gaussian; use_sde is not supported")
        if not (isinstance(noise_correlation, (int, float)) and 0.0 <= noise_correlation < 1.0):
            raise PolicyError(f"noise_correlation must be a number in [0, 1), got {noise_correlation!r}")
        self.network_config = config
        self.critic_mode = critic
        self.noise_correlation = float(noise_correlation)
        self._noise: th.Tensor | None = None  # each world's current standard normal draw
        shared = critic == "shared"
        super().__init__(
            observation_space, action_space, lr_schedule,
            net_arch={"pi": [config.head_hidden], "vf": [config.head_hidden]},
            activation_fn=nn.ReLU,
            features_extractor_class=End2RaceFeatures,
            features_extractor_kwargs={"network": config.to_dict()},
            share_features_extractor=shared,
            lstm_hidden_size=config.hidden, n_lstm_layers=1,
            shared_lstm=shared, enable_critic_lstm=not shared,
            log_std_init=math.log(std[0]),
            **kwargs,
        )
        if config.core == "gru":  # sb3-contrib built LSTMs; swap in GRUs of the same shape
            self.lstm_actor = GRUAsLSTM(self.features_dim, config.hidden)
            if self.lstm_critic is not None:
                self.lstm_critic = GRUAsLSTM(self.features_dim, config.hidden)
        if config.mixture:  # the Gaussian's mean is the mixture head's chosen mode
            self.action_net = MixtureHead(config.head_hidden, config.mixture, config.mixture_drive)
        with th.no_grad():
            self.log_std.copy_(th.log(th.tensor(std, dtype=th.float32)))
        self.to(self.device)
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def forward(self, obs: th.Tensor, lstm_states, episode_starts: th.Tensor, deterministic: bool = False):
        """sb3-contrib's forward pass; with ``noise_correlation`` the sampled action's noise is
        the worlds' running Ornstein-Uhlenbeck draw instead of a fresh one."""
        if self.noise_correlation == 0.0 or deterministic:
            return super().forward(obs, lstm_states, episode_starts, deterministic)
        features = self.extract_features(obs)
        pi_features, vf_features = (features, features) if self.share_features_extractor else features
        latent_pi, states_pi = self._process_sequence(pi_features, lstm_states.pi, episode_starts, self.lstm_actor)
        if self.lstm_critic is not None:  # "separate": the critic's own recurrent core
            latent_vf, states_vf = self._process_sequence(vf_features, lstm_states.vf, episode_starts, self.lstm_critic)
        else:  # "shared": the actor's features, detached
            latent_vf, states_vf = latent_pi.detach(), (states_pi[0].detach(), states_pi[1].detach())
        values = self.value_net(self.mlp_extractor.forward_critic(latent_vf))
        distribution = self._get_action_dist_from_latent(self.mlp_extractor.forward_actor(latent_pi))
        gaussian = distribution.distribution
        actions = gaussian.mean + gaussian.stddev * self._correlated_noise(gaussian.mean, episode_starts)
        log_prob = distribution.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), values, log_prob, RNNStates(states_pi, states_vf)

    def _correlated_noise(self, like: th.Tensor, episode_starts: th.Tensor) -> th.Tensor:
        """Each world's next standard normal draw: AR(1) with ``noise_correlation``, fresh at an episode start."""
        fresh = th.randn_like(like)
        if self._noise is None or self._noise.shape != like.shape:  # the first step: every world starts
            self._noise, restart = th.zeros_like(like), th.ones_like(like[:, :1])
        else:
            restart = episode_starts.reshape(-1, 1).to(like.dtype)
        rho = self.noise_correlation
        self._noise = restart * fresh + (1.0 - restart) * (rho * self._noise + math.sqrt(1.0 - rho * rho) * fresh)
        return self._noise

    @staticmethod
    def _process_sequence(features: th.Tensor, lstm_states: tuple[th.Tensor, th.Tensor],
                          episode_starts: th.Tensor, lstm: nn.Module) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """sb3-contrib's recurrent pass, in one call when starts occur only at sequence position 0.

        In PPO updates every padded sequence begins at an episode start or a cut, so
        sb3-contrib's own version would always fall into its per-step Python loop; here
        the states of sequences that start an episode are zeroed and the whole padded
        batch goes through the RNN at once. Starts later in a sequence use the loop.
        """
        n_seq = lstm_states[0].shape[1]
        starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)  # (time, n_seq)
        if not th.all(starts[1:] == 0.0):
            return RecurrentActorCriticPolicy._process_sequence(features, lstm_states, episode_starts, lstm)
        sequence = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
        keep = (1.0 - starts[0]).view(1, n_seq, 1)
        output, states = lstm(sequence, (keep * lstm_states[0], keep * lstm_states[1]))
        return th.flatten(output.transpose(0, 1), start_dim=0, end_dim=1), states

    def actor_modules(self) -> list[nn.Module]:
        """The modules that make up the End2Race actor (their parameters + ``log_std`` = the actor)."""
        return [self.features_extractor, self.lstm_actor, self.mlp_extractor.policy_net, self.action_net]

    def actor_parameter_count(self) -> int:
        """Trainable actor parameters, ``log_std`` included (paper network: 850,556 + 2)."""
        n = sum(p.numel() for m in self.actor_modules() for p in m.parameters() if p.requires_grad)
        return n + self.log_std.numel()


def policy_from_network(
    net: End2RaceNet | NetworkConfig, critic: str = "shared", action_std: tuple[float, float] = DEFAULT_ACTION_STD,
    noise_correlation: float = 0.0,
) -> tuple[type[End2RacePolicy], dict[str, Any]]:
    """``(policy_class, policy_kwargs)`` for ``RecurrentPPO`` with ``net``'s architecture.

    The kwargs hold only the architecture (JSON-like, stored in SB3 zips); copy the
    weights in with `load_network_into_policy` once the model exists.
    """
    config = net.config if isinstance(net, End2RaceNet) else net
    if config.core not in SUPPORTED_CORES:
        raise PolicyError(f"PPO fine-tuning supports End2Race cores {SUPPORTED_CORES}; "
                          f"this network's core is {config.core!r}")
    kwargs = {"network": config.to_dict(), "critic": critic, "action_std": tuple(map(float, action_std))}
    if noise_correlation:
        kwargs["noise_correlation"] = float(noise_correlation)
    return End2RacePolicy, kwargs


def _pairs(policy: End2RacePolicy, net: End2RaceNet) -> list[tuple[nn.Module, nn.Module]]:
    """(policy module, network module) pairs holding the same weights."""
    if not isinstance(policy, End2RacePolicy):
        raise PolicyError(f"expected an End2RacePolicy, got {type(policy).__name__}")
    if net.config.architecture() != policy.network_config.architecture():
        raise PolicyError(f"network config {net.config} does not match the policy's {policy.network_config}")
    return [
        (policy.features_extractor.encoder, net.encoder),
        (_rnn(policy.lstm_actor), net.core.rnn),
        (policy.mlp_extractor.policy_net[0], net.head[0]),
        (policy.action_net, net.head[2]),
    ]


def load_network_into_policy(policy: End2RacePolicy, net: End2RaceNet) -> End2RacePolicy:
    """Copy the End2Race weights of ``net`` into the actor (and a separate critic's core).

    The value head and ``log_std`` keep their fresh initialisation.
    """
    with th.no_grad():
        for mine, theirs in _pairs(policy, net):
            mine.load_state_dict(theirs.state_dict())
        if policy.critic_mode == "separate":  # start the critic from the BC features too
            policy.vf_features_extractor.encoder.load_state_dict(net.encoder.state_dict())
            _rnn(policy.lstm_critic).load_state_dict(net.core.rnn.state_dict())
    return policy


def network_from_policy(policy: End2RacePolicy) -> End2RaceNet:
    """The actor as a stand-alone `End2RaceNet` (CPU, eval mode): the Gaussian's mean."""
    if not isinstance(policy, End2RacePolicy):
        raise PolicyError(f"expected an End2RacePolicy, got {type(policy).__name__}")
    with th.random.fork_rng(devices=[]):  # the fresh net's init must not move the caller's RNG:
        net = End2RaceNet(policy.network_config)  # a PPO snapshot would change the rest of the run
    with th.no_grad():
        for mine, theirs in _pairs(policy, net):
            theirs.load_state_dict({k: v.detach().cpu() for k, v in mine.state_dict().items()})
    return net.eval()


def blend_policy_into(net: End2RaceNet, policy: End2RacePolicy, weight: float) -> End2RaceNet:
    """Move ``net``'s weights ``weight`` of the way toward the policy actor's, in place: one step
    of a running average of PPO's iterates (`PPOConfig.average_decay`)."""
    for policy_part, net_part in _pairs(policy, net):
        lerp_parameters_(net_part, policy_part, weight)
    return net


def pull_policy_toward(policy: End2RacePolicy, net: End2RaceNet, weight: float) -> End2RacePolicy:
    """Move the policy actor's weights ``weight`` of the way toward ``net``'s, in place: a step back
    toward the start in weight space (`PPOConfig.anchor_weight`). The value head and ``log_std`` stay."""
    for policy_part, net_part in _pairs(policy, net):
        lerp_parameters_(policy_part, net_part, weight)
    return policy


def recurrent_ppo_from_network(net: End2RaceNet, env: Any, critic: str = "shared",
                               action_std: tuple[float, float] = DEFAULT_ACTION_STD, noise_correlation: float = 0.0,
                               **ppo_kwargs: Any):
    """A ``RecurrentPPO`` on ``env`` whose actor starts as ``net`` (fresh value head)."""
    from sb3_contrib import RecurrentPPO

    policy_class, policy_kwargs = policy_from_network(net, critic=critic, action_std=action_std,
                                                      noise_correlation=noise_correlation)
    policy_kwargs.update(ppo_kwargs.pop("policy_kwargs", {}) or {})
    model = RecurrentPPO(policy_class, env, policy_kwargs=policy_kwargs, **ppo_kwargs)
    load_network_into_policy(model.policy, net)
    return model
