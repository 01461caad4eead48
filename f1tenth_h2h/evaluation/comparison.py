"""The report's tables: the paper's Tables I-III (`comparison_tables`) and IV (`ablation_table`),
each row beside the paper's numbers, built from cached cells (`f1tenth_h2h.evaluation.cells`)."""
from __future__ import annotations

import os
import platform
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from f1tenth_h2h.agents.spec import AgentSpec
from f1tenth_h2h.evaluation.cells import CellRunner, ReportSettings, agent_specs
from f1tenth_h2h.evaluation.tables import (
    NOVEL_TRACKS,
    PAPER_ABLATION,
    PAPER_H2H,
    PAPER_TIMED,
    PAPER_TRACKS,
    PAPER_UNSEEN,
    h2h_row,
    unseen_row,
    write_table,
)

PAPER_KEYS = {"Expert": "expert", "BC": "bc", "PPO": "ppo"}
"""Default table label -> method key of the paper's Tables I-III."""

TABLE_TITLES = {
    "timed_trials": "Single-vehicle timed trials (one lap from a standing start; paper Table I)",
    "head_to_head": "Head-to-head against Pure Pursuit on the 720-scenario grids (paper Table II)",
    "unseen_opponent": "Unseen Follow-the-Gap opponent on the novel tracks (paper Table III)",
    "ablation": "Ablation of the BC policy on one track (paper Table IV)",
}
AGGREGATE_ROW = "all novel tracks"


@dataclass
class Table:
    """One written table: its rows, Markdown, meta data and file stem (``<out_dir>/<name>.*``)."""

    name: str
    title: str
    rows: list[dict[str, Any]]
    markdown: str
    meta: dict[str, Any]
    out_dir: Path

    @property
    def paths(self) -> dict[str, Path]:
        return {ext: self.out_dir / f"{self.name}.{ext}" for ext in ("csv", "md", "json")}


def _paper(value: Any) -> Any:
    return "--" if value is None else value


def _meta(run: CellRunner, name: str, specs: Mapping[str, AgentSpec], scenarios: dict, started: float,
          kinds: Sequence[str] = (), **extra: Any) -> dict[str, Any]:
    """The table's meta data; cell counts since the last call (one table's worth)."""
    from f1tenth_h2h import __version__

    computed, cached, seconds = run.cells.computed, run.cells.cached, run.cells.seconds
    run.cells.computed = run.cells.cached = 0
    run.cells.seconds = 0.0
    sources = {k: v for k, v in run.sources.items() if k.split(":", 1)[0] in kinds}
    return {"table": name, "title": TABLE_TITLES[name], "package": __version__,
            "python": platform.python_version(), "limit": run.settings.limit,
            "subset_seed": run.settings.seed if run.settings.limit else None,
            "workers": run.settings.workers, "agents": {k: v.fingerprint() for k, v in specs.items()},
            "scenarios": scenarios, "scenario_sources": sources, "cells_computed": computed, "cells_cached": cached,
            "cells_compute_s": seconds,
            "wall_s": time.perf_counter() - started, "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra}


def _write(run: CellRunner, name: str, rows: list[dict], meta: dict) -> Table:
    md = write_table(rows, run.out_dir, name, meta=meta)
    return Table(name, TABLE_TITLES[name], rows, md, meta, run.out_dir)


def _timed_rows(label: str, paper: str | None, cells: dict, tracks: Sequence[str]) -> list[dict]:
    rows = []
    for track in tracks:
        r = cells[label, track]["row"]
        ref = PAPER_TIMED.get(paper or "", {}).get(track, ("", ""))
        rows.append({"agent": label, "track": track, "lap_time_s": r["lap_time_s"], "paper_lap_time_s": ref[0],
                     "mean_speed": r["mean_speed"], "paper_mean_speed": ref[1], "peak_lat_acc": r["peak_lat_acc"],
                     "completed": r["completed"], "crashed": r["crashed"]})
    return rows


def comparison_tables(
    agents: Mapping[str, Any],
    out_dir: str | os.PathLike,
    *,
    tracks: Sequence[str] = PAPER_TRACKS,
    unseen_tracks: Sequence[str] = NOVEL_TRACKS,
    tables: Sequence[str] = ("timed_trials", "head_to_head", "unseen_opponent"),
    unseen_limit: int | None = None,
    paper_keys: Mapping[str, str] = PAPER_KEYS,
    settings: ReportSettings | None = None,
    **options: Any,
) -> dict[str, Table]:
    """The paper's Tables I-III for several agents, each row beside the paper's figure.

    Args:
        agents: table label -> agent (`AgentSpec`, name, or ``(name, kwargs)``), e.g.
            ``{"Expert": "lattice", "BC": ("learned", {"path": "runs/bc/policy.ckpt"})}``.
        out_dir: where tables, per-scenario records and (by default) the cell cache go.
        tracks: tracks of the timed trials and head-to-head grids.
        unseen_tracks: tracks of the Follow-the-Gap grids (aggregated per agent).
        tables: which of ``timed_trials``, ``head_to_head``, ``unseen_opponent`` to make.
        unseen_limit: ``limit`` for the Follow-the-Gap grids (None = ``limit``).
        paper_keys: label -> ``"expert"`` / ``"bc"`` / ``"ppo"`` for the paper columns.
        settings: how cells are evaluated (`ReportSettings`: ``limit``, ``seed``, ``workers``,
            ``batch_size``, ``progress``, ``sim_config``, ``timed_kwargs``, ``cache_dir``, ``backend``).
        **options: those fields as keywords, replacing the ones of ``settings``.

    Returns:
        table name -> `Table`; each is also written as ``<out_dir>/<name>.{csv,md,json}``.
    """
    unknown = set(tables) - set(TABLE_TITLES) - {"ablation"}
    if unknown or "ablation" in tables:
        raise ValueError(f"tables: expected a subset of timed_trials, head_to_head, unseen_opponent, got {list(tables)}")
    specs = agent_specs(agents)
    run = CellRunner.open(out_dir, ReportSettings.coerce(settings, options, "comparison_tables"))
    out: dict[str, Table] = {}
    if "timed_trials" in tables and tracks:
        out["timed_trials"] = _timed_table(run, specs, tracks, paper_keys)
    if "head_to_head" in tables and tracks:
        out["head_to_head"] = _h2h_table(run, specs, tracks, paper_keys)
    if "unseen_opponent" in tables and unseen_tracks:
        if unseen_limit is not None and unseen_limit != run.settings.limit:
            run = run.with_limit(unseen_limit)
        out["unseen_opponent"] = _unseen_table(run, specs, unseen_tracks, paper_keys)
    return out


def _timed_table(run: CellRunner, specs: Mapping[str, AgentSpec], tracks: Sequence[str],
                 paper_keys: Mapping[str, str]) -> Table:
    started = time.perf_counter()
    cells = run.timed(specs, tracks)
    rows = [r for label in specs for r in _timed_rows(label, paper_keys.get(label), cells, tracks)]
    return _write(run, "timed_trials", rows, _meta(run, "timed_trials", specs, {"laps_per_cell": 1}, started,
                                                   timed_kwargs=run.settings.timed_kwargs))


def _h2h_table(run: CellRunner, specs: Mapping[str, AgentSpec], tracks: Sequence[str],
               paper_keys: Mapping[str, str]) -> Table:
    started = time.perf_counter()
    rows, counts = [], {}
    for label, spec in specs.items():
        paper = paper_keys.get(label)
        for track in tracks:
            doc = run.grid("head_to_head", "grid", label, spec, track)
            r = h2h_row(track, doc["summary"])
            ref = PAPER_H2H.get(paper or "", {}).get(track, ("", ""))
            rows.append({"agent": label, "track": track, "scenarios": r["scenarios"],
                         "safety_pct": r["safety_pct"], "paper_safety_pct": ref[0],
                         "overtake_pct": r["overtake_pct"], "paper_overtake_pct": ref[1],
                         **{k: r[k] for k in ("follows", "collisions", "car_collisions", "wall_collisions",
                                              "mean_speed", "peak_lat_acc_max")},
                         "opponent_faults": doc["summary"]["opponent_faults"], "seconds": doc["seconds"]})
            counts.setdefault(label, {})[track] = len(doc["records"])
    return _write(run, "head_to_head", rows, _meta(run, "head_to_head", specs, counts, started, kinds=("grid",)))


def _unseen_table(run: CellRunner, specs: Mapping[str, AgentSpec], tracks: Sequence[str],
                  paper_keys: Mapping[str, str]) -> Table:
    from f1tenth_h2h.evaluation.metrics import aggregate

    started = time.perf_counter()
    rows, counts = [], {}
    for label, spec in specs.items():
        records = []
        for track in tracks:
            doc = run.grid("unseen_opponent", "ftg", label, spec, track)
            records += doc["records"]
            rows.append({"agent": label, **unseen_row(track, doc["summary"])})
            counts.setdefault(label, {})[track] = len(doc["records"])
        ref = PAPER_UNSEEN.get(paper_keys.get(label) or "", ("", "", ""))
        r = unseen_row(AGGREGATE_ROW, aggregate(records))
        rows.append({"agent": label, **r, "paper_safety_pct": ref[0], "paper_overtake_pct": ref[1],
                     "paper_mean_speed": ref[2]})
    # the paper's columns beside ours, the per-track rows leaving them blank
    order = ["agent", "track", "scenarios", "safety_pct", "paper_safety_pct", "overtake_pct", "paper_overtake_pct",
             "mean_speed", "paper_mean_speed", "collisions", "opponent_faults"]
    rows = [{k: r.get(k, "") for k in order} for r in rows]
    return _write(run, "unseen_opponent", rows, _meta(run, "unseen_opponent", specs, counts, started,
                                                                     kinds=("ftg",)))


def _ablation_key(label: str) -> str | None:
    """The Table IV row a label reads as: "No Norm." -> no_norm, "GRU (BC)" -> gru."""
    norm = re.sub(r"[^a-z]+", "_", label.lower()).strip("_")
    if norm in PAPER_ABLATION:
        return norm
    prefixes = [k for k in PAPER_ABLATION if norm.startswith(k + "_")]
    return max(prefixes, key=len) if prefixes else None


def ablation_table(
    variants: Mapping[str, Any],
    out_dir: str | os.PathLike,
    *,
    track: str = "Austin",
    paper_keys: Mapping[str, str] | None = None,
    settings: ReportSettings | None = None,
    **options: Any,
) -> Table:
    """Paper Table IV: per variant the timed-trial speed and lap time and the grid's overtake
    and safety rates on ``track``, beside the paper's numbers.

    ``paper_keys`` maps labels to `PAPER_ABLATION` keys (``"gru"``, ``"mlp"``, ``"no_norm"``,
    ``"linear_norm"``, ``"transformer"``); by default a label that reads as one ("MLP",
    "No Norm.") is matched. ``settings`` and ``**options`` are as in `comparison_tables`, and
    the cells are the same as its (shared ``cache_dir``).
    Written as ``<out_dir>/ablation.{csv,md,json}``.
    """
    specs = agent_specs(variants)
    run = CellRunner.open(out_dir, ReportSettings.coerce(settings, options, "ablation_table"))
    started = time.perf_counter()
    timed = run.timed(specs, [track])
    rows, counts = [], {}
    for label, spec in specs.items():
        key = (paper_keys or {}).get(label) or _ablation_key(label)
        ref = tuple(_paper(v) for v in PAPER_ABLATION[key]) if key in PAPER_ABLATION else ("",) * 4
        t = timed[label, track]["row"]
        doc = run.grid("head_to_head", "grid", label, spec, track)
        s = doc["summary"]
        rows.append({"variant": label, "mean_speed": t["mean_speed"], "paper_mean_speed": ref[0],
                     "lap_time_s": t["lap_time_s"], "paper_lap_time_s": ref[1], "lap_completed": t["completed"],
                     "overtake_pct": s["overtake_pct"], "paper_overtake_pct": ref[2],
                     "safety_pct": s["safety_pct"], "paper_safety_pct": ref[3], "scenarios": s["episodes"]})
        counts[label] = {track: len(doc["records"])}
    return _write(run, "ablation", rows, _meta(run, "ablation", specs, counts, started,
                                                             kinds=("grid",), track=track))
