"""Head-to-head environments: PettingZoo ParallelEnv, gymnasium env, SB3 VecEnv."""
from __future__ import annotations

from f1tenth_h2h.envs.h2h_v0 import env, parallel_env, raw_env
from f1tenth_h2h.envs.parallel import H2HParallelEnv
from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.envs.single import H2HEnv

ENV_ID = "f1tenth_h2h/H2H-v0"

__all__ = ["ENV_ID", "H2HEnv", "H2HParallelEnv", "RewardConfig", "env", "parallel_env", "raw_env", "H2HVecEnv"]


def __getattr__(name: str):
    if name == "H2HVecEnv":  # imports stable-baselines3, so only on demand
        from f1tenth_h2h.envs.vec_env import H2HVecEnv

        return H2HVecEnv
    raise AttributeError(name)
