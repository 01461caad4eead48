"""Helpers the agent tests share: synthetic observations and a scripted agent."""
from __future__ import annotations

import numpy as np

from f1tenth_h2h.agents.checks import corridor_segments, synthetic_observation

W = 1.1  # half width of the synthetic corridors, m


def agent_obs(n_beams: int = 1440, pose=(0.0, 0.0, 0.0), speed: float = 2.0, segments=None) -> dict:
    """A per-car observation in a straight corridor (or among ``segments``)."""
    seg = corridor_segments() if segments is None else segments
    return synthetic_observation(seg, np.asarray(pose, dtype=float), speed, n_beams)


def stack_obs(observations: list[dict]) -> dict:
    """Per-car observations stacked into one batch."""
    return {key: np.stack([o[key] for o in observations]) for key in observations[0]}


class Scripted:
    """Returns (or raises) whatever the test scripted for each step."""

    def __init__(self, outputs, batched=False):
        self.outputs, self.batched, self.i = list(outputs), batched, 0

    def reset(self, seed=None):
        if seed == -1:
            raise RuntimeError("bad seed")
        self.i = 0

    def act(self, obs):
        out = self.outputs[self.i % len(self.outputs)]
        self.i += 1
        if isinstance(out, Exception):
            raise out
        return out

    def act_batch(self, obs):
        return self.act(obs)

