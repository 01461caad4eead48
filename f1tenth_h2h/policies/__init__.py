"""Policies: the End2Race network and its variants, checkpoints, export, SB3 recurrent policies.

Names load on first use, so importing this package does not import torch.
"""
from __future__ import annotations

from f1tenth_h2h._lazy import lazy_attributes

_LAZY = {
    "NetworkConfig": "f1tenth_h2h.policies.network",
    "End2RaceNet": "f1tenth_h2h.policies.network",
    "VARIANTS": "f1tenth_h2h.policies.network",
    "variant_config": "f1tenth_h2h.policies.network",
    "count_parameters": "f1tenth_h2h.policies.network",
    "interpolate_networks": "f1tenth_h2h.policies.network",
    "average_networks": "f1tenth_h2h.policies.network",
    "lerp_parameters_": "f1tenth_h2h.policies.network",
    "save_policy": "f1tenth_h2h.policies.checkpoint",
    "load_policy": "f1tenth_h2h.policies.checkpoint",
    "PolicyRunner": "f1tenth_h2h.policies.runner",
    "load_runner": "f1tenth_h2h.policies.runner",
    "export_torchscript": "f1tenth_h2h.policies.export",
    "export_onnx": "f1tenth_h2h.policies.export",
    "export_policy": "f1tenth_h2h.policies.export",
    "End2RacePolicy": "f1tenth_h2h.policies.sb3_policy",
    "policy_from_network": "f1tenth_h2h.policies.sb3_policy",
    "network_from_policy": "f1tenth_h2h.policies.sb3_policy",
    "load_network_into_policy": "f1tenth_h2h.policies.sb3_policy",
    "recurrent_ppo_from_network": "f1tenth_h2h.policies.sb3_policy",
}

__all__ = sorted(_LAZY)

__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
