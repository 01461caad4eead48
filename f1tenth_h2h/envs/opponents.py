"""Building and running the opponent a scenario asks for, fault-tolerant and batched.

A scenario names its opponent (``"pure_pursuit"``, ``"follow_the_gap"``, a plugin
spec) with a reference line, a speed scale and an optional speed cap. Agents are
built once per distinct configuration and reused; worlds sharing one are driven by a
single batched call. A faulty agent (raises, NaN, wrong shape, out of range) is
reported per world instead of crashing the run.
"""
from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from f1tenth_h2h.agents import SafeAgent, make_agent
from f1tenth_h2h.agents.base import DEFAULT_STEP_TIMEOUT, check_step_timeout
from f1tenth_h2h.agents.context import agent_context
from f1tenth_h2h.agents.registry import declined_kwargs
from f1tenth_h2h.errors import AgentError, ScenarioParameterWarning
from f1tenth_h2h.observations import select

_WARNED: set[tuple[str, str]] = set()
"""(agent, parameter) pairs already warned about in this process: each is said once."""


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
        opponent: an agent spec (name, ``"module:Class"``, class or factory) driving the
            opponent in every scenario instead of the one the scenario names; the
            scenario's line, α_opp and speed cap still go to it.
        opponent_kwargs: extra constructor arguments for the opponent (they win over
            the scenario's).
    """

    def __init__(self, track, sim_config, opponent: Any = None, opponent_kwargs: dict | None = None, *,
                 step_timeout: float | None = DEFAULT_STEP_TIMEOUT) -> None:
        if opponent is not None and not isinstance(opponent, str) and not callable(opponent):
            raise AgentError(f"opponent: expected an agent name, 'module:Class' string, class or factory, "
                             f"got {type(opponent).__name__}")
        if opponent_kwargs is not None and not isinstance(opponent_kwargs, dict):
            raise AgentError(f"opponent_kwargs: expected a dict of constructor arguments, got "
                             f"{type(opponent_kwargs).__name__}")
        self.track = track
        self.sim_config = sim_config
        self.step_timeout = check_step_timeout(step_timeout)
        self.opponent = opponent
        self.opponent_kwargs = dict(opponent_kwargs or {})
        self._shared: dict[tuple, Any] = {}
        self._own: dict[tuple, Any] = {}
        self._pending: dict[int, str] = {}

    def spec_for(self, scenario) -> Any:
        """The agent spec driving the opponent of ``scenario`` (the override, else the scenario's)."""
        return self.opponent if self.opponent is not None else scenario.opponent

    def _build(self, scenario):
        spec = self.spec_for(scenario)
        warn_unhonoured(spec, scenario, given=self.opponent_kwargs)
        context = agent_context(self.track, self.sim_config, line=scenario.r_opp, speed_scale=scenario.alpha_opp,
                                speed_cap=scenario.opponent_speed_cap, seed=scenario.seed)
        agent = make_agent(spec, **{**context, **self.opponent_kwargs})
        return SafeAgent(agent, role="opponent", step_timeout=self.step_timeout)

    def agent_for(self, scenario, world: int = 0):
        """The (cached, fault-wrapped) opponent agent of ``world`` running ``scenario``.

        An opponent whose constructor raises becomes an `UnbuiltOpponent`: its scenarios end
        as ``opponent_fault`` at their first step, and the other worlds run on.
        """
        key = (spec_label(self.spec_for(scenario)), *opponent_key(scenario)[1:])
        if key in self._shared:
            return self._shared[key]
        if (key, world) not in self._own:
            try:
                agent = self._build(scenario)
            except AgentError as err:  # make_agent wraps every constructor failure in AgentError
                self._shared[key] = UnbuiltOpponent(self.spec_for(scenario), err)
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
def spec_label(spec: Any) -> str:
    """An agent spec as text: the name itself, or `module:qualname` of a class or factory."""
    if isinstance(spec, str):
        return spec
    return f"{getattr(spec, '__module__', '')}:{getattr(spec, '__qualname__', type(spec).__name__)}"


def warn_unhonoured(spec: Any, scenario, given: dict | None = None) -> list[str]:
    """Warn (once per agent and parameter) when the opponent ``spec`` cannot honour the
    scenario's α_opp or speed cap, because its constructor does not declare ``speed_scale``
    / ``speed_cap``; returns the parameters it cannot honour.

    Per-α results of such an opponent are all the same opponent, whatever they say.
    """
    wanted = []
    if abs(float(scenario.alpha_opp) - 1.0) > 1e-12:
        wanted.append("speed_scale")
    if scenario.opponent_speed_cap is not None:
        wanted.append("speed_cap")
    wanted = [w for w in wanted if w not in (given or {})]
    if not wanted:
        return []
    declined = declined_kwargs(spec, wanted)
    label = spec_label(spec)
    for name in declined:
        if (label, name) in _WARNED:
            continue
        _WARNED.add((label, name))
        what = f"alpha_opp={scenario.alpha_opp}" if name == "speed_scale" else f"opponent_speed_cap={scenario.opponent_speed_cap}"
        warnings.warn(
            f"opponent {label!r} does not declare a {name!r} constructor argument, so it ignores the "
            f"scenarios' {what} (and every other value of it): results broken down by that field compare "
            f"the same opponent. Add `{name}` to its __init__ to honour it.",
            ScenarioParameterWarning, stacklevel=4,
        )
    return declined
