"""PettingZoo-style env module (like ``pettingzoo.butterfly.pistonball_v6``).

``parallel_env()`` gives the ParallelEnv, ``env()`` the AEC version with PettingZoo's
standard wrappers, ``raw_env()`` the unwrapped AEC env.
"""
from __future__ import annotations

import inspect
from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers

from f1tenth_h2h.envs.parallel import H2HParallelEnv


def parallel_env(**kwargs: Any) -> H2HParallelEnv:
    """The head-to-head ParallelEnv; keyword arguments as `H2HParallelEnv`."""
    return H2HParallelEnv(**kwargs)


def raw_env(**kwargs: Any):
    """The AEC view of the ParallelEnv, without wrappers."""
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs: Any):
    """The AEC env with PettingZoo's order-enforcing wrapper."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))


# help(parallel_env) and IDEs show the env's real arguments, not **kwargs
for _factory in (parallel_env, raw_env, env):
    _factory.__signature__ = inspect.signature(H2HParallelEnv).replace(return_annotation=_factory.__annotations__.get("return", inspect.Signature.empty))
parallel_env.__doc__ = f"{parallel_env.__doc__}\n\n{H2HParallelEnv.__doc__}"
