"""The driving protocol every agent follows, action checks, and a fault-catching wrapper.

An agent is anything with ``reset(seed=None)`` and ``act(obs) -> (steer, speed)``
(see :mod:`f1tenth_h2h.observations` for ``obs``). It may add a batched path,
``act_batch(obs_batch) -> (K, 2)``, and set ``batched = True``. Actions are
``(steer [rad], speed [m/s])`` within ``±STEER_LIMIT`` and ``[SPEED_MIN, SPEED_MAX]``.
"""
from __future__ import annotations

import math
import time
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from f1tenth_h2h.errors import AgentError

from f1tenth_h2h.limits import ACTION_HIGH, ACTION_LOW, SPEED_MAX, SPEED_MIN, STEER_LIMIT  # noqa: F401 (re-exported)
from f1tenth_h2h.sim.params import VehicleParams

_CAR = VehicleParams()
WHEELBASE = round(_CAR.lf + _CAR.lr, 2)
"""Wheelbase the map-based agents steer with, m: the car's ``lf + lr`` (0.3302 m) to the
centimetre, 0.33 m as the F1TENTH stack's Pure Pursuit has it."""
HALF_WIDTH = _CAR.width / 2
"""Half the car's width, m (0.155 m)."""

DEFAULT_STEP_TIMEOUT = 10.0
"""Seconds one opponent call (a step of one world, or of all worlds sharing a batched
agent) may take before its episode ends as ``opponent_fault: timeout``. Generous: the
slowest built-in opponent, the lattice planner batched over 40 worlds, takes about 0.1 s
(1.5 s at worst seen, on two busy cores)."""

_CALL_CLOCK: Any = None
"""In an evaluation worker, a shared ``multiprocessing.Value('d')`` that holds the
``time.monotonic()`` start of the timed opponent call in progress (0 when none), so the
parent can kill a worker whose opponent never returns (see `set_call_clock`)."""

_NAMES = ("steer", "speed")
_TOLERANCE = 1e-5  # float32 rounding of the limits (np.float32(0.4189) > 0.4189) is not a fault


@runtime_checkable
class Agent(Protocol):
    """Something that drives one car: ``reset`` once per episode, then ``act`` every step."""

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (clear recurrent state, reseed any randomness)."""

    def act(self, obs: dict) -> tuple[float, float] | np.ndarray:
        """Return ``(steer [rad], speed [m/s])`` for one per-car observation dict."""


def resolve_reference(track: Any, line: str, reference: Any, who: str) -> Any:
    """The reference line a map-based agent follows: ``reference`` if given, else the track's ``line``."""
    if reference is not None:
        return reference
    if track is None:
        raise AgentError(f"{who} needs a track (and a line name) or a reference line")
    try:
        return track.reference_line(line)
    except KeyError as err:
        raise AgentError(f"{who}: {err.args[0]}") from err


def agent_name(agent: Any) -> str:
    """A short human name for an agent (its ``name`` attribute, else its class name)."""
    name = getattr(agent, "name", None)
    return name if isinstance(name, str) and name else type(agent).__name__


def act_batch(agent: Agent, obs_batch: dict) -> np.ndarray:
    """``(K, 2)`` actions for a batched observation dict, via the agent's batched path or a loop."""
    if getattr(agent, "batched", False) and hasattr(agent, "act_batch"):
        return np.asarray(agent.act_batch(obs_batch), dtype=np.float64)
    k = len(obs_batch["scan"])
    rows = [agent.act({key: value[i] for key, value in obs_batch.items()}) for i in range(k)]
    return np.asarray(rows, dtype=np.float64).reshape(k, 2)


def _check(action: Any, source: str) -> tuple[np.ndarray | None, str | None]:
    """The action as float64 ``(2,)`` and ``None``, or ``None`` and what is wrong with it."""
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        return None, f"{source} returned {action!r}, which is not a numeric (steer, speed) pair"
    if arr.shape != (2,):
        return None, f"{source} returned an action of shape {arr.shape}; expected (2,) = (steer, speed)"
    for i, name in enumerate(_NAMES):
        if not math.isfinite(arr[i]):
            return None, f"{source} returned {name}={arr[i]} (not finite)"
    for i, name in enumerate(_NAMES):
        lo, hi = ACTION_LOW[i], ACTION_HIGH[i]
        if not lo - _TOLERANCE <= arr[i] <= hi + _TOLERANCE:
            return None, f"{source} returned {name}={arr[i]:.6g}, outside the allowed range [{lo}, {hi}]"
    return np.clip(arr, ACTION_LOW, ACTION_HIGH), None


def validate_action(action: Any, *, source: str = "agent") -> np.ndarray:
    """Check one action and return it as float64 ``(2,)`` (clipped by at most float rounding).

    Raises:
        AgentError: naming ``source`` and the problem: not a numeric pair, wrong
            shape, NaN/inf, or which element is out of range (value and range).
    """
    arr, problem = _check(action, source)
    if problem is not None:
        raise AgentError(problem)
    return arr


def clip_action(action: Any) -> np.ndarray:
    """Clip an action (or ``(K, 2)`` actions) into the limits; NaN becomes 0 (no raise)."""
    arr = np.nan_to_num(np.asarray(action, dtype=np.float64), nan=0.0)
    return np.clip(arr, ACTION_LOW, ACTION_HIGH)


def set_call_clock(clock: Any) -> None:
    """Publish the start of every timed `SafeAgent` call in ``clock`` (``.value``; ``None`` = off)."""
    global _CALL_CLOCK
    _CALL_CLOCK = clock


def check_step_timeout(value: Any, name: str = "step_timeout") -> float | None:
    """``value`` as a positive finite number of seconds, or ``None`` (no limit)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise AgentError(f"{name} must be a positive number of seconds or None, got {value!r}")
    return float(value)


class SafeAgent:
    """Runs an agent so that its failures become a fault description instead of a crash.

    Used by the envs and evaluation for opponents: a fault ends that episode as
    ``opponent_fault`` while the run goes on. On a fault the returned action is
    ``FALLBACK`` (straight, stop).

    Args:
        agent: any :class:`Agent`.
        role: who the agent is, used in fault messages (``"opponent"``).
        step_timeout: seconds one ``act``/``act_batch`` call may take; a slower call is a
            fault starting ``"timeout:"``. The first call is not timed (it may compile
            kernels). ``None`` = no limit. A call that never returns cannot be stopped in
            this process; the ``"process"`` evaluation backend kills its worker.
    """

    FALLBACK = np.array([0.0, 0.0])

    def __init__(self, agent: Agent, role: str = "opponent", step_timeout: float | None = None) -> None:
        self.agent = agent
        self.source = f"{role} agent {agent_name(agent)}"
        self.step_timeout = check_step_timeout(step_timeout)
        self._warm = False

    def _timed(self, call: Callable[[], Any]) -> tuple[Any, str | None]:
        """``call()``'s result and a timeout fault if it ran past `step_timeout` (exceptions pass)."""
        timed = self.step_timeout is not None and self._warm
        self._warm = True
        clock = _CALL_CLOCK if timed else None
        start = time.perf_counter()
        if clock is not None:
            clock.value = time.monotonic()
        try:
            out = call()
        finally:
            if clock is not None:
                clock.value = 0.0
        took = time.perf_counter() - start
        if timed and took > self.step_timeout:
            return out, f"timeout: {self.source} took {took:.3g} s for one step; the limit is {self.step_timeout:g} s"
        return out, None

    def reset(self, seed: int | None = None) -> str | None:
        """Reset the wrapped agent; return a fault description if it raised."""
        try:
            self.agent.reset(seed=seed)
        except Exception as err:  # noqa: BLE001 - any agent failure is a fault, by design
            return f"{self.source} raised {type(err).__name__} in reset: {err}"
        return None

    def act(self, obs: dict) -> tuple[np.ndarray, str | None]:
        """``(action (2,), fault)``; ``fault`` is ``None`` when the agent behaved."""
        try:
            raw, late = self._timed(lambda: self.agent.act(obs))
        except Exception as err:  # noqa: BLE001
            return self.FALLBACK.copy(), f"{self.source} raised {type(err).__name__}: {err}"
        if late is not None:
            return self.FALLBACK.copy(), late
        arr, problem = _check(raw, self.source)
        if problem is not None:
            return self.FALLBACK.copy(), problem
        return arr, None

    def act_batch(self, obs_batch: dict) -> tuple[np.ndarray, list[str | None]]:
        """``(actions (K, 2), faults (K,))``; an exception in a batched call faults every world."""
        k = len(obs_batch["scan"])
        if not (getattr(self.agent, "batched", False) and hasattr(self.agent, "act_batch")):
            pairs = [self.act({key: value[i] for key, value in obs_batch.items()}) for i in range(k)]
            return np.array([a for a, _ in pairs]).reshape(k, 2), [f for _, f in pairs]
        actions = np.tile(self.FALLBACK, (k, 1))
        try:
            raw, late = self._timed(lambda: self.agent.act_batch(obs_batch))
            raw = np.asarray(raw, dtype=np.float64)
        except Exception as err:  # noqa: BLE001
            return actions, [f"{self.source} raised {type(err).__name__}: {err}"] * k
        if late is not None:
            return actions, [late] * k
        if raw.shape != (k, 2):
            return actions, [f"{self.source} returned batched actions of shape {raw.shape}; expected ({k}, 2)"] * k
        # vectorised check; only rows that fail get the (slow) per-row description
        ok = np.isfinite(raw).all(axis=1)
        ok &= ((raw >= ACTION_LOW - _TOLERANCE) & (raw <= ACTION_HIGH + _TOLERANCE)).all(axis=1)
        actions[ok] = np.clip(raw[ok], ACTION_LOW, ACTION_HIGH)
        faults: list[str | None] = [None] * k
        for i in np.flatnonzero(~ok):
            faults[i] = _check(raw[i], self.source)[1]
        return actions, faults
