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
