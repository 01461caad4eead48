"""Aggregate metrics over episode records, and writing them as CSV / Markdown."""
from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from f1tenth_h2h.atomic import atomic_write


def aggregate(records: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Safety, overtake and follow rates (%), mean speed and lateral acceleration.

    Safety is the share of collision-free episodes (overtakes and follows); episodes
    that ended on an opponent fault are excluded from every rate and counted apart.
    """
    valid = [r for r in records if r["outcome"] != "opponent_fault"]
    n = len(valid)
    count = {k: sum(r["outcome"] == k for r in valid) for k in ("overtake", "follow", "collision")}
    pct = (lambda k: 100.0 * count[k] / n) if n else (lambda k: float("nan"))
    speeds = np.array([r["mean_speed"] for r in valid]) if n else np.array([np.nan])
    lat = np.array([r["peak_lat_acc"] for r in valid]) if n else np.array([np.nan])
    return {
        "episodes": n,
        "opponent_faults": len(records) - n,
        "safety_pct": 100.0 * (count["overtake"] + count["follow"]) / n if n else float("nan"),
        "overtake_pct": pct("overtake"),
        "follow_pct": pct("follow"),
        "collision_pct": pct("collision"),
        "overtakes": count["overtake"],
        "follows": count["follow"],
        "collisions": count["collision"],
        "wall_collisions": sum(r.get("collision_kind") == "wall" for r in valid),
        "car_collisions": sum(r.get("collision_kind") == "car" for r in valid),
        "mean_speed": float(np.mean(speeds)),
        "peak_lat_acc_mean": float(np.mean(lat)),
        "peak_lat_acc_max": float(np.max(lat)),
    }


def write_csv(records: Iterable[dict[str, Any]], path: str | os.PathLike) -> Path:
    """Write records (one dict per row, union of keys as columns) atomically."""
    records = list(records)
    columns: list[str] = []
    for r in records:
        columns += [k for k in r if k not in columns]

    def write(f) -> None:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(records)

    return atomic_write(path, write, mode="w")


def markdown_table(rows: Sequence[dict[str, Any]], columns: Sequence[str], floatfmt: str = ".1f",
                   headers: Mapping[str, str] | None = None) -> str:
    """A Markdown table of the given columns; ``headers`` renames columns (e.g. to add units)."""
    def fmt(v: Any) -> str:
        return format(v, floatfmt) if isinstance(v, float) else str(v)

    names = [(headers or {}).get(c, c) for c in columns]
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
