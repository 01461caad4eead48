"""Everything that drives a car: the protocol, built-in agents and plugin loading.

Importing this package loads neither torch nor stable-baselines3; the built-in agent
classes are imported on first use.
"""
from __future__ import annotations

from f1tenth_h2h._lazy import lazy_attributes
from f1tenth_h2h.agents.base import (
    Agent,
    SafeAgent,
    act_batch,
    clip_action,
    validate_action,
)
from f1tenth_h2h.observations import beam_angles, obs_to_vector
from f1tenth_h2h.agents.registry import list_agents, make_agent, register_agent

__all__ = [
    "Agent",
    "EnsembleAgent",
    "FollowTheGap",
    "LearnedAgent",
    "PurePursuit",
    "SafeAgent",
    "act_batch",
    "beam_angles",
    "check_agent",
    "clip_action",
    "list_agents",
    "make_agent",
    "obs_to_vector",
    "register_agent",
    "validate_action",
]

_LAZY = {
    "PurePursuit": "f1tenth_h2h.agents.pure_pursuit",
    "FollowTheGap": "f1tenth_h2h.agents.follow_the_gap",
    "LearnedAgent": "f1tenth_h2h.agents.learned",
    "EnsembleAgent": "f1tenth_h2h.agents.ensemble",
    "check_agent": "f1tenth_h2h.agents.checks",
}


# built-in agents import on first use (FollowTheGap pulls in numba)
__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
