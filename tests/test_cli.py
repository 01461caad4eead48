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
