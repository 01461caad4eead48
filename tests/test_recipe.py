"""One tiny end-to-end run of recipes/end2race.py (the smoke preset), and its resume."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from f1tenth_h2h.errors import TrainingError
from f1tenth_h2h.training.pipeline import PRESETS, STAGES, ablation_variants, get_preset, run_pipeline

ROOT = Path(__file__).resolve().parents[1]


def _recipe(out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "recipes" / "end2race.py"), "--preset", "smoke", "--out", str(out),
           "--workers", "1", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)


@pytest.mark.paper_tracks
def test_smoke_recipe_runs_every_stage_then_resumes(tmp_path):
    out = tmp_path / "run"
    first = _recipe(out)
    assert first.returncode == 0, first.stderr[-3000:]
    record = json.loads((out / "pipeline.json").read_text())
    assert list(record["stages"]) == list(STAGES)
    assert record["preset"]["name"] == "smoke"
    for path in ("demos/index.json", "bc/gru/policy.ckpt", "bc/gru/curve.csv", "ablation/mlp/policy.ckpt",
                 "ablation/lstm/policy.ckpt", "ppo/gru/policy.ckpt", "ppo/gru/curve.csv", "ppo/lstm/policy.ckpt",
                 "report/results.md", "report/head_to_head.csv", "report/unseen_opponent.md", "report/ablation.csv",
                 "report/training_curves.png"):
        assert (out / path).is_file(), path
    results = (out / "report" / "results.md").read_text()
    for label in ("Expert", "BC", "PPO", "PPO (LSTM)", "Pure Pursuit", "GRU (BC)", "MLP"):
        assert f"| {label} |" in results, label
    assert "seed 0" in results and "Preset `smoke`" in results

    # the same command again: every stage finds its work done (no new BC epochs, PPO iterations or cells)
    curve = (out / "bc" / "gru" / "curve.csv").read_text()
    again = _recipe(out, "--stages", "bc", "ppo", "evaluate")
    assert again.returncode == 0, again.stderr[-3000:]
    assert (out / "bc" / "gru" / "curve.csv").read_text() == curve
    assert "0 cells computed" in (out / "report" / "results.md").read_text()


def test_presets_are_complete_and_paper_scale_is_the_papers():
    assert set(PRESETS) == {"smoke", "quick", "quick_paper", "paper"}
    # the paper method at quick scale: the paper's expert, no noise; ours: our teacher, one DART repeat
    assert (get_preset("quick_paper").expert_kwargs, get_preset("quick_paper").demo_noise_repeats) == ({}, 0)
    assert get_preset("quick").expert_kwargs and get_preset("quick").demo_noise_repeats == 1
    assert get_preset("quick").dagger_rounds == 0 == get_preset("quick_paper").dagger_rounds
    assert get_preset("smoke").dagger_rounds == 1  # the DAgger stage stays exercised end to end
    # ours leans PPO half way back to its BC start (WiSE-FT); the paper method saves PPO's own weights
    assert get_preset("quick").ppo.start_weight == 0.5
    assert get_preset("quick_paper").ppo.start_weight == 0.0 == get_preset("paper").ppo.start_weight
    # ours trains an eighth of its worlds on the mirrored track; the paper's drive Austin only
    assert get_preset("quick").ppo.mirror == 0.125 and get_preset("quick").ppo_lstm.mirror == 0.0
    assert get_preset("quick_paper").ppo.mirror == 0.0 == get_preset("paper").ppo.mirror
    # the paper's exploration std in the paper method, our smaller one in ours
    assert get_preset("quick_paper").ppo.action_std == (0.05, 0.5) == get_preset("paper").ppo.action_std
    assert get_preset("quick").ppo.action_std == get_preset("quick").ppo_lstm.action_std == (0.015, 0.2)
    paper = get_preset("paper")
    assert (paper.bc.epochs, paper.bc.lr) == (500, 1e-4)
    assert (paper.ppo.iterations, paper.ppo.lr, paper.ppo.clip_range, paper.ppo.n_envs) == (500, 1e-5, 0.2, None)
    assert (paper.eval_limit, paper.unseen_limit) == (0, 0)
    assert set(ablation_variants(paper)) == {"no_norm", "linear_norm", "mlp", "transformer", "lstm"}
    assert "gru" in ablation_variants(get_preset("quick"))  # fewer ablation epochs: its own GRU row


def test_unknown_preset_and_stage_are_clear_errors(tmp_path):
    with pytest.raises(TrainingError, match="unknown preset 'fast'"):
        get_preset("fast")
    with pytest.raises(TrainingError, match="unknown stage"):
        run_pipeline("smoke", tmp_path, stages=["train"])


def test_a_run_folder_of_another_preset_is_refused(tmp_path):
    (tmp_path / "pipeline.json").write_text(json.dumps({"preset": {"name": "paper"}, "stages": {}}))
    with pytest.raises(TrainingError, match="preset 'paper', not 'smoke'"):
        run_pipeline("smoke", tmp_path, stages=["demos"])


def test_ablation_select_scores_the_start_and_each_snapshot(tmp_path):
    """`ablation_study.py select` picks among a PPO run's start and snapshots on sampled scenarios."""
    torch = pytest.importorskip("torch")
    from f1tenth_h2h.policies.checkpoint import save_policy
    from f1tenth_h2h.policies.network import End2RaceNet, variant_config

    torch.manual_seed(0)
    start = save_policy(tmp_path / "start.ckpt", End2RaceNet(variant_config("gru")), info={"stage": "bc"})
    run = tmp_path / "ppo"
    (run / "snapshots").mkdir(parents=True)
    for it in (2, 4):
        torch.manual_seed(it)
        save_policy(run / "snapshots" / f"iter_{it:04d}.ckpt", End2RaceNet(variant_config("gru")),
                    info={"stage": "ppo", "iterations": it})
    save_policy(run / "policy.ckpt", End2RaceNet(variant_config("gru")), info={"stage": "ppo", "iterations": 4})
    out = tmp_path / "select.json"
    cmd = [sys.executable, str(ROOT / "recipes" / "ablation_study.py"), "select", str(run), str(start),
           "--out", str(out), "--track", "procedural:3", "--scenarios", "3", "--workers", "1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    doc = json.loads(out.read_text())
    assert list(doc["scores"]) == ["start", "iter_0002", "iter_0004"]  # the final policy is iter_0004
    assert doc["best"] in doc["scores"] and doc["scenarios"] == 3
    assert all(0.0 <= s["safety_pct"] <= 100.0 for s in doc["scores"].values())
    missing = subprocess.run(cmd[:3] + [str(tmp_path / "nowhere"), str(start), "--out", str(out)],
                             capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert missing.returncode != 0 and "snapshots" in missing.stderr


@pytest.mark.paper_tracks
def test_ablation_eval_row_adds_novel_tracks_unseen_opponent_and_lap_starts(tmp_path):
    """`ablation_study.py eval` writes the docs' full row: Austin, the novel grids, the unseen pool, laps per start."""
    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.evaluation.tables import track_scenarios
    from f1tenth_h2h.evaluation.timed_trial import timed_trial

    out = tmp_path / "row.json"
    cmd = [sys.executable, str(ROOT / "recipes" / "ablation_study.py"), "eval", "pure_pursuit", "--out", str(out),
           "--limit", "2", "--tracks", "Hockenheim", "--unseen", "Hockenheim", "MoscowRaceway",
           "--laps", "Hockenheim", "--starts", "0", "100", "--workers", "1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    row = json.loads(out.read_text())
    assert row["limit"] == 2 and row["summary"]["episodes"] == 2
    assert list(row["tracks"]) == ["Hockenheim"] and row["tracks"]["Hockenheim"]["scenarios"] == 2
    assert list(row["unseen"]) == ["Hockenheim", "MoscowRaceway", "all novel tracks"]
    assert row["unseen"]["all novel tracks"]["scenarios"] == 4
    # the same numbers as the library's own calls on the same subsets
    hock = evaluate("pure_pursuit", track_scenarios("Hockenheim", "grid", limit=2)[0]).summary
    assert row["tracks"]["Hockenheim"]["safety_pct"] == pytest.approx(hock["safety_pct"])
    lap = timed_trial("pure_pursuit", "Hockenheim", s0=100.0)
    assert list(row["laps_by_start"]["Hockenheim"]) == ["0", "100"]
    assert row["laps_by_start"]["Hockenheim"]["100"]["completed"] == bool(lap["completed"])
    assert row["laps"]["Hockenheim"] == row["laps_by_start"]["Hockenheim"]["0"]
    assert row["laps_completed"] == sum(v["completed"] for v in row["laps_by_start"]["Hockenheim"].values())
    assert "laps completed:" in done.stdout
    # every scenario's record beside the row, and the unseen pool broken down as Austin is
    records = tmp_path / "row_records"
    assert sorted(p.name for p in records.iterdir()) == [
        "Austin_records.csv", "Hockenheim_ftg_records.csv", "Hockenheim_records.csv", "MoscowRaceway_ftg_records.csv"]
    pool = row["unseen_breakdown"][-1]
    assert pool["r_opp"] == "all" and pool["episodes"] == 4
    assert pool["safety_pct"] == pytest.approx(row["unseen"]["all novel tracks"]["safety_pct"])
    wrong = subprocess.run(cmd[:6] + ["--tracks", "Monza"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert wrong.returncode != 0 and "Monza" in wrong.stderr


def test_ablation_passes_reports_the_pass_geometry_per_cell(tmp_path):
    """`ablation_study.py passes` drives an agent over grid cells and writes each episode's pass geometry."""
    out = tmp_path / "passes.json"
    cmd = [sys.executable, str(ROOT / "recipes" / "ablation_study.py"), "passes", "follow_the_gap", "--out", str(out),
           "--track", "procedural:3", "--cells", "center:0.4", "left:0.8", "--every", "40"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    doc = json.loads(out.read_text())
    assert list(doc["cells"]) == ["center:0.4", "left:0.8"] and doc["track"] == "procedural:3"
    for cell in doc["cells"].values():
        assert cell["summary"]["episodes"] == len(cell["episodes"]) >= 1
        assert {"entry_separation", "min_separation", "ego_closing", "outcome"} <= set(cell["episodes"][0])
    bad = subprocess.run(cmd[:4] + ["--out", str(out), "--track", "procedural:3", "--cells", "middle:0.5"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert bad.returncode != 0 and "no cell" in bad.stderr


def test_ablation_interpolate_writes_the_weighted_policy_and_names_bad_input(tmp_path):
    """`ablation_study.py interpolate` saves (1 - w)·policy + w·start and records both files' sha256."""
    torch = pytest.importorskip("torch")
    from f1tenth_h2h.fingerprints import sha256_file
    from f1tenth_h2h.policies.checkpoint import load_policy, save_policy
    from f1tenth_h2h.policies.network import End2RaceNet, variant_config

    torch.manual_seed(0)
    start = save_policy(tmp_path / "start.ckpt", End2RaceNet(variant_config("gru")), info={"stage": "bc"})
    torch.manual_seed(1)
    tuned = save_policy(tmp_path / "ppo.ckpt", End2RaceNet(variant_config("gru")), info={"stage": "ppo"})
    out = tmp_path / "half.ckpt"
    cmd = [sys.executable, str(ROOT / "recipes" / "ablation_study.py"), "interpolate", str(out), str(tuned), str(start),
           "--start-weight", "0.25"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    got, info = load_policy(out)
    a, b = load_policy(tuned)[0].state_dict(), load_policy(start)[0].state_dict()
    for k, v in got.state_dict().items():
        torch.testing.assert_close(v, 0.75 * a[k] + 0.25 * b[k])
    assert info["stage"] == "ppo" and info["interpolated"]["start_weight"] == 0.25
    assert info["interpolated"]["start_sha256"] == sha256_file(start)
    lstm = save_policy(tmp_path / "lstm.ckpt", End2RaceNet(variant_config("lstm")))
    bad = subprocess.run(cmd[:3] + [str(out), str(tuned), str(lstm)], capture_output=True, text=True, timeout=120,
                         cwd=ROOT)
    assert bad.returncode != 0 and "interpolate:" in bad.stderr and "architectures" in bad.stderr


def test_ablation_soup_writes_the_mean_policy_and_names_bad_input(tmp_path):
    """`ablation_study.py soup` saves the uniform mean of its policies and records each file's sha256."""
    torch = pytest.importorskip("torch")
    from f1tenth_h2h.fingerprints import sha256_file
    from f1tenth_h2h.policies.checkpoint import load_policy, save_policy
    from f1tenth_h2h.policies.network import End2RaceNet, variant_config

    paths = []
    for seed in range(3):
        torch.manual_seed(seed)
        paths.append(save_policy(tmp_path / f"ppo_s{seed}.ckpt", End2RaceNet(variant_config("gru")),
                                 info={"stage": "ppo"}))
    out = tmp_path / "soup.ckpt"
    cmd = [sys.executable, str(ROOT / "recipes" / "ablation_study.py"), "soup", str(out), *map(str, paths)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    got, info = load_policy(out)
    members = [load_policy(p)[0] for p in paths]
    for name, x in got.named_parameters():
        torch.testing.assert_close(x, sum(dict(m.named_parameters())[name] for m in members) / 3)
    assert info["stage"] == "ppo" and [m["sha256"] for m in info["soup"]] == [sha256_file(p) for p in paths]
    lstm = save_policy(tmp_path / "lstm.ckpt", End2RaceNet(variant_config("lstm")))
    bad = subprocess.run(cmd[:4] + [str(paths[0]), str(lstm)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert bad.returncode != 0 and "soup:" in bad.stderr and "architectures" in bad.stderr


def test_ablation_cells_compares_two_agents_of_a_report(tmp_path):
    """`ablation_study.py cells` counts and names the cells where one agent of a report is below another."""
    from f1tenth_h2h.evaluation.metrics import write_csv

    def rec(outcome, r_opp="center", alpha=0.8):
        return {"outcome": outcome, "collision_kind": "car" if outcome == "collision" else "", "gap": 0.0,
                "time": 3.0, "r_opp": r_opp, "alpha_opp": alpha}

    records = tmp_path / "records"
    write_csv([rec("overtake"), rec("collision"), rec("overtake", "left")], records / "PPO" / "Austin_grid.csv")
    write_csv([rec("overtake"), rec("overtake"), rec("follow", "left")], records / "BC" / "Austin_grid.csv")
    cmd = [sys.executable, str(ROOT / "recipes" / "ablation_study.py"), "cells", str(records)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "PPO below BC in safety_pct: 1 of 2 cells" in done.stdout
    assert "Austin_grid center α 0.8: 50.0 against 100.0 (2 scenarios)" in done.stdout
    assert "PPO below BC in overtake_pct: 1 of 2 cells" in done.stdout
    bad = subprocess.run(cmd + ["--baseline", "Expert"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert bad.returncode != 0 and "cells: no records file" in bad.stderr
