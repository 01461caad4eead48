"""The paper-table helpers: rows, paper columns, files written."""
from __future__ import annotations

import json

import pytest

from f1tenth_h2h.evaluation.tables import (
    PAPER_H2H,
    head_to_head_table,
    timed_trial_table,
    unseen_opponent_table,
    write_table,
)



def test_timed_trial_table_and_files(tmp_path):
    rows = timed_trial_table("pure_pursuit", ["procedural:3"], max_time=40.0)
    assert rows[0]["track"] == "procedural:3" and rows[0]["completed"]
    md = write_table(rows, tmp_path, "timed", meta={"agent": "pure_pursuit"})
    assert md.startswith("| track | lap_time_s")
    assert (tmp_path / "timed.csv").exists()
    assert json.loads((tmp_path / "timed.json").read_text())["meta"]["agent"] == "pure_pursuit"


@pytest.mark.paper_tracks
def test_head_to_head_and_unseen_tables_on_subsets(tmp_path):
    rows = head_to_head_table("pure_pursuit", ["Austin"], paper="expert", workers=1, limit=3, out_dir=tmp_path,
                              progress=False)
    assert rows[0]["scenarios"] == 3
    assert (rows[0]["paper_safety_pct"], rows[0]["paper_overtake_pct"]) == PAPER_H2H["expert"]["Austin"]
    assert (tmp_path / "Austin_records.csv").exists()
    rows = unseen_opponent_table("pure_pursuit", ["Hockenheim"], paper="expert", workers=1, limit=2, progress=False)
    assert [r["track"] for r in rows] == ["Hockenheim", "all novel tracks"]
    assert rows[-1]["scenarios"] == 2 and rows[-1]["paper_mean_speed"] == 6.6
