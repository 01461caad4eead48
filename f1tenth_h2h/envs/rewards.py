"""The reward: progress along the reference line minus a collision penalty (paper eq. 4)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardConfig:
    """``r_t = progress·d_t − collision·c_t + time``.

    Args:
        progress: weight of the metres gained along the centerline this step (paper: 0.01).
        collision: penalty when the car is in a collision this step (paper: 3).
        time: constant added every step (0 in the paper; negative values reward finishing sooner).
    """

    progress: float = 0.01
    collision: float = 3.0
    time: float = 0.0

    def __call__(self, progress_m: np.ndarray, collided: np.ndarray) -> np.ndarray:
        """Rewards for arrays of per-car progress (m) and collision flags."""
        return self.progress * progress_m - self.collision * collided.astype(np.float64) + self.time
