"""Head-to-head environments: PettingZoo ParallelEnv, gymnasium env, SB3 VecEnv.

Names load on first use, so importing `f1tenth_h2h.envs` (or its spaces module
`f1tenth_h2h.envs.observations`) does not pull in the simulator, PettingZoo or Stable-Baselines3.
"""
from __future__ import annotations

from f1tenth_h2h._lazy import lazy_attributes

ENV_ID = "f1tenth_h2h/H2H-v0"

_LAZY = {
    "env": "f1tenth_h2h.envs.h2h_v0",
    "parallel_env": "f1tenth_h2h.envs.h2h_v0",
    "raw_env": "f1tenth_h2h.envs.h2h_v0",
    "H2HParallelEnv": "f1tenth_h2h.envs.parallel",
    "H2HEnv": "f1tenth_h2h.envs.single",
    "H2HVecEnv": "f1tenth_h2h.envs.vec_env",
    "ShardedVecEnv": "f1tenth_h2h.envs.sharded_vec_env",
    "RewardConfig": "f1tenth_h2h.envs.rewards",
}

__all__ = ["ENV_ID", *_LAZY]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
