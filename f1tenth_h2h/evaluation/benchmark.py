"""The standard suite as a score card: any agent beside the shipped baselines, in paper-style tables.

The suite is the End2Race paper's: a timed lap on each of the four paper tracks (Table I),
head-to-head against Pure Pursuit on their 720-scenario grids (Table II) and against the
unseen Follow-the-Gap opponent on the three novel tracks (Table III). `benchmark` runs it for
one agent and for every agent of `BASELINES` with the same settings, through
`~f1tenth_h2h.evaluation.report.comparison_tables`, so each (agent, track, table) cell is
cached under ``<out_dir>/cells``: the baselines run once per setting and later benchmarks in
the same folder read them back.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.evaluation.report import AgentSpec, Table, comparison_tables, describe_table, write_report
from f1tenth_h2h.evaluation.tables import NOVEL_TRACKS, PAPER_TRACKS

BASELINES: dict[str, str] = {
    "Expert (lattice)": "lattice",
    "Pure Pursuit": "pure_pursuit",
    "Follow-the-Gap": "follow_the_gap",
    "End2Race (shipped)": "end2race",
}
"""Table label -> built-in agent of the shipped baselines (``end2race``: the learned racer the
quick preset made, see its model card). A new built-in agent is one more entry."""

BASELINE_PAPER_KEYS: dict[str, str] = {"Expert (lattice)": "expert"}
"""Baseline label -> the paper's method whose published numbers sit beside its rows."""

TABLES = ("timed_trials", "head_to_head", "unseen_opponent")


def benchmark(
    agent: Any,
    out_dir: str | os.PathLike = "benchmark",
    *,
    label: str | None = None,
    paper: str | None = None,
    baselines: Mapping[str, Any] = BASELINES,
    tracks: Sequence[str] = PAPER_TRACKS,
    unseen_tracks: Sequence[str] = NOVEL_TRACKS,
    **options: Any,
) -> dict[str, Table]:
    """Run the standard suite for ``agent`` and the baselines; write tables and ``results.md``.

    Args:
        agent: any agent spec: a built-in or plugin name, ``"module:Class"``, an `AgentSpec`
            (e.g. ``AgentSpec.from_text("runs/ppo/policy.ckpt")``) or ``(name, kwargs)``.
        out_dir: where ``timed_trials``, ``head_to_head``, ``unseen_opponent``
            (``.md``, ``.csv``, ``.json``), per-scenario records, ``results.md`` and the
            cell cache go.
        label: the agent's row label (default: its name, or its policy file's name).
        paper: ``"expert"``, ``"bc"`` or ``"ppo"``: show that method's published numbers
            beside the agent's rows.
        baselines: label -> agent spec evaluated with the same settings (cached); an agent
            equal to a baseline is shown once, under ``label``.
        tracks: tracks of the timed trials and head-to-head grids.
        unseen_tracks: tracks of the Follow-the-Gap grids (aggregated in the last row).
        options: `comparison_tables` settings shared by every agent: ``limit`` (scenarios
            per grid, a seeded subset; 0 = all, 720 and 240; timed trials are one lap
            whatever the limit), ``seed``, ``workers``, ``batch_size``, ``progress``,
            ``sim_config``, ``timed_kwargs``, ``cache_dir``, ``backend``.

    Returns:
        table name -> `Table` (its ``markdown`` is what the CLI prints).
    """
    from f1tenth_h2h.evaluation.head_to_head import agent_label
    from f1tenth_h2h.evaluation.tables import PAPER_H2H

    spec = AgentSpec.coerce(agent)
    base = {name: AgentSpec.coerce(s) for name, s in baselines.items()}
    label = label or next((name for name, s in base.items() if s == spec), None) or agent_label(spec)
    if paper is not None and paper not in PAPER_H2H:
        raise AgentError(f"paper: expected one of {sorted(PAPER_H2H)} or None, got {paper!r}")
    if label in base and base[label] != spec:
        raise AgentError(f"label {label!r} is a baseline's label; choose another with label=")
    agents = {label: spec, **{name: s for name, s in base.items() if s != spec and name != label}}
    paper_keys = {**{k: v for k, v in BASELINE_PAPER_KEYS.items() if k in agents}, **({label: paper} if paper else {})}
    started = time.perf_counter()
    fixed = sorted({"tables", "paper_keys", "unseen_limit"} & set(options))
    if fixed:
        raise TypeError(f"benchmark: {', '.join(fixed)} cannot be set; the suite fixes them")
    tables = comparison_tables(agents, out_dir, tracks=tracks, unseen_tracks=unseen_tracks, tables=TABLES,
                               paper_keys=paper_keys, **options)
    notes = (f"Benchmark of **{label}** ({spec.agent}{_kwargs_text(spec)}) beside the shipped baselines "
             f"({', '.join(n for n in agents if n != label) or 'none'}), all with the same settings.")
    write_report(out_dir, tables, title=f"f1tenth_h2h benchmark: {label}", notes=notes,
                 wall_s=time.perf_counter() - started)
    return tables


def _kwargs_text(spec: AgentSpec) -> str:
    return "".join(f", {k}={v!r}" for k, v in spec.kwargs.items())


def format_tables(tables: Mapping[str, Table], out_dir: str | os.PathLike) -> str:
    """The tables as the CLI prints them: title, Markdown, and where the files went."""
    parts = []
    for t in tables.values():
        parts += [f"## {t.title}", "", describe_table(t), "", t.markdown, ""]
    parts.append(f"tables, records and results.md in {Path(out_dir)}")
    return "\n".join(parts)
