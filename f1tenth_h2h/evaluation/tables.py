"""The paper's tables (timed trials, head-to-head) for an agent, beside the paper's numbers."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Sequence

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.errors import ScenarioError
from f1tenth_h2h.evaluation.metrics import markdown_table, write_csv
from f1tenth_h2h.scenarios import load_scenario_set
from f1tenth_h2h.scenarios.grids import set_name, standard_set
from f1tenth_h2h.scenarios.standard_sets import track_length

PAPER_TRACKS = ("Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring")
NOVEL_TRACKS = PAPER_TRACKS[1:]

PAPER_TIMED = {  # lap time s, mean speed m/s (paper Table I)
    "expert": {"Austin": (63.2, 6.7), "Hockenheim": (53.2, 6.8), "MoscowRaceway": (50.6, 6.5), "Nuerburgring": (64.7, 6.9)},
    "bc": {"Austin": (62.7, 6.7), "Hockenheim": (52.5, 6.9), "MoscowRaceway": (47.7, 6.8), "Nuerburgring": (63.7, 7.0)},
    "ppo": {"Austin": (48.7, 8.7), "Hockenheim": (41.1, 8.8), "MoscowRaceway": (38.5, 8.5), "Nuerburgring": (50.2, 8.9)},
}
PAPER_H2H = {  # safety %, overtake % on the 720 grid (paper Table II)
    "expert": {"Austin": (89.3, 86.1), "Hockenheim": (91.8, 90.6), "MoscowRaceway": (87.2, 83.5), "Nuerburgring": (92.8, 92.4)},
    "bc": {"Austin": (82.8, 62.8), "Hockenheim": (78.6, 66.1), "MoscowRaceway": (76.7, 69.0), "Nuerburgring": (81.5, 74.6)},
    "ppo": {"Austin": (98.1, 96.1), "Hockenheim": (97.5, 97.1), "MoscowRaceway": (97.1, 96.8), "Nuerburgring": (97.9, 97.5)},
}

PAPER_UNSEEN = {  # safety %, overtake %, mean speed m/s against Follow-the-Gap, novel tracks (Table III)
    "expert": (93.9, 59.6, 6.6), "bc": (91.0, 49.0, 6.5), "ppo": (91.7, 85.7, 8.3),
}

PAPER_ABLATION = {  # BC variants on Austin (paper Table IV): speed m/s, lap time s, overtake %, safety %
    # keys are `f1tenth_h2h.policies.network.VARIANTS` names; None = no completed lap ("--" in the paper)
    "no_norm": (None, None, 16.3, 21.1),
    "linear_norm": (6.4, 64.9, 47.0, 73.3),
    "mlp": (6.9, 60.9, 67.6, 70.4),
    "transformer": (6.6, 63.8, 73.1, 80.6),
    "gru": (6.7, 62.7, 62.8, 82.8),
}


def track_scenarios(track: str, kind: str = "grid", limit: int = 0, seed: int = 0):
    """The ``grid`` (Pure Pursuit, 720) or ``ftg`` (Follow-the-Gap, 240) scenarios of a track.

    The shipped ``<track>_<kind>_v1`` set when there is one; a procedural track's grid is its
    part of ``procedural_grid_v1``; any other track gets the same grid laid out on the fly.
    ``limit`` > 0 draws that many (at most all) with ``seed``. Returns ``(ScenarioSet, source)``.
    """
    if kind not in ("grid", "ftg"):
        raise ScenarioError(f"kind: expected 'grid' or 'ftg', got {kind!r}")
    name = set_name(track, kind)
    try:
        scenarios, source = load_scenario_set(name), f"set {name}"
    except ScenarioError:
        if kind == "grid" and track.startswith("procedural:"):
            scenarios = load_scenario_set("procedural_grid_v1").filter(track=track)
            source = "set procedural_grid_v1"
        else:
            scenarios, source = standard_set(kind, track, track_length(track)), f"generated {name}"
    if limit:
        scenarios = scenarios.subset(min(int(limit), len(scenarios)), seed=seed)
        source += f" [subset {len(scenarios)} seed={seed}]"
    return scenarios, source


def timed_trial_table(agent: Any, tracks: Sequence[str] = PAPER_TRACKS, paper: str | None = None,
                      **kwargs: Any) -> list[dict[str, Any]]:
    """One standing-start lap per track; rows with the paper's figures when ``paper`` names a method."""
    from f1tenth_h2h.evaluation.timed_trial import timed_trial

    rows = []
    for name in tracks:
        row = timed_row(name, timed_trial(agent, name, **kwargs))
        if paper and name in PAPER_TIMED.get(paper, {}):
            row["paper_lap_time_s"], row["paper_mean_speed"] = PAPER_TIMED[paper][name]
        rows.append(row)
    return rows


def timed_row(track: str, out: dict[str, Any]) -> dict[str, Any]:
    """A timed-trial table row from `timed_trial`'s result."""
    return {"track": track, "lap_time_s": out["lap_time"], "mean_speed": out["mean_speed"],
            "completed": out["completed"], "crashed": out["crashed"], "peak_lat_acc": out["peak_lat_acc"]}


def h2h_row(track: str, s: dict[str, Any]) -> dict[str, Any]:
    """A head-to-head table row from an `aggregate` summary (``seconds`` is added by the caller)."""
    return {"track": track, "scenarios": s["episodes"], "safety_pct": s["safety_pct"],
            "overtake_pct": s["overtake_pct"], "overtakes": s["overtakes"], "follows": s["follows"],
            "collisions": s["collisions"], "car_collisions": s["car_collisions"],
            "wall_collisions": s["wall_collisions"], "mean_speed": s["mean_speed"],
            "peak_lat_acc_max": s["peak_lat_acc_max"]}


def head_to_head_table(agent: Any, tracks: Sequence[str] = PAPER_TRACKS, paper: str | None = None,
                       workers: int = 2, limit: int = 0, out_dir: str | os.PathLike | None = None,
                       **kwargs: Any) -> list[dict[str, Any]]:
    """Evaluate on each track's ``<track>_grid_v1`` set; one summary row per track.

    With ``out_dir`` the per-scenario records go to ``<out_dir>/<track>_records.csv``.
    """
    from f1tenth_h2h.evaluation.head_to_head import evaluate

    rows = []
    for name in tracks:
        scenarios, _ = track_scenarios(name, "grid", limit=limit)
        start = time.perf_counter()
        res = evaluate(agent, scenarios, workers=workers, **kwargs)
        row = {**h2h_row(name, res.summary), "seconds": time.perf_counter() - start}
        if paper and name in PAPER_H2H.get(paper, {}):
            row["paper_safety_pct"], row["paper_overtake_pct"] = PAPER_H2H[paper][name]
        rows.append(row)
        if out_dir is not None:
            res.to_csv(Path(out_dir) / f"{name}_records.csv")
    return rows


def unseen_opponent_table(agent: Any, tracks: Sequence[str] = NOVEL_TRACKS, paper: str | None = None,
                          workers: int = 2, limit: int = 0, out_dir: str | os.PathLike | None = None,
                          **kwargs: Any) -> list[dict[str, Any]]:
    """Against the Follow-the-Gap opponent (``<track>_ftg_v1`` sets): a row per track and the aggregate."""
    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.evaluation.metrics import aggregate

    rows, records = [], []
    for name in tracks:
        scenarios, _ = track_scenarios(name, "ftg", limit=limit)
        res = evaluate(agent, scenarios, workers=workers, **kwargs)
        records += res.records
        rows.append(unseen_row(name, res.summary))
        if out_dir is not None:
            res.to_csv(Path(out_dir) / f"{name}_ftg_records.csv")
    row = unseen_row("all novel tracks", aggregate(records))
    if paper in PAPER_UNSEEN:
        row["paper_safety_pct"], row["paper_overtake_pct"], row["paper_mean_speed"] = PAPER_UNSEEN[paper]
    return rows + [row]


def unseen_row(name: str, s: dict[str, Any]) -> dict[str, Any]:
    """An unseen-opponent table row from an `aggregate` summary."""
    return {"track": name, "scenarios": s["episodes"], "safety_pct": s["safety_pct"],
            "overtake_pct": s["overtake_pct"], "collisions": s["collisions"], "mean_speed": s["mean_speed"],
            "opponent_faults": s["opponent_faults"]}


def write_table(rows: list[dict[str, Any]], out_dir: str | os.PathLike, name: str, meta: dict | None = None) -> str:
    """Write ``<name>.csv``, ``<name>.md`` (and ``<name>.json`` with ``meta``), each atomically;
    return the Markdown. Columns are the union of the rows' keys, in first-seen order."""
    if not rows:
        raise ValueError(f"write_table: no rows for table {name!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / f"{name}.csv")
    columns = list(dict.fromkeys(k for r in rows for k in r))
    md = markdown_table(rows, columns)
    atomic_write(out / f"{name}.md", lambda f: f.write(md + "\n"), mode="w")
    if meta is not None:
        text = json.dumps({"meta": meta, "rows": rows}, indent=1, default=str)
        atomic_write(out / f"{name}.json", lambda f: f.write(text), mode="w")
    return md
