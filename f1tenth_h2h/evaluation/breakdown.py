"""Where a policy fails: head-to-head records broken down by scenario cell and collision phase.

A summary rate hides *why* a policy loses; this breakdown is how the learned racer's
failures were found (issue 10): by opponent line × speed scale (which pairings are hard)
and by the phase of each collision, read off the episode record:

* ``first_second``: any collision within the first second (a start-up swerve);
* ``wall``: the ego hit a wall, or the opponent did (no car contact);
* ``behind``: the cars touched while the ego was still behind by a car length or more
  (it drove into the opponent's rear);
* ``alongside``: the cars touched within a car length of each other (a sideswipe
  during the pass);
* ``ahead``: the cars touched after the ego had passed (it cut back in too early);
* ``diverged``: the physics left its valid range.
"""
from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any, Iterable, Sequence

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.envs.outcomes import CAR_LENGTH

PHASES = ("first_second", "wall", "behind", "alongside", "ahead", "diverged")
"""Collision phases, in the order tables show them."""

FIRST_SECOND = 1.0
"""Collisions before this episode time (s) count as start-up failures."""


def collision_phase(record: dict[str, Any]) -> str | None:
    """The phase of a collided episode's collision (one of `PHASES`), or None if it did not collide."""
    if record.get("outcome") != "collision":
        return None
    kind = record.get("collision_kind")
    if kind == "diverged":
        return "diverged"
    if float(record.get("time", 0.0)) < FIRST_SECOND:
        return "first_second"
    if kind != "car":
        return "wall"
    gap = float(record.get("gap", 0.0))
    if gap <= -CAR_LENGTH:
        return "behind"
    if gap >= CAR_LENGTH:
        return "ahead"
    return "alongside"


def _rates(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    valid = [r for r in records if r.get("outcome") != "opponent_fault"]
    n = len(valid)
    row: dict[str, Any] = {"episodes": n}
    if n:
        row["safety_pct"] = 100.0 * sum(r["outcome"] != "collision" for r in valid) / n
        row["overtake_pct"] = 100.0 * sum(r["outcome"] == "overtake" for r in valid) / n
    else:
        row["safety_pct"] = row["overtake_pct"] = float("nan")
    phases = [collision_phase(r) for r in valid]
    row.update({p: phases.count(p) for p in PHASES})
    return row


def breakdown(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows per (opponent line, speed scale) cell, then one ``all`` row.

    Each row: ``r_opp``, ``alpha_opp``, ``episodes``, ``safety_pct``, ``overtake_pct``
    and one collision count per phase (`PHASES`). Records need the scenario columns
    `~f1tenth_h2h.evaluation.head_to_head.evaluate` writes (``r_opp``, ``alpha_opp``).
    """
    records = list(records)
    cells: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in records:
        cells.setdefault((str(r.get("r_opp")), round(float(r.get("alpha_opp", 0.0)), 3)), []).append(r)
    rows = [{"r_opp": line, "alpha_opp": alpha, **_rates(cells[line, alpha])} for line, alpha in sorted(cells)]
    rows.append({"r_opp": "all", "alpha_opp": "all", **_rates(records)})
    return rows


def breakdown_markdown(records: Iterable[dict[str, Any]]) -> str:
    """`breakdown` as a Markdown table (rates in %, collisions as counts per phase)."""
    rows = breakdown(records)
    head = ["opponent line", "α_opp", "episodes", "safety %", "overtake %", *PHASES]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        alpha = r["alpha_opp"] if isinstance(r["alpha_opp"], str) else f"{r['alpha_opp']:g}"
        cells = [r["r_opp"], alpha, str(r["episodes"]), f"{r['safety_pct']:.1f}", f"{r['overtake_pct']:.1f}",
                 *(str(r[p]) for p in PHASES)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def read_records_csv(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Per-scenario records as `EvaluationResult.to_csv` wrote them (strings; the fields used here parse)."""
    with open(path, newline="") as f:
        return [dict(r) for r in csv.DictReader(f)]


def cells_below(records: Iterable[dict[str, Any]], baseline: Iterable[dict[str, Any]],
                metric: str = "safety_pct") -> list[dict[str, Any]]:
    """The `breakdown` cells where ``records`` score below ``baseline`` on ``metric``.

    The issue's guard "never worse than its own BC start on any cell": each row has the cell
    (``r_opp``, ``alpha_opp``), both scores and their difference; cells only one side has
    are skipped, and so is the ``all`` row.
    """
    base = {(r["r_opp"], r["alpha_opp"]): r for r in breakdown(baseline)}
    rows = []
    for r in breakdown(records):
        b = base.get((r["r_opp"], r["alpha_opp"]))
        if r["r_opp"] == "all" or b is None or not r[metric] < b[metric]:
            continue
        rows.append({"r_opp": r["r_opp"], "alpha_opp": r["alpha_opp"], "episodes": r["episodes"],
                     metric: r[metric], f"baseline_{metric}": b[metric], "difference": r[metric] - b[metric]})
    return rows


def write_breakdown_report(records_dir: str | os.PathLike, out: str | os.PathLike) -> Path:
    """``breakdown.md``: one `breakdown_markdown` table per agent and head-to-head cell.

    ``records_dir`` is a report's ``records/`` folder (``<agent>/<track>_<grid|ftg>.csv``,
    as `f1tenth_h2h.evaluation.report.comparison_tables` writes it).
    """
    records_dir = Path(records_dir)
    parts = ["# Where each policy fails\n",
             "Head-to-head cells broken down by opponent line × speed scale, and collisions by phase: "
             + "; ".join(f"`{p}`" for p in PHASES) + " (see `f1tenth_h2h.evaluation.breakdown`).\n"]
    for agent_dir in sorted(p for p in records_dir.iterdir() if p.is_dir()):
        for path in sorted(agent_dir.glob("*.csv")):
            parts.append(f"\n## {agent_dir.name}: {path.stem}\n\n{breakdown_markdown(read_records_csv(path))}")
    text = "\n".join(parts)
    return atomic_write(Path(out), lambda f: f.write(text), mode="w")
