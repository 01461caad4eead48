"""Training: expert demonstrations (and, beside them, behaviour cloning and PPO).

Names load on first use, so importing this package pulls in neither torch nor numba.
"""
from __future__ import annotations

from f1tenth_h2h._lazy import lazy_attributes

_LAZY = {
    "collect_demonstrations": "f1tenth_h2h.training.demonstrations",
    "DemonstrationDataset": "f1tenth_h2h.training.dataset",
    "DatasetError": "f1tenth_h2h.training.dataset",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
