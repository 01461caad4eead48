"""Training: expert demonstrations, behaviour cloning, PPO fine-tuning, and the End2Race pipeline.

Names load on first use, so importing this package pulls in neither torch nor numba.
"""
from __future__ import annotations

from f1tenth_h2h._lazy import lazy_attributes

_LAZY = {
    "collect_demonstrations": "f1tenth_h2h.training.demonstrations",
    "DemonstrationDataset": "f1tenth_h2h.training.dataset",
    "DatasetError": "f1tenth_h2h.training.dataset",
    "BCConfig": "f1tenth_h2h.training.bc",
    "BCResult": "f1tenth_h2h.training.bc",
    "train_bc": "f1tenth_h2h.training.bc",
    "evaluate_bc_loss": "f1tenth_h2h.training.bc",
    "PPOConfig": "f1tenth_h2h.training.ppo",
    "PPOResult": "f1tenth_h2h.training.ppo",
    "finetune_ppo": "f1tenth_h2h.training.ppo",
    "Preset": "f1tenth_h2h.training.pipeline",
    "PRESETS": "f1tenth_h2h.training.pipeline",
    "run_pipeline": "f1tenth_h2h.training.pipeline",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
