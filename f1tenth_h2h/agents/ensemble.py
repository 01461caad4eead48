"""Drive the mean action of several learned policies: an ensemble of, e.g., BC runs of different seeds.

Each policy makes its own mistakes where the demonstrations are thin; averaging their
commands keeps what they agree on and damps the rest, which is why ensembles of cloned
policies drift less far from the expert's states. Every member keeps its own recurrent
state per world, exactly as it would race alone.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
import numpy as np

from f1tenth_h2h.agents.learned import LearnedAgent
from f1tenth_h2h.errors import AgentError


class EnsembleAgent:
    """The mean ``(steer, speed)`` of the policy files ``paths`` (any format `LearnedAgent` reads).

    Args:
        paths: two or more policy files.
        weights: one non-negative weight per policy (default: equal); normalised to sum to 1.
        speed_scale: multiplies the mean speed command (a grid opponent's ``α_opp``).
        device, deterministic, n_beams, trust: as in `LearnedAgent`, for every member.
    """

    batched = True

    def __init__(self, paths: Sequence[str | Path], *, weights: Sequence[float] | None = None,
                 speed_scale: float = 1.0, device: str = "cpu", deterministic: bool = True,
                 n_beams: int | None = None, trust: bool = False) -> None:
        if isinstance(paths, (str, Path)) or len(paths) < 2:
            raise AgentError(f"EnsembleAgent: paths must list two or more policy files, got {paths!r}")
        w = np.ones(len(paths)) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (len(paths),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise AgentError(f"EnsembleAgent: weights must be {len(paths)} non-negative numbers, not all 0; "
                             f"got {weights!r}")
        self.members = [LearnedAgent(p, speed_scale=speed_scale, device=device, deterministic=deterministic,
                                     n_beams=n_beams, trust=trust) for p in paths]
        self.weights = w / w.sum()
        self.name = f"EnsembleAgent({', '.join(Path(p).name for p in paths)})"

    @property
    def recurrent(self) -> bool:
        """Whether any member keeps state between steps."""
        return any(m.recurrent for m in self.members)

    def reset(self, seed: int | None = None) -> None:
        for member in self.members:
            member.reset(seed)

    def act_batch(self, obs: dict) -> np.ndarray:
        """``(K, 2)``: the weighted mean of the members' actions."""
        return sum(w * np.asarray(m.act_batch(obs), dtype=np.float64) for w, m in zip(self.weights, self.members))

    def act(self, obs: dict) -> np.ndarray:
        """``(steer, speed)`` for one car."""
        return self.act_batch({key: np.asarray(value)[None] for key, value in obs.items()})[0]
