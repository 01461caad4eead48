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
"""
from __future__ import annotations

import csv
import hashlib
import importlib
import json
import math
import os
import platform
import re
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.fingerprints import jsonable
from f1tenth_h2h.evaluation.tables import (
    NOVEL_TRACKS,
    PAPER_ABLATION,
    PAPER_H2H,
    PAPER_TIMED,
    PAPER_TRACKS,
    PAPER_UNSEEN,
    h2h_row,
    timed_row,
    track_scenarios,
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
POLICY_SUFFIXES = (".ckpt", ".pt", ".onnx", ".zip")
"""File name endings that `AgentSpec.from_text` reads as a policy for the ``learned`` agent."""
_HASHED_FILE_LIMIT = 2 << 30  # larger files are fingerprinted by size and mtime only


# ----------------------------------------------------------------------------- agents
@dataclass(frozen=True)
class AgentSpec:
    """A picklable recipe for an agent, usable wherever an agent spec is (evaluate, timed_trial).

    Args:
        agent: a `make_agent` name (``"lattice"``, ``"learned"``, …) or ``"module:Class"``.
        kwargs: constructor arguments, e.g. ``{"path": "runs/bc/policy.ckpt"}``; they win over
            the context the environment passes (track, lidar, …).
        imports: modules imported before building it (also in worker processes), e.g. one that
            registers a policy-file loader with `register_policy_loader`.
    """

    agent: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    imports: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        agent = self.agent
        if isinstance(agent, type):
            agent = f"{agent.__module__}:{agent.__qualname__}"
        if not isinstance(agent, str) or not agent:
            raise AgentError(f"AgentSpec.agent: expected an agent name or 'module:Class' string, got {agent!r}")
        if not isinstance(self.kwargs, Mapping):
            raise AgentError(f"AgentSpec.kwargs: expected a mapping, got {type(self.kwargs).__name__}")
        kwargs = {str(k): os.fspath(v) if isinstance(v, os.PathLike) else v for k, v in self.kwargs.items()}
        object.__setattr__(self, "agent", agent)
        object.__setattr__(self, "kwargs", kwargs)
        object.__setattr__(self, "imports", tuple(self.imports))

    @classmethod
    def coerce(cls, spec: Any) -> "AgentSpec":
        """From an `AgentSpec`, a name, a class, ``(name, kwargs)`` or ``{"agent": …, "kwargs": …}``."""
        if isinstance(spec, cls):
            return spec
        if isinstance(spec, (str, type)):
            return cls(spec)
        if isinstance(spec, tuple) and len(spec) == 2 and isinstance(spec[1], Mapping):
            return cls(spec[0], spec[1])
        if isinstance(spec, Mapping) and "agent" in spec:
            extra = set(spec) - {"agent", "kwargs", "imports"}
            if extra:
                raise AgentError(f"agent spec {dict(spec)!r}: unknown keys {sorted(extra)}")
            return cls(spec["agent"], spec.get("kwargs", {}), tuple(spec.get("imports", ())))
        raise AgentError(f"cannot make an AgentSpec from {spec!r}: give a name, (name, kwargs) or an AgentSpec")

    @classmethod
    def from_text(cls, text: str, kwargs: Mapping[str, Any] | None = None) -> "AgentSpec":
        """From a command-line word: a policy file (``.ckpt``, ``.pt``, ``.onnx``, ``.zip`` or any
        existing file) drives the ``learned`` agent on that file; anything else is an agent name
        or ``"module:Class"``. ``kwargs`` are constructor arguments (``--ego-arg k=v``)."""
        if not isinstance(text, str) or not text:
            raise AgentError(f"agent: expected a name, 'module:Class' or a policy file, got {text!r}")
        kwargs = dict(kwargs or {})
        if text.lower().endswith(POLICY_SUFFIXES) or (":" not in text and os.path.isfile(text)):
            if "path" in kwargs:
                raise AgentError(f"agent {text!r} is a policy file, so it sets path; drop path={kwargs['path']!r}")
            return cls("learned", {"path": text, **kwargs})
        return cls(text, kwargs)

    def __call__(self, **context: Any) -> Any:
        """Build the agent (`make_agent` calls a spec like a factory, with the env's context)."""
        from f1tenth_h2h.agents import make_agent

        for module in self.imports:
            importlib.import_module(module)
        return make_agent(self.agent, **{**context, **self.kwargs})

    def fingerprint(self) -> dict[str, Any]:
        """What results depend on: name, kwargs, imports and the content of files named in kwargs."""
        files = {k: _file_digest(v) for k, v in self.kwargs.items() if isinstance(v, str) and os.path.isfile(v)}
        return {"agent": self.agent, "kwargs": jsonable(dict(self.kwargs)), "imports": list(self.imports),
                "files": files}

    @property
    def slug(self) -> str:
        name = self.agent.rpartition(":")[2] or self.agent
        path = self.kwargs.get("path")
        return slugify(f"{name}-{Path(path).stem}" if isinstance(path, str) else name)


def _file_digest(path: str) -> str:
    st = os.stat(path)
    if st.st_size > _HASHED_FILE_LIMIT:
        return f"size={st.st_size},mtime={st.st_mtime_ns}"
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def slugify(text: str) -> str:
    """A file-name-safe version of a label or scenario id."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).strip("_") or "_"


# ----------------------------------------------------------------------------- cells
@dataclass
class _Cells:
    """Finished cells on disk, and counts of computed / read-back ones for the meta data."""

    root: Path
    computed: int = 0
    cached: int = 0
    seconds: float = 0.0  # compute time of this table's cells, cached ones at their original cost

    def path(self, table: str, track: str, spec: AgentSpec, key: dict) -> Path:
        digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
        return self.root / table / slugify(track) / f"{spec.slug}-{digest}.json"

    def load(self, path: Path, key: dict) -> dict | None:
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if doc.get("key") != key:  # a digest collision or a hand-edited file: recompute
            return None
        self.cached += 1
        self.seconds += float(doc.get("seconds", 0.0))
        return doc

    def save(self, path: Path, key: dict, doc: dict) -> dict:
        doc = {"key": key, **jsonable(doc)}
        text = json.dumps(doc, indent=None)
        atomic_write(path, lambda f: f.write(text), mode="w")
        self.computed += 1
        self.seconds += float(doc.get("seconds", 0.0))
        return doc


def _cell_key(table: str, spec: AgentSpec, track: str, scenarios=None, **options: Any) -> dict:
    from f1tenth_h2h import __version__

    key = {"table": table, "agent": spec.fingerprint(), "track": track, "options": jsonable(options),
           "package": __version__}
    if scenarios is not None:
        blob = json.dumps([sc.to_dict() for sc in scenarios], sort_keys=True, default=str)
        key["scenarios"] = {"n": len(scenarios), "sha1": hashlib.sha1(blob.encode()).hexdigest()}
    return json.loads(json.dumps(key, sort_keys=True))  # the form it has when read back


@dataclass
class _Run:
    """Options shared by every cell of one report call."""

    out_dir: Path
    cells: _Cells
    workers: int
    batch_size: int
    progress: bool
    sim_config: Any
    timed_kwargs: dict
    limit: int
    seed: int
    backend: Any = None
    sources: dict = field(default_factory=dict)

    def timed(self, specs: Mapping[str, AgentSpec], tracks: Sequence[str]) -> dict[tuple[str, str], dict]:
        """Timed-trial cells for every (label, track); missing ones run in parallel."""
        from tqdm.auto import tqdm

        out, todo = {}, []
        for label, spec in specs.items():
            for track in tracks:
                key = _cell_key("timed_trials", spec, track, sim_config=repr(self.sim_config), **self.timed_kwargs)
                path = self.cells.path("timed_trials", track, spec, key)
                doc = self.cells.load(path, key)
                if doc is None:
                    todo.append((label, track, spec, key, path))
                else:
                    out[label, track] = doc
        names = "/".join(dict.fromkeys(label for label, *_ in todo))
        bar = tqdm(total=len(todo), desc=f"timed trials {names}", unit="lap", disable=not self.progress or not todo)

        def finish(item, result, seconds):
            label, track, spec, key, path = item
            doc = {"row": timed_row(track, result), "seconds": seconds}
            out[label, track] = self.cells.save(path, key, doc)
            bar.update(1)

        if self.workers > 1 and len(todo) > 1:
            from concurrent.futures import as_completed

            from f1tenth_h2h.workers import process_pool

            with process_pool(min(self.workers, len(todo))) as pool:
                futures = {pool.submit(_timed_cell, item[2], item[1], self.sim_config, self.timed_kwargs): item
                           for item in todo}
                for fut in as_completed(futures):
                    finish(futures[fut], *fut.result())
        else:
            for item in todo:
                finish(item, *_timed_cell(item[2], item[1], self.sim_config, self.timed_kwargs))
        bar.close()
        return out

    def grid(self, table: str, kind: str, label: str, spec: AgentSpec, track: str) -> dict:
        """One head-to-head cell (``kind`` "grid" or "ftg"): summary row and per-scenario records."""
        from f1tenth_h2h.evaluation.head_to_head import evaluate
        from f1tenth_h2h.evaluation.metrics import aggregate, write_csv

        scenarios, source = track_scenarios(track, kind, limit=self.limit, seed=self.seed)
        self.sources[f"{kind}:{track}"] = source
        # batch_size is in the key because a chunk's worlds share one simulator seed
        key = _cell_key(table, spec, track, scenarios, sim_config=repr(self.sim_config), limit=self.limit,
                        seed=self.seed, batch_size=self.batch_size)
        path = self.cells.path(table, track, spec, key)
        doc = self.cells.load(path, key)
        if doc is None:
            start = time.perf_counter()
            extra = {} if self.backend is None else {"backend": self.backend}  # records are the same on all
            res = evaluate(spec, scenarios, workers=self.workers, batch_size=self.batch_size,
                           progress=self.progress, sim_config=self.sim_config,
                           desc=f"{'unseen' if kind == 'ftg' else 'evaluate'} {label}/{track}", **extra)
            doc = self.cells.save(path, key, {"records": res.records, "seconds": time.perf_counter() - start,
                                              "source": source})
        doc["summary"] = aggregate(doc["records"])
        write_csv(doc["records"], self.out_dir / "records" / slugify(label) / f"{slugify(track)}_{kind}.csv")
        return doc


def _timed_cell(spec: AgentSpec, track: str, sim_config, kwargs: dict) -> tuple[dict, float]:
    from f1tenth_h2h.evaluation.timed_trial import timed_trial

    start = time.perf_counter()
    result = timed_trial(spec, track, sim_config=sim_config, **kwargs)
    return result, time.perf_counter() - start


def _make_run(out_dir, cache_dir, workers, batch_size, progress, sim_config, timed_kwargs, limit, seed,
              backend) -> _Run:
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 0:
        raise ValueError(f"limit: expected an integer >= 0 (0 = every scenario), got {limit!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cells = _Cells(Path(cache_dir) if cache_dir is not None else out / "cells")
    return _Run(out, cells, workers, batch_size, progress, sim_config, dict(timed_kwargs or {}), limit, seed, backend)


def _specs(agents: Mapping[str, Any]) -> dict[str, AgentSpec]:
    if not isinstance(agents, Mapping) or not agents:
        raise AgentError(f"agents: expected a non-empty mapping label -> agent spec, got {agents!r}")
    return {str(label): AgentSpec.coerce(spec) for label, spec in agents.items()}


# ----------------------------------------------------------------------------- tables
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


def _meta(run: _Run, name: str, specs: Mapping[str, AgentSpec], scenarios: dict, started: float,
          kinds: Sequence[str] = (), **extra: Any) -> dict[str, Any]:
    """The table's meta data; cell counts since the last call (one table's worth)."""
    from f1tenth_h2h import __version__

    computed, cached, seconds = run.cells.computed, run.cells.cached, run.cells.seconds
    run.cells.computed = run.cells.cached = 0
    run.cells.seconds = 0.0
    sources = {k: v for k, v in run.sources.items() if k.split(":", 1)[0] in kinds}
    return {"table": name, "title": TABLE_TITLES[name], "package": __version__,
            "python": platform.python_version(), "limit": run.limit, "subset_seed": run.seed if run.limit else None,
            "workers": run.workers, "agents": {k: v.fingerprint() for k, v in specs.items()},
            "scenarios": scenarios, "scenario_sources": sources, "cells_computed": computed, "cells_cached": cached,
            "cells_compute_s": seconds,
            "wall_s": time.perf_counter() - started, "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), **extra}


def _write(run: _Run, name: str, rows: list[dict], meta: dict) -> Table:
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
    limit: int = 0,
    unseen_limit: int | None = None,
    seed: int = 0,
    workers: int = 2,
    batch_size: int = 40,
    progress: bool = True,
    sim_config=None,
    timed_kwargs: Mapping[str, Any] | None = None,
    paper_keys: Mapping[str, str] = PAPER_KEYS,
    cache_dir: str | os.PathLike | None = None,
    backend: Any = None,
) -> dict[str, Table]:
    """The paper's Tables I-III for several agents, each row beside the paper's figure.

    Args:
        agents: table label -> agent (`AgentSpec`, name, or ``(name, kwargs)``), e.g.
            ``{"Expert": "lattice", "BC": ("learned", {"path": "runs/bc/policy.ckpt"})}``.
        out_dir: where tables, per-scenario records and (by default) the cell cache go.
        tracks: tracks of the timed trials and head-to-head grids.
        unseen_tracks: tracks of the Follow-the-Gap grids (aggregated per agent).
        tables: which of ``timed_trials``, ``head_to_head``, ``unseen_opponent`` to make.
        limit: scenarios drawn per track and grid with ``seed`` (0 = all: 720 / 240).
        unseen_limit: the same for the Follow-the-Gap grids (None = ``limit``).
        workers: processes for evaluation (and for the timed trials).
        timed_kwargs: extra `timed_trial` arguments (``max_time``, ``s0``, ``line``).
        paper_keys: label -> ``"expert"`` / ``"bc"`` / ``"ppo"`` for the paper columns.
        cache_dir: finished cells (default ``<out_dir>/cells``); share it to reuse cells.
        backend: `evaluate`'s backend (``"local"``, ``"process"``, ``"ray"``; None = by workers).

    Returns:
        table name -> `Table`; each is also written as ``<out_dir>/<name>.{csv,md,json}``.
    """
    unknown = set(tables) - set(TABLE_TITLES) - {"ablation"}
    if unknown or "ablation" in tables:
        raise ValueError(f"tables: expected a subset of timed_trials, head_to_head, unseen_opponent, got {list(tables)}")
    specs = _specs(agents)
    run = _make_run(out_dir, cache_dir, workers, batch_size, progress, sim_config, timed_kwargs, limit, seed,
                    backend)
    out: dict[str, Table] = {}
    if "timed_trials" in tables and tracks:
        started = time.perf_counter()
        cells = run.timed(specs, tracks)
        rows = [r for label in specs for r in _timed_rows(label, paper_keys.get(label), cells, tracks)]
        out["timed_trials"] = _write(run, "timed_trials", rows, _meta(
            run, "timed_trials", specs, {"laps_per_cell": 1}, started, timed_kwargs=run.timed_kwargs))
    if "head_to_head" in tables and tracks:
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
        out["head_to_head"] = _write(run, "head_to_head", rows, _meta(run, "head_to_head", specs, counts, started,
                                                                   kinds=("grid",)))
    if "unseen_opponent" in tables and unseen_tracks:
        if unseen_limit is not None and unseen_limit != limit:
            run = _make_run(out_dir, cache_dir, workers, batch_size, progress, sim_config, timed_kwargs,
                            unseen_limit, seed, backend)
        out["unseen_opponent"] = _unseen_table(run, specs, unseen_tracks, paper_keys)
    return out


def _unseen_table(run: _Run, specs: Mapping[str, AgentSpec], tracks: Sequence[str],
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
    limit: int = 0,
    seed: int = 0,
    workers: int = 2,
    batch_size: int = 40,
    progress: bool = True,
    sim_config=None,
    timed_kwargs: Mapping[str, Any] | None = None,
    paper_keys: Mapping[str, str] | None = None,
    cache_dir: str | os.PathLike | None = None,
    backend: Any = None,
) -> Table:
    """Paper Table IV: per variant the timed-trial speed and lap time and the grid's overtake
    and safety rates on ``track``, beside the paper's numbers.

    ``paper_keys`` maps labels to `PAPER_ABLATION` keys (``"gru"``, ``"mlp"``, ``"no_norm"``,
    ``"linear_norm"``, ``"transformer"``); by default a label that reads as one ("MLP",
    "No Norm.") is matched. Cells are the same as `comparison_tables`' (shared ``cache_dir``).
    Written as ``<out_dir>/ablation.{csv,md,json}``.
    """
    specs = _specs(variants)
    run = _make_run(out_dir, cache_dir, workers, batch_size, progress, sim_config, timed_kwargs, limit, seed,
                    backend)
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


# ----------------------------------------------------------------------------- figures
def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def read_curve(path: str | os.PathLike) -> dict[str, np.ndarray] | None:
    """A training-curve CSV as column -> float array (blank cells NaN); None, with a warning,
    when the file is missing or has no rows."""
    path = Path(path)
    if not path.is_file():
        warnings.warn(f"training curve {path} does not exist; skipping it", stacklevel=2)
        return None
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        warnings.warn(f"training curve {path} has no rows; skipping it", stacklevel=2)
        return None

    def num(v: str | None) -> float:
        try:
            return float(v) if v not in (None, "") else math.nan
        except ValueError:
            return math.nan

    return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}


def _need_columns(curve: dict, columns: Iterable[str], name: str, path) -> bool:
    missing = [c for c in columns if c not in curve]
    if missing:
        warnings.warn(f"training curve {name!r} ({path}) lacks columns {missing}; skipping it", stacklevel=3)
    return not missing


def plot_training_curves(bc_curves: Mapping[str, str | os.PathLike], ppo_curves: Mapping[str, str | os.PathLike],
                         out: str | os.PathLike) -> Path | None:
    """Paper Fig. 5: (a) BC train / validation loss per epoch (log scale), (b) PPO safety and
    overtake rates per iteration. Curves whose file is missing are skipped with a warning,
    and a panel with no curve is left out; returns the PNG's path, or None (with a warning)
    when there was no curve at all."""
    plt = _pyplot()
    bc = {n: c for n, p in bc_curves.items() if (c := read_curve(p)) is not None
          and _need_columns(c, ("epoch", "train_loss"), n, p)}
    ppo = {n: c for n, p in ppo_curves.items() if (c := read_curve(p)) is not None
           and _need_columns(c, ("iteration", "safety_pct", "overtake_pct"), n, p)}
    if not bc and not ppo:
        warnings.warn("plot_training_curves: no training curve could be read; no figure written", stacklevel=2)
        return None
    fig = training_curves_figure(bc, ppo)
    path = _save_figure(fig, out)
    plt.close(fig)
    return path


def training_curves_figure(bc: Mapping[str, Mapping[str, np.ndarray]], ppo: Mapping[str, Mapping[str, np.ndarray]]):
    """The Fig. 5 panels for the curves given (`read_curve` dicts): one panel per family
    that has a curve. Short series get markers, so a one-point curve is a visible dot."""
    plt = _pyplot()
    panels = [name for name, curves in (("bc", bc), ("ppo", ppo)) if curves]
    if not panels:
        raise ValueError("training_curves_figure: no BC and no PPO curve to draw")
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    ax = dict(zip(panels, axes[0]))
    if bc:
        for i, (name, c) in enumerate(bc.items()):
            color = f"C{i}"
            ax["bc"].plot(c["epoch"], c["train_loss"], color=color, label=f"{name} train", **_markers(c["epoch"]))
            if "val_loss" in c and np.isfinite(c["val_loss"]).any():
                ax["bc"].plot(c["epoch"], c["val_loss"], color=color, ls="--", label=f"{name} val",
                              **_markers(c["epoch"], "s"))
        ax["bc"].set_yscale("log")
        ax["bc"].set(xlabel="epoch", ylabel="loss (steer MSE + 0.05 speed MSE)", title="(a) behavioural cloning")
    if ppo:
        for i, (name, c) in enumerate(ppo.items()):
            prefix = f"{name} " if len(ppo) > 1 else ""
            ax["ppo"].plot(c["iteration"], c["safety_pct"], color=f"C{2 * i}", label=f"{prefix}safety",
                           **_markers(c["iteration"]))
            ax["ppo"].plot(c["iteration"], c["overtake_pct"], color=f"C{2 * i + 1}", label=f"{prefix}overtake",
                           **_markers(c["iteration"], "s"))
        ax["ppo"].set(xlabel="iteration", ylabel="%", title=f"({'ab'[len(panels) - 1]}) PPO fine-tuning",
                      ylim=(0, 100))
    for a in ax.values():
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _markers(x: np.ndarray, marker: str = "o") -> dict[str, Any]:
    """Marker style for a series: markers on short ones (up to 40 points), none on long ones."""
    return {"marker": marker, "ms": 4} if np.isfinite(np.asarray(x, dtype=float)).sum() <= 40 else {}


def _save_figure(fig, out: str | os.PathLike) -> Path:
    import io

    buf = io.BytesIO()
    out = Path(out)
    fig.savefig(buf, format=out.suffix.lstrip(".") or "png", dpi=150, bbox_inches="tight")
    return atomic_write(out, lambda f: f.write(buf.getvalue()))


def _scenario_title(sc, outcome: str) -> str:
    return f"{sc.scenario_id}: r_opp={sc.r_opp}, alpha_opp={sc.alpha_opp:g} -> {outcome}"


def trajectory_figures(agent: Any, scenarios: Iterable, out_dir: str | os.PathLike, *,
                       sim_config=None) -> list[Path]:
    """Paper Fig. 3: one PNG per scenario with the ego (blue) and opponent (red) paths,
    ``<out_dir>/trajectory_<scenario id>.png``, titled with the outcome."""
    from f1tenth_h2h.evaluation.episode import run_episode, trajectory_figure

    plt = _pyplot()
    spec = AgentSpec.coerce(agent)
    paths = []
    for sc in scenarios:
        ep = run_episode(spec, sc, sim_config=sim_config)
        fig = trajectory_figure(ep["track"], ep["ego"], ep["opponent"],
                                title=_scenario_title(sc, ep["outcome"].get("outcome", "?")))
        paths.append(_save_figure(fig, Path(out_dir) / f"trajectory_{slugify(sc.scenario_id)}.png"))
        plt.close(fig)
    return paths


def overtake_gif(agent: Any, scenarios: Sequence, out: str | os.PathLike, *, max_tries: int = 80, fps: int = 20,
                 frame_every: int = 2, sim_config=None, render_options: dict | None = None) -> Path | None:
    """Animate the first of ``scenarios`` (at most ``max_tries`` tried) in which the agent
    overtakes, as a GIF at ``out``: by default through the chase camera (a 15 m window
    around the ego, the HUD with time, speeds, gap and outcome, the whole map as an inset;
    ``render_options`` go to the `Renderer`). The tries run batched (`evaluate`); only the
    chosen one is rendered. Returns None, with a warning, when none of them is an overtake."""
    from f1tenth_h2h.envs.rendering import save_animation
    from f1tenth_h2h.evaluation.episode import run_episode
    from f1tenth_h2h.evaluation.head_to_head import evaluate

    spec = AgentSpec.coerce(agent)
    tried = list(scenarios)[:max_tries]
    if not tried:
        raise ValueError("overtake_gif: no scenarios given")
    records = evaluate(spec, tried, workers=1, progress=False, sim_config=sim_config).records
    hit = next((i for i, r in enumerate(records) if r["outcome"] == "overtake"), None)
    if hit is None:
        outcomes = {o: sum(r["outcome"] == o for r in records) for o in {r["outcome"] for r in records}}
        warnings.warn(f"overtake_gif: {spec.agent} overtakes in none of the {len(tried)} scenarios tried "
                      f"({outcomes}); no GIF written", stacklevel=2)
        return None
    sc = tried[hit]
    ep = run_episode(spec, sc, render=True, frame_every=frame_every, sim_config=sim_config,
                     render_options=render_options)
    if ep["outcome"].get("outcome") != "overtake":
        warnings.warn(f"overtake_gif: {sc.scenario_id} was an overtake in the batched run but "
                      f"{ep['outcome'].get('outcome')!r} when rendered; saving it anyway", stacklevel=2)
    return save_animation(ep["frames"], out, fps=fps)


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
