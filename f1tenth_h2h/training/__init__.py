"""Training: expert demonstrations (and, beside them, behaviour cloning and PPO).

Names load on first use, so importing this package pulls in neither torch nor numba.
"""
from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "collect_demonstrations": "f1tenth_h2h.training.demonstrations",
    "DemonstrationDataset": "f1tenth_h2h.training.dataset",
    "DatasetError": "f1tenth_h2h.training.dataset",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'f1tenth_h2h.training' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
