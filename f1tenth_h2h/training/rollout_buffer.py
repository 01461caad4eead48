"""A recurrent rollout buffer whose training sequences run across episode starts.

sb3-contrib's `RecurrentRolloutBuffer` cuts every world's rollout at each episode start
and pads every piece to the longest one. After a collision the env starts a new
episode, so a 320-step rollout in which most worlds crash early becomes hundreds of
short pieces padded to 320 steps: four times the data, and four times the update cost.
Here sequences are cut only where the world (or the minibatch) changes; the policy's
``_process_sequence`` resets the recurrent state at the episode starts inside them, as
during the rollout, so the gradients are the same and nothing is padded but the
minibatch edges.

With ``sequence_steps`` the sequences are also cut every that many steps of a world's
rollout. Each piece starts from the recurrent state the rollout stored there (the
buffer keeps it for every step), so the first epoch's log-probs and values are exactly
the whole sequences'; only the gradients stop at the cuts (truncated backpropagation
through time). More, shorter sequences side by side run the GRU's update about twice as
fast on a CPU (`benchmarks/training_throughput.py --sequence-steps 80`).
"""
from __future__ import annotations

import numpy as np
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer, create_sequencers
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples, RNNStates


class EpisodeSpanningRolloutBuffer(RecurrentRolloutBuffer):
    """`RecurrentRolloutBuffer` with sequences split at world changes only, or also every
    ``sequence_steps`` steps (see module docstring)."""

    sequence_steps: int | None = None

    def _get_samples(self, batch_inds: np.ndarray, env_change: np.ndarray, env=None) -> RecurrentRolloutBufferSamples:
        cuts = np.zeros_like(self.episode_starts[batch_inds])
        if self.sequence_steps:  # the flattened buffer is world-major: index % buffer_size is the step
            cuts[(batch_inds % self.buffer_size) % self.sequence_steps == 0] = 1.0
        self.seq_start_indices, self.pad, self.pad_and_flatten = create_sequencers(
            cuts, env_change[batch_inds], self.device
        )
        n_seq = len(self.seq_start_indices)
        max_length = self.pad(self.actions[batch_inds]).shape[1]
        padded = n_seq * max_length

        def states(h: np.ndarray, c: np.ndarray):
            first = batch_inds[self.seq_start_indices]
            return (self.to_torch(h[first].swapaxes(0, 1)).contiguous(),
                    self.to_torch(c[first].swapaxes(0, 1)).contiguous())

        return RecurrentRolloutBufferSamples(
            observations=self.pad(self.observations[batch_inds]).reshape((padded, *self.obs_shape)),
            actions=self.pad(self.actions[batch_inds]).reshape((padded, *self.actions.shape[1:])),
            old_values=self.pad_and_flatten(self.values[batch_inds]),
            old_log_prob=self.pad_and_flatten(self.log_probs[batch_inds]),
            advantages=self.pad_and_flatten(self.advantages[batch_inds]),
            returns=self.pad_and_flatten(self.returns[batch_inds]),
            lstm_states=RNNStates(states(self.hidden_states_pi, self.cell_states_pi),
                                  states(self.hidden_states_vf, self.cell_states_vf)),
            episode_starts=self.pad_and_flatten(self.episode_starts[batch_inds]),
            mask=self.pad_and_flatten(np.ones_like(self.returns[batch_inds])),
        )


def use_episode_spanning_buffer(model, sequence_steps: int | None = None) -> None:
    """Give a `RecurrentPPO` model an `EpisodeSpanningRolloutBuffer` (after construction or ``load``)
    whose update sequences are also cut every ``sequence_steps`` steps, if given."""
    old = model.rollout_buffer
    if not isinstance(old, EpisodeSpanningRolloutBuffer):
        model.rollout_buffer = EpisodeSpanningRolloutBuffer(
            model.n_steps, model.observation_space, model.action_space, old.hidden_state_shape, model.device,
            gamma=model.gamma, gae_lambda=model.gae_lambda, n_envs=model.n_envs,
        )
    model.rollout_buffer.sequence_steps = sequence_steps
