"""The paper's tables (timed trials, head-to-head) for an agent, beside the paper's numbers."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Sequence

from f1tenth_h2h.evaluation.metrics import markdown_table, write_csv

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


def timed_trial_table(agent: Any, tracks: Sequence[str] = PAPER_TRACKS, paper: str | None = None,
                      **kwargs: Any) -> list[dict[str, Any]]:
    """One standing-start lap per track; rows with the paper's figures when ``paper`` names a method."""
    from f1tenth_h2h.evaluation.timed_trial import timed_trial

    rows = []
    for name in tracks:
        out = timed_trial(agent, name, **kwargs)
        row = {"track": name, "lap_time_s": out["lap_time"], "mean_speed": out["mean_speed"],
               "completed": out["completed"], "crashed": out["crashed"], "peak_lat_acc": out["peak_lat_acc"]}
        if paper and name in PAPER_TIMED.get(paper, {}):
            row["paper_lap_time_s"], row["paper_mean_speed"] = PAPER_TIMED[paper][name]
        rows.append(row)
    return rows


def head_to_head_table(agent: Any, tracks: Sequence[str] = PAPER_TRACKS, paper: str | None = None,
                       workers: int = 2, limit: int = 0, out_dir: str | os.PathLike | None = None,
                       **kwargs: Any) -> list[dict[str, Any]]:
    """Evaluate on each track's ``<track>_grid_v1`` set; one summary row per track.

    With ``out_dir`` the per-scenario records go to ``<out_dir>/<track>_records.csv``.
    """
    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.scenarios import load_scenario_set

    rows = []
    for name in tracks:
        scenarios = load_scenario_set(f"{name.lower()}_grid_v1")
        if limit:
            scenarios = scenarios.subset(limit, seed=0)
        start = time.perf_counter()
        res = evaluate(agent, scenarios, workers=workers, **kwargs)
        s = res.summary
        row = {"track": name, "scenarios": s["episodes"], "safety_pct": s["safety_pct"],
               "overtake_pct": s["overtake_pct"], "overtakes": s["overtakes"], "follows": s["follows"],
               "collisions": s["collisions"], "car_collisions": s["car_collisions"],
               "wall_collisions": s["wall_collisions"], "mean_speed": s["mean_speed"],
               "peak_lat_acc_max": s["peak_lat_acc_max"], "seconds": time.perf_counter() - start}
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
    from f1tenth_h2h.scenarios import load_scenario_set

    rows, records = [], []
    for name in tracks:
        scenarios = load_scenario_set(f"{name.lower()}_ftg_v1")
        if limit:
            scenarios = scenarios.subset(limit, seed=0)
        res = evaluate(agent, scenarios, workers=workers, **kwargs)
        records += res.records
        rows.append(_unseen_row(name, res.summary))
        if out_dir is not None:
            res.to_csv(Path(out_dir) / f"{name}_ftg_records.csv")
    row = _unseen_row("all novel tracks", aggregate(records))
    if paper in PAPER_UNSEEN:
        row["paper_safety_pct"], row["paper_overtake_pct"], row["paper_mean_speed"] = PAPER_UNSEEN[paper]
    return rows + [row]


def _unseen_row(name: str, s: dict[str, Any]) -> dict[str, Any]:
    return {"track": name, "scenarios": s["episodes"], "safety_pct": s["safety_pct"],
            "overtake_pct": s["overtake_pct"], "collisions": s["collisions"], "mean_speed": s["mean_speed"],
            "opponent_faults": s["opponent_faults"]}


def write_table(rows: list[dict[str, Any]], out_dir: str | os.PathLike, name: str, meta: dict | None = None) -> str:
    """Write ``<name>.csv``, ``<name>.md`` (and ``<name>.json`` with ``meta``); return the Markdown."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / f"{name}.csv")
    md = markdown_table(rows, list(rows[0]))
    (out / f"{name}.md").write_text(md + "\n")
    if meta is not None:
        (out / f"{name}.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1, default=str))
    return md
