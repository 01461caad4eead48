"""The report's cells: one agent on one track in one table, evaluated once and cached on disk.

A cell is a timed trial, a head-to-head grid, or an unseen Follow-the-Gap grid. Each
finished cell is stored as ``<cache_dir>/<table>/<track>/<agent>-<digest>.json``, where the
digest covers everything its result depends on (`_cell_key`); a rerun reads it back.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from f1tenth_h2h.agents.spec import AgentSpec, slugify
from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.evaluation.tables import timed_row, track_scenarios
from f1tenth_h2h.fingerprints import jsonable


@dataclass(frozen=True)
class ReportSettings:
    """How a report evaluates its cells, shared by every table of one call.

    Args:
        limit: scenarios drawn per track and grid with ``seed`` (0 = all: 720 / 240).
        seed: seed of the ``limit`` subset.
        workers: processes for evaluation (and for the timed trials).
        batch_size: scenarios simulated together (a chunk's worlds share one simulator seed).
        progress: show tqdm bars.
        sim_config: simulator options (None = the default 40 Hz).
        timed_kwargs: extra `timed_trial` arguments (``max_time``, ``s0``, ``line``).
        cache_dir: finished cells (default ``<out_dir>/cells``); share it to reuse cells.
        backend: `evaluate`'s backend (``"local"``, ``"process"``, ``"ray"``; None = by workers).
    """

    limit: int = 0
    seed: int = 0
    workers: int = 2
    batch_size: int = 40
    progress: bool = True
    sim_config: Any = None
    timed_kwargs: Mapping[str, Any] | None = None
    cache_dir: Any = None
    backend: Any = None

    def __post_init__(self) -> None:
        if isinstance(self.limit, bool) or not isinstance(self.limit, int) or self.limit < 0:
            raise ValueError(f"limit: expected an integer >= 0 (0 = every scenario), got {self.limit!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ValueError(f"workers: expected an integer >= 1, got {self.workers!r}")
        object.__setattr__(self, "timed_kwargs", dict(self.timed_kwargs or {}))

    @classmethod
    def coerce(cls, settings: "ReportSettings | None", options: Mapping[str, Any], owner: str) -> "ReportSettings":
        """``settings`` (default `ReportSettings()`) with the keyword ``options`` of ``owner`` replacing fields."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - names)
        if unknown:
            raise TypeError(f"{owner}() got unexpected keyword arguments {unknown}; "
                            f"the ReportSettings fields are {sorted(names)}")
        base = settings if settings is not None else cls()
        if not isinstance(base, cls):
            raise TypeError(f"{owner}(settings=...): expected a ReportSettings, got {type(base).__name__}")
        return dataclasses.replace(base, **options) if options else base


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
class CellRunner:
    """Runs (or reads back) the cells of one report call under its `ReportSettings`."""

    out_dir: Path
    cells: _Cells
    settings: ReportSettings
    sources: dict = field(default_factory=dict)

    @classmethod
    def open(cls, out_dir, settings: ReportSettings) -> "CellRunner":
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        root = Path(settings.cache_dir) if settings.cache_dir is not None else out / "cells"
        return cls(out, _Cells(root), settings)

    def with_limit(self, limit: int) -> "CellRunner":
        """The same cells and sources with another scenario ``limit`` (the unseen-opponent grids')."""
        return CellRunner(self.out_dir, self.cells, dataclasses.replace(self.settings, limit=limit), self.sources)

    def timed(self, specs: Mapping[str, AgentSpec], tracks: Sequence[str]) -> dict[tuple[str, str], dict]:
        """Timed-trial cells for every (label, track); missing ones run in parallel."""
        from tqdm.auto import tqdm

        s = self.settings
        out, todo = {}, []
        for label, spec in specs.items():
            for track in tracks:
                key = _cell_key("timed_trials", spec, track, sim_config=repr(s.sim_config), **s.timed_kwargs)
                path = self.cells.path("timed_trials", track, spec, key)
                doc = self.cells.load(path, key)
                if doc is None:
                    todo.append((label, track, spec, key, path))
                else:
                    out[label, track] = doc
        names = "/".join(dict.fromkeys(label for label, *_ in todo))
        bar = tqdm(total=len(todo), desc=f"timed trials {names}", unit="lap", disable=not s.progress or not todo)

        def finish(item, result, seconds):
            label, track, spec, key, path = item
            doc = {"row": timed_row(track, result), "seconds": seconds}
            out[label, track] = self.cells.save(path, key, doc)
            bar.update(1)

        if s.workers > 1 and len(todo) > 1:
            from concurrent.futures import as_completed

            from f1tenth_h2h.workers import process_pool

            with process_pool(min(s.workers, len(todo))) as pool:
                futures = {pool.submit(_timed_cell, item[2], item[1], s.sim_config, s.timed_kwargs): item
                           for item in todo}
                for fut in as_completed(futures):
                    finish(futures[fut], *fut.result())
        else:
            for item in todo:
                finish(item, *_timed_cell(item[2], item[1], s.sim_config, s.timed_kwargs))
        bar.close()
        return out

    def grid(self, table: str, kind: str, label: str, spec: AgentSpec, track: str) -> dict:
        """One head-to-head cell (``kind`` "grid" or "ftg"): summary row and per-scenario records."""
        from f1tenth_h2h.evaluation.head_to_head import evaluate
        from f1tenth_h2h.evaluation.metrics import aggregate, write_csv

        s = self.settings
        scenarios, source = track_scenarios(track, kind, limit=s.limit, seed=s.seed)
        self.sources[f"{kind}:{track}"] = source
        # batch_size is in the key because a chunk's worlds share one simulator seed
        key = _cell_key(table, spec, track, scenarios, sim_config=repr(s.sim_config), limit=s.limit,
                        seed=s.seed, batch_size=s.batch_size)
        path = self.cells.path(table, track, spec, key)
        doc = self.cells.load(path, key)
        if doc is None:
            start = time.perf_counter()
            extra = {} if s.backend is None else {"backend": s.backend}  # records are the same on all
            res = evaluate(spec, scenarios, workers=s.workers, batch_size=s.batch_size,
                           progress=s.progress, sim_config=s.sim_config,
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


def agent_specs(agents: Mapping[str, Any]) -> dict[str, AgentSpec]:
    """Label -> `AgentSpec` for a report's agents (each coerced, so cells can fingerprint them)."""
    if not isinstance(agents, Mapping) or not agents:
        raise AgentError(f"agents: expected a non-empty mapping label -> agent spec, got {agents!r}")
    return {str(label): AgentSpec.coerce(spec) for label, spec in agents.items()}
