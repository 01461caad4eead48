"""Comparison and ablation tables, the cell cache, figures and results.md, on a procedural track."""
from __future__ import annotations

import csv
import importlib
import json
import pickle

import numpy as np
import pytest

from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.evaluation.report import (
    AgentSpec,
    ablation_table,
    comparison_tables,
    overtake_gif,
    plot_training_curves,
    trajectory_figures,
    write_report,
)
from f1tenth_h2h.evaluation.tables import PAPER_UNSEEN, track_scenarios

TRACK = "procedural:3"
AGENTS = {"Expert": "pure_pursuit", "FTG": ("follow_the_gap", {})}
OPTIONS = dict(tracks=[TRACK], unseen_tracks=[TRACK], limit=2, workers=1, progress=False,
               timed_kwargs={"max_time": 30.0})


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def no_evaluation(monkeypatch):
    """Make any evaluation fail, so a test can tell a cache hit from a recomputation."""
    def boom(*args, **kwargs):
        raise AssertionError("recomputed a cell that should have come from the cache")

    # the package re-exports the functions; patch them where report.py looks them up
    monkeypatch.setattr(importlib.import_module("f1tenth_h2h.evaluation.head_to_head"), "evaluate", boom)
    monkeypatch.setattr(importlib.import_module("f1tenth_h2h.evaluation.timed_trial"), "timed_trial", boom)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return out, comparison_tables(AGENTS, out, **OPTIONS)


def test_comparison_tables_rows_and_files(report):
    out, tables = report
    assert list(tables) == ["timed_trials", "head_to_head", "unseen_opponent"]
    for name in tables:
        for ext in ("csv", "md", "json"):
            assert (out / f"{name}.{ext}").is_file()
    timed = read_csv(out / "timed_trials.csv")
    assert [(r["agent"], r["track"]) for r in timed] == [("Expert", TRACK), ("FTG", TRACK)]
    assert all(r["completed"] == "True" and float(r["lap_time_s"]) < 30.0 for r in timed)
    assert timed[0]["paper_lap_time_s"] == ""  # the paper has no procedural track
    h2h = tables["head_to_head"].rows
    assert [r["agent"] for r in h2h] == ["Expert", "FTG"] and all(r["scenarios"] == 2 for r in h2h)
    for r in h2h:  # safety counts overtakes and follows; every episode is one of three outcomes
        overtakes = round(r["overtake_pct"] * r["scenarios"] / 100)
        assert r["safety_pct"] == pytest.approx(100 * (overtakes + r["follows"]) / r["scenarios"])
        assert overtakes + r["follows"] + r["collisions"] == r["scenarios"]
    records = read_csv(out / "records" / "Expert" / "procedural_3_grid.csv")
    assert len(records) == 2 and {r["track"] for r in records} == {TRACK}
    unseen = tables["unseen_opponent"].rows
    assert [(r["agent"], r["track"]) for r in unseen] == [
        ("Expert", TRACK), ("Expert", "all novel tracks"), ("FTG", TRACK), ("FTG", "all novel tracks")]
    assert (unseen[1]["paper_safety_pct"], unseen[1]["paper_overtake_pct"], unseen[1]["paper_mean_speed"]) \
        == PAPER_UNSEEN["expert"]
    assert unseen[3]["paper_safety_pct"] == ""  # "FTG" has no paper row
    meta = json.loads((out / "head_to_head.json").read_text())["meta"]
    assert meta["scenarios"] == {"Expert": {TRACK: 2}, "FTG": {TRACK: 2}}
    assert (meta["limit"], meta["subset_seed"], meta["cells_computed"]) == (2, 0, 2)
    assert "procedural_grid_v1" in meta["scenario_sources"][f"grid:{TRACK}"]


def test_rerun_reads_cells_back_and_a_new_limit_recomputes(report, monkeypatch):
    out, first = report
    no_evaluation(monkeypatch)
    again = comparison_tables(AGENTS, out, **OPTIONS)
    for name, table in again.items():
        assert table.rows == first[name].rows
        assert (table.meta["cells_computed"], table.meta["cells_cached"]) == (0, 2)
    with pytest.raises(AssertionError, match="recomputed"):
        comparison_tables(AGENTS, out, **{**OPTIONS, "limit": 1, "tables": ["head_to_head"]})


def test_ablation_shares_cells_and_puts_table_iv_beside(report, monkeypatch):
    out, tables = report
    no_evaluation(monkeypatch)  # the same agents on the same track: every cell is already there
    table = ablation_table({"GRU (BC)": "pure_pursuit", "No Norm.": "follow_the_gap"}, out, track=TRACK,
                           limit=2, workers=1, progress=False, timed_kwargs={"max_time": 30.0})
    gru, no_norm = table.rows
    assert (gru["paper_mean_speed"], gru["paper_lap_time_s"], gru["paper_overtake_pct"], gru["paper_safety_pct"]) \
        == (6.7, 62.7, 62.8, 82.8)
    assert (no_norm["paper_lap_time_s"], no_norm["paper_safety_pct"]) == ("--", 21.1)
    assert gru["safety_pct"] == tables["head_to_head"].rows[0]["safety_pct"]
    assert gru["lap_time_s"] == tables["timed_trials"].rows[0]["lap_time_s"]
    assert table.meta["cells_cached"] == 4 and (out / "ablation.md").is_file()
    md = write_report(out, {**tables, "ablation": table}, figures={"curves": out / "curves.png", "gif": None})
    text = md.read_text()
    assert text.count("\n## ") == 5 and "seeded subset (limit 2, seed 0)" in text
    assert "![curves](curves.png)" in text and "gif: not produced" in text


def test_agent_spec_forms_pickling_and_fingerprint(tmp_path):
    from f1tenth_h2h.agents import make_agent
    from f1tenth_h2h.agents.pure_pursuit import PurePursuit
    from f1tenth_h2h.track.lookup import load_track

    assert AgentSpec.coerce("lattice") == AgentSpec("lattice")
    assert AgentSpec.coerce(("learned", {"path": tmp_path / "p.ckpt"})).kwargs == {"path": str(tmp_path / "p.ckpt")}
    assert AgentSpec.coerce(PurePursuit).agent == "f1tenth_h2h.agents.pure_pursuit:PurePursuit"
    with pytest.raises(AgentError, match="AgentSpec"):
        AgentSpec.coerce(3.5)
    spec = pickle.loads(pickle.dumps(AgentSpec("pure_pursuit", {"line": "left"})))
    agent = make_agent(spec, track=load_track(TRACK), line="center")
    assert isinstance(agent, PurePursuit)
    policy = tmp_path / "policy.ckpt"
    policy.write_bytes(b"one")
    before = AgentSpec("learned", {"path": policy}).fingerprint()
    policy.write_bytes(b"two")  # a retrained checkpoint is another agent
    assert AgentSpec("learned", {"path": policy}).fingerprint() != before


def test_track_scenarios_sources():
    grid, source = track_scenarios(TRACK, "grid")
    assert len(grid) == 36 and set(grid.tracks) == {TRACK} and source == "set procedural_grid_v1"
    ftg, source = track_scenarios(TRACK, "ftg", limit=5, seed=1)
    assert len(ftg) == 5 and {sc.opponent for sc in ftg} == {"follow_the_gap"} and source.startswith("generated")


def test_training_curves_skip_missing_files(tmp_path):
    bc = tmp_path / "bc.csv"
    bc.write_text("epoch,train_loss,val_loss,train_steer_mse,train_speed_mse,val_steer_mse,val_speed_mse,seconds\n"
                  "1,0.5,0.6,0.1,1,0.1,1,2\n2,0.2,0.3,0.1,1,0.1,1,2\n3,0.1,,0.1,1,0.1,1,2\n")
    ppo = tmp_path / "ppo.csv"
    ppo.write_text("iteration,timesteps,episodes,safety_pct,overtake_pct,collision_pct,mean_episode_reward,seconds\n"
                   "0,0,0,80,60,20,1.0,5\n1,100,36,90,50,10,1.5,5\n")
    with pytest.warns(UserWarning, match="missing.csv does not exist"):
        path = plot_training_curves({"GRU": bc, "MLP": tmp_path / "missing.csv"}, {"PPO": ppo},
                                    tmp_path / "fig" / "curves.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.warns(UserWarning, match="no training curve"), pytest.warns(UserWarning, match="none.csv"):
        assert plot_training_curves({"x": tmp_path / "none.csv"}, {}, tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_training_curves_mark_single_points_and_leave_out_empty_panels(tmp_path):
    from PIL import Image

    from f1tenth_h2h.evaluation.report import read_curve_columns, training_curves_figure

    ppo = tmp_path / "ppo.csv"  # the smoke preset: one PPO iteration, no BC curve
    ppo.write_text("iteration,safety_pct,overtake_pct\n0,80,60\n")
    fig = training_curves_figure({}, {"PPO": read_curve_columns(ppo)})
    assert len(fig.axes) == 1 and fig.axes[0].get_title() == "(a) PPO fine-tuning"
    assert all(line.get_marker() == "o" or line.get_marker() == "s" for line in fig.axes[0].get_lines())
    one = plot_training_curves({}, {"PPO": ppo}, tmp_path / "one.png")
    with Image.open(one) as img:
        assert img.size[0] < 1.6 * img.size[1]  # one panel, not a blank one beside it
    long = {"iteration": np.arange(100.0), "safety_pct": np.full(100, 50.0), "overtake_pct": np.full(100, 40.0)}
    both = training_curves_figure({"GRU": {"epoch": np.arange(1.0, 4.0), "train_loss": np.array([0.5, 0.2, 0.1])}},
                                  {"PPO": long})
    assert len(both.axes) == 2 and both.axes[1].get_lines()[0].get_marker() in (None, "None", "")


def test_overtake_gif_and_trajectory_figure(tmp_path):
    from PIL import Image

    grid, _ = track_scenarios(TRACK, "grid")
    short = [sc.replace(duration=3.0) for sc in list(grid)[:3]]  # FTG passes in the first (known answer)
    gif = overtake_gif("follow_the_gap", short, tmp_path / "overtake.gif", frame_every=6)
    with Image.open(gif) as img:
        assert img.n_frames >= 10
    blink = [sc.replace(duration=0.5) for sc in list(grid)[:2]]  # 3 m behind, 0.5 s: no one passes
    with pytest.warns(UserWarning, match="overtakes in none of the 2"):
        assert overtake_gif("pure_pursuit", blink, tmp_path / "none.gif") is None
    (png,) = trajectory_figures("follow_the_gap", short[:1], tmp_path / "figs")
    assert png.name == "trajectory_procedural_3_grid_0000.png" and png.stat().st_size > 10_000
