"""`AgentSpec`: a picklable, fingerprinted recipe for an agent (a name or class and its kwargs).

Evaluation, timed trials, the report's cell cache and the command line all take one;
worker processes rebuild the agent from it, and its fingerprint (name, kwargs, the bytes
of any file the kwargs name) is what a cached result depends on.
"""
from __future__ import annotations

import importlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.fingerprints import jsonable, sha256_file

POLICY_SUFFIXES = (".ckpt", ".pt", ".onnx", ".zip")
"""File name endings that `AgentSpec.from_text` reads as a policy for the ``learned`` agent."""
_HASHED_FILE_LIMIT = 2 << 30  # larger files are fingerprinted by size and mtime only


@dataclass(frozen=True)
class AgentSpec:
    """A picklable recipe for an agent, usable wherever an agent spec is (evaluate, timed_trial).

    Args:
        agent: a `make_agent` name (``"lattice"``, ``"learned"``, …) or ``"module:Class"``.
        kwargs: constructor arguments, e.g. ``{"path": "runs/bc/policy.ckpt"}``; they win over
            the context the environment passes (track, lidar, …).
        imports: modules imported before building it (also in worker processes), e.g. one that
            registers an agent with `f1tenth_h2h.agents.register_agent`.
    """

    agent: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    imports: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        agent = self.agent
        if isinstance(agent, type):
            agent = f"{agent.__module__}:{agent.__qualname__}"
        if not isinstance(agent, str) or not agent:
            raise AgentError(f"AgentSpec.agent: expected an agent name or 'module:Class' string, got {agent!r}")
        if not isinstance(self.kwargs, Mapping):
            raise AgentError(f"AgentSpec.kwargs: expected a mapping, got {type(self.kwargs).__name__}")
        kwargs = {str(k): os.fspath(v) if isinstance(v, os.PathLike) else v for k, v in self.kwargs.items()}
        object.__setattr__(self, "agent", agent)
        object.__setattr__(self, "kwargs", kwargs)
        object.__setattr__(self, "imports", tuple(self.imports))

    @classmethod
    def coerce(cls, spec: Any) -> "AgentSpec":
        """From an `AgentSpec`, a name, a class, ``(name, kwargs)`` or ``{"agent": …, "kwargs": …}``."""
        if isinstance(spec, cls):
            return spec
        if isinstance(spec, (str, type)):
            return cls(spec)
        if isinstance(spec, tuple) and len(spec) == 2 and isinstance(spec[1], Mapping):
            return cls(spec[0], spec[1])
        if isinstance(spec, Mapping) and "agent" in spec:
            extra = set(spec) - {"agent", "kwargs", "imports"}
            if extra:
                raise AgentError(f"agent spec {dict(spec)!r}: unknown keys {sorted(extra)}")
            return cls(spec["agent"], spec.get("kwargs", {}), tuple(spec.get("imports", ())))
        raise AgentError(f"cannot make an AgentSpec from {spec!r}: give a name, (name, kwargs) or an AgentSpec")

    @classmethod
    def from_text(cls, text: str, kwargs: Mapping[str, Any] | None = None) -> "AgentSpec":
        """From a command-line word: a policy file (``.ckpt``, ``.pt``, ``.onnx``, ``.zip`` or any
        existing file) drives the ``learned`` agent on that file; anything else is an agent name
        or ``"module:Class"``. ``kwargs`` are constructor arguments (``--ego-arg k=v``)."""
        if not isinstance(text, str) or not text:
            raise AgentError(f"agent: expected a name, 'module:Class' or a policy file, got {text!r}")
        kwargs = dict(kwargs or {})
        if text.lower().endswith(POLICY_SUFFIXES) or (":" not in text and os.path.isfile(text)):
            if "path" in kwargs:
                raise AgentError(f"agent {text!r} is a policy file, so it sets path; drop path={kwargs['path']!r}")
            return cls("learned", {"path": text, **kwargs})
        return cls(text, kwargs)

    def __call__(self, **context: Any) -> Any:
        """Build the agent (`make_agent` calls a spec like a factory, with the env's context)."""
        from f1tenth_h2h.agents import make_agent

        for module in self.imports:
            importlib.import_module(module)
        return make_agent(self.agent, **{**context, **self.kwargs})

    def fingerprint(self) -> dict[str, Any]:
        """What results depend on: name, kwargs, imports and the content of files named in kwargs."""
        files = {k: _file_digest(v) for k, v in self.kwargs.items() if isinstance(v, str) and os.path.isfile(v)}
        return {"agent": self.agent, "kwargs": jsonable(dict(self.kwargs)), "imports": list(self.imports),
                "files": files}

    @property
    def slug(self) -> str:
        name = self.agent.rpartition(":")[2] or self.agent
        path = self.kwargs.get("path")
        return slugify(f"{name}-{Path(path).stem}" if isinstance(path, str) else name)


def _file_digest(path: str) -> str:
    st = os.stat(path)
    if st.st_size > _HASHED_FILE_LIMIT:
        return f"size={st.st_size},mtime={st.st_mtime_ns}"
    return "sha256:" + sha256_file(path)


def slugify(text: str) -> str:
    """A file-name-safe version of a label or scenario id."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "_"
