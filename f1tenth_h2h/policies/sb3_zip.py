"""Read an SB3 model zip without unpickling anything in it.

SB3's own loader (``BaseAlgorithm.load``) unpickles the ``data`` entries it could not
store as JSON (the policy class, the spaces, schedules, and ``policy_kwargs`` holding
Python objects) with cloudpickle, so a crafted zip runs code on load. A policy zip is
what users exchange, so this module reads only what is safe to read:

* ``data`` with ``json.loads``; the pickled ``":serialized:"`` blobs are never decoded,
  only the plain-text fields SB3 writes beside them (module and method names of the
  policy class, ``_shape``/``dtype``/``low``/``high`` of ``Box`` spaces);
* ``policy.pth`` (a state dict) with ``torch.load(weights_only=True)``.

The policy is rebuilt from one of `KNOWN_POLICIES`, imported from the installed
packages (never from the file), with the file's ``policy_kwargs`` if they are plain
JSON. Anything else raises `AgentError` saying why; SB3's own loader stays available
to users who trust the file (``LearnedAgent(path, trust=True)``).
"""
from __future__ import annotations

import importlib
import io
import json
import math
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from f1tenth_h2h.errors import AgentError

KNOWN_POLICIES = {
    ("f1tenth_h2h.policies.sb3_policy", "End2RacePolicy"),
    ("stable_baselines3.common.policies", "ActorCriticPolicy"),
    ("sb3_contrib.common.recurrent.policies", "RecurrentActorCriticPolicy"),
}
"""``(module, class)`` of the policies rebuilt without unpickling: this package's End2Race
policy, SB3 PPO's ``MlpPolicy`` and sb3-contrib RecurrentPPO's ``MlpLstmPolicy``."""

TRUST_HINT = ("SB3's own loader would unpickle it, which runs any Python code stored in the file; "
              "pass trust=True only for a file you trust")

_METHOD = re.compile(r"<function ([A-Za-z_][\w.]*)\.\w+ at ")


def read_sb3_policy(path: str | Path, device: str = "cpu") -> Any:
    """The SB3 policy stored in the zip at ``path``, rebuilt without unpickling (eval mode).

    Raises:
        AgentError: the file is not an SB3 zip, or it needs unpickling to be read (a policy
            class outside `KNOWN_POLICIES`, pickled ``policy_kwargs``, a non-``Box`` space,
            or a ``policy.pth`` that is not a plain state dict); the message says which.
    """
    import torch

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
            weights = archive.read("policy.pth")
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise AgentError(f"{path} is not an SB3 model zip ({type(err).__name__}: {err})") from err
    if not isinstance(data, dict):
        raise AgentError(f"{path} is not an SB3 model zip: its 'data' entry is {type(data).__name__}, not a JSON object")
    cls = _policy_class(path, data.get("policy_class"))
    kwargs = data.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict) or ":serialized:" in kwargs:
        kinds = sorted(k for k, v in kwargs.items() if not k.startswith(":")) if isinstance(kwargs, dict) else []
        raise AgentError(f"{path}: its policy_kwargs ({', '.join(kinds) or '?'}) are stored pickled, so they cannot "
                         f"be read safely; {TRUST_HINT}")
    obs_space = _box(path, "observation_space", data.get("observation_space"), bounds=False)
    action_space = _box(path, "action_space", data.get("action_space"), bounds=True)
    if data.get("use_sde"):
        kwargs = {**kwargs, "use_sde": True}
    from f1tenth_h2h.policies.checkpoint import load_error_text

    try:
        state = torch.load(io.BytesIO(weights), map_location=device, weights_only=True)
    except Exception as err:  # noqa: BLE001 - the unpickler refused: say so, whatever it raised
        raise AgentError(f"{path}: policy.pth is not a plain state dict (weights_only loading refused it: "
                         f"{load_error_text(err)}); {TRUST_HINT}") from err
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise AgentError(f"{path}: policy.pth holds {type(state).__name__}, not a state dict of tensors")
    try:
        policy = cls(obs_space, action_space, lambda _: 0.0, **kwargs)
        policy.load_state_dict(state)
    except Exception as err:  # noqa: BLE001 - wrong kwargs or weights: one clear error
        raise AgentError(f"{path}: cannot rebuild its {cls.__name__} from the stored policy_kwargs and weights: "
                         f"{type(err).__name__}: {err}") from err
    policy.to(device)
    policy.set_training_mode(False)
    return policy


def _policy_class(path: Path, entry: Any) -> type:
    """The allowed policy class named by the plain-text fields of ``data["policy_class"]``."""
    if not isinstance(entry, dict):
        raise AgentError(f"{path}: 'data' has no readable policy_class entry")
    module = entry.get("__module__")
    names = {m.group(1) for v in entry.values() if isinstance(v, str) for m in [_METHOD.match(v)] if m}
    if not isinstance(module, str) or len(names) != 1:
        raise AgentError(f"{path}: cannot tell its policy class from the plain-text fields "
                         f"(module {module!r}, methods of {sorted(names)}); {TRUST_HINT}")
    name = names.pop()
    if (module, name) not in KNOWN_POLICIES:
        known = ", ".join(f"{m}.{c}" for m, c in sorted(KNOWN_POLICIES))
        raise AgentError(f"{path}: policy class {module}.{name} is not one this package rebuilds without "
                         f"unpickling (known: {known}); {TRUST_HINT}")
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as err:
        raise AgentError(f"{path}: its policy class {module}.{name} needs a package that is not installed: {err}") from err


def _box(path: Path, key: str, entry: Any, bounds: bool):
    """A ``gymnasium.spaces.Box`` from the plain-text fields SB3 writes beside the pickled space.

    The observation bounds do not enter a policy's forward pass (``bounds=False``: unbounded);
    the action bounds clip actions, so they must be read in full.
    """
    from gymnasium import spaces

    if not isinstance(entry, dict) or "Box" not in str(entry.get(":type:", "")):
        kind = entry.get(":type:") if isinstance(entry, dict) else type(entry).__name__
        raise AgentError(f"{path}: its {key} is {kind}; only flat Box spaces are read without unpickling; {TRUST_HINT}")
    try:
        shape = entry["_shape"]
        shape = tuple(int(n) for n in (json.loads(shape) if isinstance(shape, str) else shape))
        dtype = np.dtype(entry["dtype"])
    except (KeyError, TypeError, ValueError) as err:
        raise AgentError(f"{path}: the {key} fields _shape/dtype are unreadable ({err})") from err
    if len(shape) != 1:
        raise AgentError(f"{path}: its {key} has shape {shape}; only flat (1-D) Box spaces are read without "
                         f"unpickling; {TRUST_HINT}")
    if not bounds:
        return spaces.Box(-np.inf, np.inf, shape, dtype)
    low, high = (_numbers(path, key, name, entry.get(name), shape[0]) for name in ("low", "high"))
    return spaces.Box(low.astype(dtype), high.astype(dtype), shape, dtype)


def _numbers(path: Path, key: str, name: str, text: Any, n: int) -> np.ndarray:
    """A 1-D array printed by numpy (``"[-0.4189 -5.    ]"``), checked for its length."""
    try:
        values = [float(v) for v in (text if isinstance(text, list) else str(text).strip().strip("[]").split())]
    except ValueError as err:
        raise AgentError(f"{path}: {key}.{name} = {text!r} is not a list of numbers") from err
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise AgentError(f"{path}: {key}.{name} = {text!r} is not {n} finite numbers")
    return np.array(values)
