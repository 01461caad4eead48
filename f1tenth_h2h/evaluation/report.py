"""The End2Race paper's tables and figures for several agents, cached cell by cell (SPEC §7).

A *cell* is one agent on one track in one table: a timed trial, a head-to-head grid, or an
unseen Follow-the-Gap grid. Each finished cell is stored as
``<cache_dir>/<table>/<track>/<agent>-<digest>.json`` (``cache_dir`` defaults to
``<out_dir>/cells``), where the digest covers everything its result depends on: the agent's
name and kwargs, the bytes of any file those kwargs name (a policy checkpoint), the scenarios,
the options and the package version. A rerun reads finished cells back instead of running
them again, so an interrupted report resumes where it stopped, and a retrained checkpoint is
evaluated afresh.

Outputs: ``timed_trials``, ``head_to_head``, ``unseen_opponent`` and ``ablation`` tables
(``.csv``, ``.md``, ``.json`` with the meta data), per-scenario records under
``records/<agent>/``, figures (PNG, GIF) and ``results.md`` tying them together.

The parts live in their own modules: `f1tenth_h2h.evaluation.cells` (the cached cells and
`ReportSettings`), `f1tenth_h2h.evaluation.comparison` (the tables) and
`f1tenth_h2h.evaluation.figures`; this module writes ``results.md`` and keeps every name
importable from here. `AgentSpec` lives in `f1tenth_h2h.agents.spec`.
"""
from __future__ import annotations

import os
import platform
import time
from pathlib import Path
from typing import Mapping, Sequence

from f1tenth_h2h.agents.spec import POLICY_SUFFIXES, AgentSpec, slugify
from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.evaluation.cells import CellRunner, ReportSettings
from f1tenth_h2h.evaluation.comparison import (
    AGGREGATE_ROW,
    PAPER_KEYS,
    TABLE_TITLES,
    Table,
    ablation_table,
    comparison_tables,
)
from f1tenth_h2h.evaluation.figures import (
    overtake_gif,
    plot_training_curves,
    read_curve_columns,
    training_curves_figure,
    trajectory_figures,
)

__all__ = [
    "AGGREGATE_ROW", "POLICY_SUFFIXES", "PAPER_KEYS", "TABLE_TITLES", "AgentSpec", "CellRunner", "ReportSettings",
    "Table", "ablation_table", "comparison_tables", "describe_table", "overtake_gif", "plot_training_curves",
    "read_curve_columns", "slugify", "training_curves_figure", "trajectory_figures", "write_report",
]


# ----------------------------------------------------------------------------- results.md
def describe_table(table: Table) -> str:
    """One sentence on how a table was made: scenario counts, subset, cache use, wall time, version."""
    m = table.meta
    counts = m.get("scenarios", {})
    if table.name == "timed_trials":
        parts = ["one lap per agent and track"]
    else:
        per = sorted({n for tracks in counts.values() for n in tracks.values()})
        parts = [f"{'/'.join(map(str, per))} scenarios per agent and track" if per else "no scenarios",
                 f"seeded subset (limit {m['limit']}, seed {m['subset_seed']})" if m.get("limit") else "every scenario"]
    sources = "; ".join(f"{k}: {v}" for k, v in m.get("scenario_sources", {}).items())
    parts += [f"{m['cells_computed']} cells computed, {m['cells_cached']} read from cache",
              f"{m['wall_s']:.1f} s wall time ({m.get('cells_compute_s', 0.0):.1f} s of cell compute, cached included)",
              f"f1tenth_h2h {m['package']}"]
    return "; ".join(parts) + "." + (f" Scenario sets: {sources}." if sources else "")


def write_report(out_dir: str | os.PathLike, tables: Mapping[str, Table] | Sequence[Table], *,
                 figures: Mapping[str, str | os.PathLike | None] | None = None,
                 title: str = "End2Race reproduction: results", notes: str = "",
                 wall_s: float | None = None) -> Path:
    """Assemble ``<out_dir>/results.md``: every table with its scenario counts, subset seed,
    limit, wall time and package version, then the figures (a None figure is listed as not
    produced). Figure links are relative to ``out_dir``."""
    from f1tenth_h2h import __version__

    out = Path(out_dir)
    tables = list(tables.values()) if isinstance(tables, Mapping) else list(tables)
    lines = [f"# {title}", "",
             f"f1tenth_h2h {__version__}, Python {platform.python_version()}, written "
             f"{time.strftime('%Y-%m-%d %H:%M:%S')}" + (f", total wall time {wall_s:.0f} s" if wall_s else "") + ".",
             "", "Columns named `paper_*` are the End2Race paper's numbers (Tables I-IV); blank where the paper "
             "has no such row, `--` where it reports none.", ""]
    if notes:
        lines += [notes, ""]
    for t in tables:
        lines += [f"## {t.title}", "", describe_table(t), "", t.markdown, "",
                  f"Files: [{t.name}.csv]({t.name}.csv), [{t.name}.json]({t.name}.json).", ""]
    if figures:
        lines += ["## Figures", ""]
        for name, path in figures.items():
            if path is None:
                lines += [f"* {name}: not produced (see the warnings of the run).", ""]
                continue
            rel = os.path.relpath(Path(path).resolve(), out.resolve())
            link = f"[{Path(rel).name}]({Path(rel).as_posix()})" if Path(rel).suffix == ".md" else \
                f"![{name}]({Path(rel).as_posix()})"  # a document is linked, a picture shown
            lines += [f"### {name}", "", link, ""]
    text = "\n".join(lines).rstrip() + "\n"
    return atomic_write(out / "results.md", lambda f: f.write(text), mode="w")
