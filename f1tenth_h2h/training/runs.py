"""What every run folder (demonstrations, BC, PPO) shares: its identity and resume check,
its config, its curve file, its device and RNG states."""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Collection, Iterable, Mapping, Sequence, TypeVar

from f1tenth_h2h.atomic import atomic_write, write_json
from f1tenth_h2h.errors import TrainingError

C = TypeVar("C")


@dataclass(frozen=True)
class RunFolder:
    """One run's folder and its identity: the document saying what the run is (config,
    inputs and their fingerprints), and the check that a rerun on the folder is the same run.

    Args:
        path: the folder.
        identity: this call's identity document.
        identity_file: the JSON file in ``path`` that stores the identity.
        what: how the refusal names a stored run that differs, e.g. ``"a BC run with another config"``.
        advice: what to do instead, closing the refusal.
        differences: ``(stored, identity) -> ["what differs", ...]``; empty = the same run.
        error: the error class of the refusal.
    """

    path: Path
    identity: dict[str, Any]
    identity_file: str
    what: str
    advice: str
    differences: Callable[[dict[str, Any], dict[str, Any]], list[str]]
    error: type[Exception] = TrainingError

    def file(self, name: str) -> Path:
        return self.path / name

    def stored_identity(self) -> dict[str, Any] | None:
        """The identity stored in the folder, or None when it holds none yet."""
        path = self.file(self.identity_file)
        return json.loads(path.read_text()) if path.exists() else None

    def check_resume(self, stored: Mapping[str, Any] | None) -> None:
        """Refuse to go on with a folder whose ``stored`` identity is another run's, naming what differs."""
        if stored is None:
            return
        diff = self.differences(dict(stored), self.identity)
        if diff:
            raise self.error(f"{self.path} holds {self.what} ({'; '.join(diff)}); {self.advice}")

    def write_identity(self) -> Path:
        return write_json(self.file(self.identity_file), self.identity)


def config_from_dict(cls: type[C], d: Mapping[str, Any]) -> C:
    """A config dataclass from a dict of its fields; an unknown field is a `TrainingError` naming it."""
    unknown = set(d) - {f.name for f in fields(cls)}
    if unknown:
        raise TrainingError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**d)


def with_defaults(defaults: Mapping[str, Any], stored: Mapping[str, Any] | None) -> dict[str, Any]:
    """A stored config dict with every field it lacks set to ``defaults``'s: a field an older
    version did not write meant its default then, so the run is still the same run."""
    return {**defaults, **(stored or {})}


def config_differences(old: dict[str, Any], new: dict[str, Any], resumable: Iterable[str]) -> list[str]:
    """``"field: old there vs new now"`` for each field of ``new`` that differs and may not change on resume."""
    resumable = set(resumable)
    return [f"{k}: {old.get(k)!r} there vs {v!r} now" for k, v in new.items()
            if k not in resumable and old.get(k) != v]


def write_curve(path: str | os.PathLike, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> None:
    """Rewrite a training curve atomically: ints as they are, other values as exact float reprs."""
    def write(f) -> None:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([r[c] if isinstance(r[c], int) else repr(float(r[c])) for c in columns])

    atomic_write(path, write, mode="w")


def read_curve_rows(path: str | os.PathLike, int_columns: Collection[str]) -> list[dict[str, float]]:
    """The rows of a curve written by `write_curve` (``int_columns`` as ints, floats elsewhere);
    no rows when the file does not exist."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: (int(v) if k in int_columns else float(v)) for k, v in r.items()} for r in rows]


def resolve_device(name: str, owner: str) -> str:
    """``auto`` → ``cuda`` if available else ``cpu``; asking for CUDA without it is a `TrainingError`."""
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise TrainingError(f"{owner}.device={name!r} but CUDA is not available; use 'cpu' or 'auto'")
    return name


def rng_states() -> dict[str, Any]:
    """The global RNG states a training step draws from (python, numpy, torch CPU and CUDA).

    As tensors, lists and numbers only, so a resume file holding them loads with
    ``torch.load(weights_only=True)``.
    """
    import random

    import numpy as np
    import torch

    kind, key, pos, has_gauss, gauss = np.random.get_state()
    version, state, gauss_next = random.getstate()
    return {
        "python": {"version": version, "state": list(state), "gauss_next": gauss_next},
        "numpy": {"kind": kind, "key": torch.from_numpy(key.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "gauss": float(gauss)},
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def set_rng_states(states: dict[str, Any]) -> None:
    """Put back what `rng_states` returned, so the run draws the same numbers as before."""
    import random

    import numpy as np
    import torch

    py, npy = states["python"], states["numpy"]
    random.setstate((py["version"], tuple(py["state"]), py["gauss_next"]))
    np.random.set_state((npy["kind"], npy["key"].numpy().astype(np.uint32), npy["pos"], npy["has_gauss"], npy["gauss"]))
    torch.set_rng_state(states["torch"].cpu())
    if states["cuda"] and torch.cuda.is_available() and len(states["cuda"]) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all([s.cpu() for s in states["cuda"]])
