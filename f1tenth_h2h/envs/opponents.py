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

from f1tenth_h2h.agents.base import DEFAULT_STEP_TIMEOUT, check_step_timeout
from f1tenth_h2h.envs.observations import select


def opponent_key(scenario) -> tuple:
    """What makes two scenarios' opponents the same agent."""
    return (scenario.opponent, scenario.r_opp, float(scenario.alpha_opp), scenario.opponent_speed_cap)


class OpponentPool:
    """Opponent agents for the scenarios running in N worlds.

    A batched, stateless agent (``batched = True``: Pure Pursuit, Follow-the-Gap, the
    lattice expert) is built once per configuration and drives all worlds that share it
    in one call; any other agent (``recurrent = True`` policies, plugins) gets its own
    instance per world, so its memory never mixes two worlds' episodes, which start and
    end at different times under auto-reset.

    Args:
        track: the env's track (passed to agent constructors that take ``track``).
        sim_config: the simulator's config (its LiDAR, for agents that take ``lidar``).
        step_timeout: seconds one opponent call may take before that episode ends as
            ``opponent_fault`` ``"timeout: ..."`` (`SafeAgent`); ``None`` = no limit.
    """

    def __init__(self, track, sim_config, step_timeout: float | None = DEFAULT_STEP_TIMEOUT) -> None:
        self.track = track
        self.sim_config = sim_config
        self.step_timeout = check_step_timeout(step_timeout)
        self._shared: dict[tuple, Any] = {}
        self._own: dict[tuple, Any] = {}
        self._pending: dict[int, str] = {}

    def _build(self, scenario):
        from f1tenth_h2h.agents import SafeAgent, make_agent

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
        return SafeAgent(agent, role="opponent", step_timeout=self.step_timeout)

    def agent_for(self, scenario, world: int = 0):
        """The (cached, fault-wrapped) opponent agent of ``world`` running ``scenario``.

        An opponent whose constructor raises becomes an `UnbuiltOpponent`: its scenarios end
        as ``opponent_fault`` at their first step, and the other worlds run on.
        """
        from f1tenth_h2h.errors import AgentError

        key = opponent_key(scenario)
        if key in self._shared:
            return self._shared[key]
        if (key, world) not in self._own:
            try:
                agent = self._build(scenario)
            except AgentError as err:  # make_agent wraps every constructor failure in AgentError
                self._shared[key] = UnbuiltOpponent(scenario.opponent, err)
                return self._shared[key]
            if getattr(agent.agent, "batched", False) and not getattr(agent.agent, "recurrent", False):
                self._shared[key] = agent
                return agent
            self._own[(key, world)] = agent
        return self._own[(key, world)]

    def reset(self, scenario, world: int = 0, seed: int | None = None) -> str | None:
        """Reset ``world``'s opponent for a new episode; a failure is reported at its next `act`."""
        fault = self.agent_for(scenario, world).reset(seed)
        if fault is not None:
            self._pending[world] = fault
        else:
            self._pending.pop(world, None)
        return fault

    def act(self, scenarios: list, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, list[str | None]]:
        """Actions ``(N, 2)`` and per-world fault descriptions for the opponents.

        ``obs`` is the opponents' batched observation dict (leading dim N); worlds
        that share one batched agent are driven in one call.
        """
        n = len(scenarios)
        actions = np.zeros((n, 2))
        faults: list[str | None] = [None] * n
        groups: dict[int, tuple[Any, list[int]]] = {}
        for w, sc in enumerate(scenarios):
            agent = self.agent_for(sc, w)
            groups.setdefault(id(agent), (agent, []))[1].append(w)
        for agent, worlds in groups.values():
            idx = np.asarray(worlds)
            acts, errs = agent.act_batch(select(obs, idx))
            actions[idx] = acts
            for w, e in zip(worlds, errs):
                faults[w] = self._pending.pop(w, None) or e
        return actions, faults


class UnbuiltOpponent:
    """Stands in for an opponent whose constructor raised: every call reports that as a fault.

    Behaves as a `SafeAgent` (``reset`` and ``act_batch`` return fault descriptions), so the
    scenarios that asked for it end as ``opponent_fault`` while those of other opponents,
    in the same batch of worlds, are unaffected.
    """

    FALLBACK = np.array([0.0, 0.0])

    def __init__(self, spec: Any, error: BaseException) -> None:
        self.agent = None
        self.fault = f"opponent agent {spec!r} could not be built: {error}"

    def reset(self, seed: int | None = None) -> str:
        return self.fault

    def act_batch(self, obs_batch: dict) -> tuple[np.ndarray, list[str]]:
        k = len(obs_batch["scan"])
        return np.tile(self.FALLBACK, (k, 1)), [self.fault] * k
