"""Building and running the opponent a scenario asks for, fault-tolerant and batched.

A scenario names its opponent (``"pure_pursuit"``, ``"follow_the_gap"``, a plugin
spec) with a reference line, a speed scale and an optional speed cap. Agents are
built once per distinct configuration and reused; worlds sharing one are driven by a
single batched call. A faulty agent (raises, NaN, wrong shape, out of range) is
reported per world instead of crashing the run.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from f1tenth_h2h.envs.observations import select


def opponent_key(scenario) -> tuple:
    """What makes two scenarios' opponents the same agent."""
    return (scenario.opponent, scenario.r_opp, float(scenario.alpha_opp), scenario.opponent_speed_cap)


class OpponentPool:
    """Opponent agents for the scenarios running in N worlds.

    Args:
        track: the env's track (passed to agent constructors that take ``track``).
        sim_config: the simulator's config (its LiDAR, for agents that take ``lidar``).
    """

    def __init__(self, track, sim_config) -> None:
        self.track = track
        self.sim_config = sim_config
        self._agents: dict[tuple, Any] = {}

    def agent_for(self, scenario):
        """The (cached, fault-wrapped) agent for a scenario's opponent."""
        from f1tenth_h2h.agents import SafeAgent, make_agent

        key = opponent_key(scenario)
        if key not in self._agents:
            agent = make_agent(
                scenario.opponent,
                track=self.track,
                lidar=self.sim_config.lidar,
                beam_stride=self.sim_config.beam_stride,
                control_dt=self.sim_config.control_dt,
                line=scenario.r_opp,
                speed_scale=scenario.alpha_opp,
                speed_cap=scenario.opponent_speed_cap,
                seed=scenario.seed,
            )
            self._agents[key] = SafeAgent(agent, role="opponent")
        return self._agents[key]

    def reset(self, scenario, seed: int | None = None) -> None:
        """Reset the scenario's opponent agent at the start of an episode."""
        self.agent_for(scenario).reset(seed)

    def act(self, scenarios: list, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, list[str | None]]:
        """Actions ``(N, 2)`` and per-world fault descriptions for the opponents.

        ``obs`` is the opponents' batched observation dict (leading dim N); worlds
        whose scenario shares an opponent configuration are driven in one batch call.
        """
        n = len(scenarios)
        actions = np.zeros((n, 2))
        faults: list[str | None] = [None] * n
        groups: dict[tuple, list[int]] = {}
        for w, sc in enumerate(scenarios):
            groups.setdefault(opponent_key(sc), []).append(w)
        for key, worlds in groups.items():
            agent = self.agent_for(scenarios[worlds[0]])
            idx = np.asarray(worlds)
            acts, errs = agent.act_batch(select(obs, idx))
            actions[idx] = acts
            for w, e in zip(worlds, errs):
                faults[w] = e
        return actions, faults
