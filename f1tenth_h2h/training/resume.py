"""What a resumed training run must share with the run it continues."""
from __future__ import annotations

from typing import Any, Iterable


def config_differences(old: dict[str, Any], new: dict[str, Any], resumable: Iterable[str]) -> list[str]:
    """``"field: old there vs new now"`` for each field of ``new`` that differs and may not change on resume."""
    resumable = set(resumable)
    return [f"{k}: {old.get(k)!r} there vs {v!r} now" for k, v in new.items()
            if k not in resumable and old.get(k) != v]
