"""Find and build agents by name: built-ins, ``"module:Class"`` strings and entry-point plugins.

Third-party agents need no fork: name the class as ``"my_pkg.agents:MyAgent"``, or
declare it in the installing package's ``pyproject.toml``::

    [project.entry-points."f1tenth_h2h.agents"]
    my_agent = "my_pkg.agents:MyAgent"

The env builds agents with standard context kwargs (``track``, ``lidar``,
``control_dt``, ``line``, ``speed_scale``, ``speed_cap``, ``seed``); a factory gets
only those its signature names (all of them if it takes ``**kwargs``), so an agent
declares what it needs by its ``__init__`` parameters.
"""
from __future__ import annotations

import difflib
import importlib
import inspect
from importlib.metadata import entry_points
from typing import Any, Callable

from f1tenth_h2h.errors import AgentError

ENTRY_POINT_GROUP = "f1tenth_h2h.agents"

_REGISTRY: dict[str, Callable[..., Any] | str] = {
    "pure_pursuit": "f1tenth_h2h.agents.pure_pursuit:PurePursuit",
    "lattice": "f1tenth_h2h.agents.lattice:LatticePlanner",
    "follow_the_gap": "f1tenth_h2h.agents.follow_the_gap:FollowTheGap",
    "learned": "f1tenth_h2h.agents.learned:LearnedAgent",
    "ensemble": "f1tenth_h2h.agents.ensemble:EnsembleAgent",
    "end2race": "f1tenth_h2h.agents.end2race:End2RaceAgent",
}


def register_agent(name: str, factory: Callable[..., Any] | str, *, overwrite: bool = False) -> None:
    """Make ``make_agent(name)`` build agents with ``factory`` (a callable or ``"module:attr"``)."""
    if not isinstance(name, str) or not name or ":" in name:
        raise AgentError(f"agent name must be a non-empty string without ':', got {name!r}")
    if not (callable(factory) or (isinstance(factory, str) and ":" in factory)):
        raise AgentError(f"agent factory for {name!r} must be callable or a 'module:attr' string, got {factory!r}")
    if name in _REGISTRY and not overwrite and _REGISTRY[name] != factory:
        raise AgentError(f"agent {name!r} is already registered; pass overwrite=True to replace it")
    _REGISTRY[name] = factory


def _entry_points() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def list_agents() -> list[str]:
    """Names ``make_agent`` accepts: registered ones and installed entry-point plugins."""
    return sorted(set(_REGISTRY) | set(_entry_points()))


def load_object(path: str) -> Any:
    """Import ``"package.module:Attr"`` (``Attr`` may be dotted) and return the attribute."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise AgentError(f"expected 'package.module:Class', got {path!r}")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as err:
        raise AgentError(f"cannot import module {module_name!r} for agent {path!r}: {err}") from err
    except Exception as err:  # noqa: BLE001 - a plugin's own code failed while its module ran
        raise AgentError(f"importing module {module_name!r} for agent {path!r} raised "
                         f"{type(err).__name__}: {err}") from err
    try:
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError as err:
        raise AgentError(f"module {module_name!r} has no attribute {attr!r} (agent {path!r})") from err
    return obj


def _resolve(spec: str) -> Any:
    """The factory behind a name or ``"module:attr"`` string."""
    if ":" in spec:
        return load_object(spec)
    if spec in _REGISTRY:
        factory = _REGISTRY[spec]
        return load_object(factory) if isinstance(factory, str) else factory
    plugins = _entry_points()
    if spec in plugins:
        try:
            return plugins[spec].load()
        except Exception as err:
            raise AgentError(f"agent plugin {spec!r} ({plugins[spec].value}) failed to load: {err}") from err
    known = sorted(set(_REGISTRY) | set(plugins))
    close = difflib.get_close_matches(spec, known, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    raise AgentError(
        f"unknown agent {spec!r}.{hint} Known agents: {', '.join(known)}; "
        "or give a 'package.module:Class' string."
    )


def accepted_kwargs(factory: Callable[..., Any], kwargs: dict[str, Any]) -> dict[str, Any]:
    """The subset of ``kwargs`` that ``factory``'s signature accepts by keyword."""
    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):  # builtins without a signature: pass nothing
        return {}
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        return dict(kwargs)
    names = {p.name for p in params if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)}
    return {k: v for k, v in kwargs.items() if k in names}


def declined_kwargs(spec: Any, names: list[str] | tuple[str, ...]) -> list[str]:
    """Which of ``names`` the agent ``spec`` would not receive (its constructor does not declare them).

    A ready instance declines nothing (it was built already). Used to warn when an
    opponent cannot honour a scenario parameter such as ``speed_scale`` (α_opp).
    """
    if isinstance(spec, str):
        factory = _resolve(spec)
    elif isinstance(spec, type) or (callable(spec) and not hasattr(spec, "act")):
        factory = spec
    else:
        return []
    try:
        inspect.signature(factory)
    except (TypeError, ValueError):
        return list(names)
    accepted = accepted_kwargs(factory, {n: None for n in names})
    return [n for n in names if n not in accepted]


def make_agent(spec: Any, **context: Any) -> Any:
    """Build an agent from a name, ``"module:Class"``, a class/factory, or return an instance.

    Args:
        spec: ``"pure_pursuit"``, ``"follow_the_gap"``, ``"learned"`` (or another
            registered or entry-point name), ``"package.module:Class"``, a class or
            factory callable, or a ready agent (returned as is; ``context`` unused).
        context: keyword arguments; each goes to the factory only if its signature
            accepts it (e.g. ``track``, ``lidar``, ``line``, ``speed_scale``, ``path``).

    Raises:
        AgentError: unknown name (with the known ones and a close match), import
            failure (chained), constructor failure, or a result without ``reset``/``act``.
    """
    if isinstance(spec, str):
        factory = _resolve(spec)
        label = spec
    elif isinstance(spec, type) or (callable(spec) and not hasattr(spec, "act")):
        factory, label = spec, getattr(spec, "__qualname__", repr(spec))
    else:
        factory, label = None, type(spec).__name__
    if factory is None:
        agent = spec
    else:
        if not callable(factory):
            raise AgentError(f"agent {label!r} resolved to {factory!r}, which is not callable")
        try:
            agent = factory(**accepted_kwargs(factory, context))
        except AgentError:
            raise
        except Exception as err:
            raise AgentError(f"building agent {label!r} failed: {type(err).__name__}: {err}") from err
    if not (callable(getattr(agent, "act", None)) and callable(getattr(agent, "reset", None))):
        raise AgentError(f"agent {label!r} gave {type(agent).__name__}, which lacks reset(seed) and act(obs)")
    return agent
