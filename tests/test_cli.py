"""The f1tenth-h2h command line, run in-process and once as the installed console script."""
from __future__ import annotations

import shutil
import subprocess

import pytest

from f1tenth_h2h.cli import main


def test_tracks_list_names_procedural(capsys):
    assert main(["tracks", "list"]) == 0
    out = capsys.readouterr().out
    assert "Austin" in out and "procedural:<seed>" in out


def test_tracks_show_procedural(capsys, tmp_path):
    png = tmp_path / "t.png"
    assert main(["tracks", "show", "procedural:2", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "length" in out and "line center" in out and png.stat().st_size > 0


def test_unknown_track_is_a_clear_error(capsys):
    assert main(["tracks", "show", "Austinn"]) == 2
    err = capsys.readouterr().err
    assert "unknown track 'Austinn'" in err


def test_bench_prints_throughput(capsys):
    assert main(["bench", "--track", "procedural:2", "--worlds", "1", "--seconds", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "two-car steps/s" in out and "single 1440-beam scan" in out


def test_demo_writes_gif(tmp_path, capsys):
    gif = tmp_path / "demo.gif"
    assert main(["demo", "--out", str(gif), "--seconds", "0.5"]) == 0
    assert gif.stat().st_size > 0


@pytest.mark.skipif(shutil.which("f1tenth-h2h") is None, reason="console script not installed")
def test_console_script_help():
    out = subprocess.run(["f1tenth-h2h", "--help"], capture_output=True, text=True, check=True).stdout
    for word in ("tracks", "bench", "demo", "evaluate", "scenarios"):
        assert word in out


def test_export_writes_torchscript_and_refuses_a_non_checkpoint(tmp_path, capsys):
    pytest.importorskip("torch")
    from f1tenth_h2h.policies import End2RaceNet, save_policy, variant_config

    ckpt = save_policy(tmp_path / "p.ckpt", End2RaceNet(variant_config("mlp")))
    assert main(["export", str(ckpt), str(tmp_path / "p.pt")]) == 0
    assert (tmp_path / "p.pt").is_file() and "checked against" in capsys.readouterr().out
    (tmp_path / "junk.ckpt").write_text("no")
    assert main(["export", str(tmp_path / "junk.ckpt"), str(tmp_path / "j.pt")]) == 2
    assert "not a readable End2Race checkpoint" in capsys.readouterr().err


# ------------------------------------------------------------------ evaluate and benchmark
class Crawler:
    """A plugin-style agent: straight on at ``speed`` m/s (a ``pkg.mod:Class`` for the CLI)."""

    def __init__(self, speed: float = 1.0):
        self.speed = speed

    def reset(self, seed=None):
        pass

    def act(self, obs):
        return (0.0, self.speed)


@pytest.fixture
def short_set(tmp_path):
    from f1tenth_h2h.scenarios import Scenario
    from f1tenth_h2h.scenarios.scenario_set import save_scenario_set
    from f1tenth_h2h.track.lookup import load_track

    scs = [Scenario(track="procedural:3", s0=10.0 * i, delta_s0=3.0, r_opp="center", alpha_opp=0.4, duration=1.0,
                    seed=i, scenario_id=f"cli/{i}") for i in range(2)]
    lengths = {"procedural:3": load_track("procedural:3").length}
    return str(save_scenario_set(scs, tmp_path / "short.json", track_lengths=lengths))


def test_evaluate_takes_a_checkpoint_path(tmp_path, short_set, capsys):
    pytest.importorskip("torch")
    from f1tenth_h2h.policies import End2RaceNet, save_policy, variant_config

    ckpt = save_policy(tmp_path / "policy.ckpt", End2RaceNet(variant_config("mlp")))
    assert main(["evaluate", str(ckpt), short_set, "--workers", "1", "--beam-stride", "8"]) == 0
    out = capsys.readouterr().out
    assert "policy.ckpt vs pure_pursuit on" in out and "| 2 |" in out


def test_evaluate_plugin_ego_and_opponent_with_arguments(short_set, tmp_path, capsys):
    csv_path = tmp_path / "rec.csv"
    assert main(["evaluate", "test_cli:Crawler", short_set, "--ego-arg", "speed=2.5", "--opponent", "test_cli:Crawler",
                 "--opponent-arg", "speed=0.5", "--workers", "1", "--beam-stride", "8", "--csv", str(csv_path)]) == 0
    out = capsys.readouterr().out
    assert "Crawler vs Crawler on" in out
    assert "| opponent | scenarios | safety [%] |" in out and "mean speed [m/s]" in out
    import csv

    rows = list(csv.DictReader(open(csv_path)))
    assert [r["opponent"] for r in rows] == ["Crawler", "Crawler"]
    # the ego drove at its --ego-arg speed (it starts from rest, so the mean is below 2.5)
    assert all(1.0 < float(r["mean_speed"]) < 2.5 for r in rows)
    assert all(float(r["opponent_mean_speed"]) < 0.6 for r in rows)


def test_evaluate_fails_before_the_run_with_the_real_error(short_set, capsys):
    assert main(["evaluate", "learned", short_set, "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "building agent 'learned' failed: TypeError" in err and "'path'" in err
    assert "%|" not in err  # no progress bar was started
    assert main(["evaluate", "missing_policy.onnx", short_set]) == 2
    assert "policy file missing_policy.onnx does not exist" in capsys.readouterr().err
    assert main(["evaluate", "pure_pursuit", short_set, "--opponent-arg", "speed=1"]) == 2
    assert "--opponent-arg: given without --opponent" in capsys.readouterr().err
    assert main(["evaluate", "pure_pursuit", short_set, "--ego-arg", "speed"]) == 2
    assert "--ego-arg: expected KEY=VALUE, got 'speed'" in capsys.readouterr().err


def test_agent_words_from_the_command_line():
    from f1tenth_h2h.cli import parse_agent_args
    from f1tenth_h2h.evaluation.report import AgentSpec

    assert AgentSpec.from_text("runs/ppo/policy.ckpt", {"device": "cpu"}) == AgentSpec(
        "learned", {"path": "runs/ppo/policy.ckpt", "device": "cpu"})
    assert AgentSpec.from_text("m.zip").agent == "learned" and AgentSpec.from_text("pkg.mod:A").agent == "pkg.mod:A"
    assert parse_agent_args(["a=1", "b=0.5", "c=true", "d=left", "e=[1, 2]"], "--x") == {
        "a": 1, "b": 0.5, "c": True, "d": "left", "e": [1, 2]}


def test_benchmark_prints_and_writes_the_suite_tables(tmp_path, capsys):
    out_dir = tmp_path / "bm"
    argv = ["benchmark", "test_cli:Crawler", "--agent-arg", "speed=3", "--no-baselines", "--tracks", "procedural:3",
            "--unseen-tracks", "procedural:3", "--limit", "2", "--out", str(out_dir), "--workers", "1",
            "--beam-stride", "8"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    for title in ("Single-vehicle timed trials", "Head-to-head against Pure Pursuit", "Unseen Follow-the-Gap"):
        assert title in out
    assert "| Crawler | procedural:3 | 2 |" in out and "seeded subset (limit 2, seed 0)" in out
    for name in ("timed_trials", "head_to_head", "unseen_opponent"):
        assert all((out_dir / f"{name}.{ext}").is_file() for ext in ("md", "csv", "json"))
    assert "f1tenth_h2h benchmark: Crawler" in (out_dir / "results.md").read_text()
    assert main(argv) == 0  # a rerun reads every cell back
    assert "0 cells computed" in capsys.readouterr().out


# ------------------------------------------------------------------ polish
def _all_parsers():
    import argparse

    from f1tenth_h2h.cli import build_parser

    todo, seen = [build_parser()], []
    while todo:
        p = todo.pop()
        seen.append(p)
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo += list(action.choices.values())
    return seen


def test_every_help_shows_defaults_and_no_rst_markup():
    parsers = _all_parsers()
    assert len(parsers) >= 10
    for p in parsers:
        text = p.format_help()
        assert "``" not in text and "`" not in text, p.prog
        for action in p._actions:
            if action.option_strings and action.default not in (None, False, [], "==SUPPRESS=="):
                assert action.help and "(default: " in action.help % {"default": action.default, "prog": p.prog} \
                    or "(default: " in text, (p.prog, action.dest)
        assert "(default: None)" not in text, p.prog


def test_version(capsys):
    from f1tenth_h2h import __version__

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"f1tenth-h2h {__version__}"


def test_tracks_list_into_a_closed_pipe_is_quiet():
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "f1tenth_h2h.cli", "tracks", "list"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()  # like `| head -0`: the reader is gone before anything is written
    err = proc.stderr.read().decode()
    proc.wait(timeout=60)
    assert "BrokenPipeError" not in err and "Traceback" not in err, err
