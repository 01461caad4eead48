"""The reward: progress along the reference line minus a collision penalty (paper eq. 4),
and two options of ours, off by default: a penalty for driving close to the other car and a
bonus for taking the lead."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardConfig:
    """``r_t = progress·d_t − collision·c_t + time − near·max(0, 1 − g_t/near_distance) + lead·Δℓ_t``.

    Args:
        progress: weight of the metres gained along the centerline this step (paper: 0.01).
        collision: penalty when the car is in a collision this step (paper: 3).
        time: constant added every step (0 in the paper; negative values reward finishing sooner).
        near: penalty per step at zero distance between the cars' centres ``g_t``, falling
            linearly to 0 at ``near_distance`` (0 in the paper). A collision is one step of
            −3; a sideswipe is preceded by a second or more of closing in, and this term
            tells every step of it apart from a pass with room.
        near_distance: centre distance (m) below which ``near`` applies.
        lead: bonus when the car moves ahead of the other one along the centerline, taken
            back when it falls behind again (``ℓ_t`` = 1 while the ego leads by the overtake
            margin of `f1tenth_h2h.envs.outcomes`, else 0; the opponent's change is the
            opposite). ``ℓ`` is a potential, so an episode started behind earns ``lead`` in
            all exactly when it ends as an overtake. Under the paper's reward, following a car
            at 85 % of one's pace costs only the 0.01/m of progress not made, against 3 for a
            collision; this term prices the pass itself (0 in the paper; measured in
            docs/results.md, fourteenth round: faster driving, Austin's safety unchanged).
    """

    progress: float = 0.01
    collision: float = 3.0
    time: float = 0.0
    near: float = 0.0
    near_distance: float = 0.7
    lead: float = 0.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.near) and self.near >= 0):
            raise ValueError(f"RewardConfig.near must be a number >= 0, got {self.near!r}")
        if not (np.isfinite(self.near_distance) and self.near_distance > 0):
            raise ValueError(f"RewardConfig.near_distance must be a number > 0, got {self.near_distance!r}")
        if not (np.isfinite(self.lead) and self.lead >= 0):
            raise ValueError(f"RewardConfig.lead must be a number >= 0, got {self.lead!r}")

    def __call__(self, progress_m: np.ndarray, collided: np.ndarray,
                 separation: np.ndarray | None = None, lead_change: np.ndarray | None = None) -> np.ndarray:
        """Rewards for arrays of per-car progress (m) and collision flags; ``separation`` (m,
        broadcast against them) is the distance between the cars' centres, needed when ``near > 0``;
        ``lead_change`` (+1 a car took the lead this step, −1 lost it, 0 neither), needed when ``lead > 0``."""
        reward = self.progress * progress_m - self.collision * collided.astype(np.float64) + self.time
        if self.near > 0:
            if separation is None:
                raise ValueError("RewardConfig with near > 0 needs the cars' separation")
            reward = reward - self.near * np.maximum(0.0, 1.0 - np.asarray(separation) / self.near_distance)
        if self.lead > 0:
            if lead_change is None:
                raise ValueError("RewardConfig with lead > 0 needs each car's lead change")
            reward = reward + self.lead * np.asarray(lead_change, np.float64)
        return reward
