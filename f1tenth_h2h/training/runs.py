"""What every training run (BC, PPO) shares: resume checks, its curve file, its device."""
from __future__ import annotations

import csv
import os
from typing import Any, Iterable, Sequence

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.errors import TrainingError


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
