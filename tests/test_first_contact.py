"""What a new user meets in the first minutes: missing tracks before any stage starts, the
main-guard hint, a fresh clone whose tracks download on first use, and the built wheel and
sdist installed into fresh venvs."""
from __future__ import annotations

import io
import os
import shutil
import socket
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from f1tenth_h2h.cli import main as cli_main
from f1tenth_h2h.errors import TrackNotFoundError
from f1tenth_h2h.track import lookup
from f1tenth_h2h.track.lookup import require_tracks

REPO = Path(__file__).resolve().parents[1]
PAPER = os.environ.get("F1TENTH_H2H_TRACKS")


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/archive.tar.gz"


@pytest.fixture()
def offline(tmp_path, monkeypatch):
    """No track folder, an empty cache, and a download URL nothing answers."""
    monkeypatch.delenv(lookup.ENV_TRACKS, raising=False)
    monkeypatch.setenv(lookup.ENV_CACHE, str(tmp_path / "cache"))
    monkeypatch.setenv(lookup.ENV_ARCHIVE_URL, closed_port_url())
    lookup.clear_track_cache()
    yield tmp_path
    lookup.clear_track_cache()


def assert_one_paragraph(msg: str, names: list[str]) -> None:
    """Which track, where it looked, the two ways to provide it, in one paragraph."""
    assert "\n" not in msg
    which = f"track {names[0]!r} is" if len(names) == 1 else "tracks " + ", ".join(map(repr, names)) + " are"
    assert msg.startswith(which + " not on disk (searched: ")
    assert "$F1TENTH_H2H_TRACKS (not set)" in msg and str(lookup.tracks_cache_dir()) in msg
    assert "the download failed: could not download" in msg
    assert "(1) run `f1tenth-h2h tracks download` with a network connection" in msg
    assert "(2) set F1TENTH_H2H_TRACKS=/path/to/folder-of-track-folders" in msg


def test_require_tracks_offline_names_every_missing_track(offline):
    with pytest.raises(TrackNotFoundError) as info:
        require_tracks(["procedural:2", "Austin", "Hockenheim", "Austin"])
    assert_one_paragraph(str(info.value), ["Austin", "Hockenheim"])
    assert require_tracks(["procedural:2"]) == {"procedural:2": None}
    with pytest.raises(TrackNotFoundError, match="unknown track 'Austn'. Did you mean 'Austin'?"):
        require_tracks(["Austn"])


def test_pipeline_checks_tracks_before_any_stage(offline):
    from f1tenth_h2h.training.pipeline import required_tracks, run_pipeline

    assert required_tracks(__import__("f1tenth_h2h.training.pipeline", fromlist=["x"]).get_preset("smoke")) == [
        "Austin", "Hockenheim"]
    with pytest.raises(TrackNotFoundError) as info:
        run_pipeline("smoke", offline / "run", progress=False)
    assert_one_paragraph(str(info.value), ["Austin", "Hockenheim"])
    assert not (offline / "run").exists()  # no half-made run folder, no empty demos/


def test_tracks_download_offline_says_the_same(offline, capsys):
    assert cli_main(["tracks", "download"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: tracks 'Austin', 'Hockenheim', 'MoscowRaceway', 'Nuerburgring' are not on disk")
    assert_one_paragraph(err[len("error: "):].strip(), ["Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring"])


NO_GUARD = '''
from f1tenth_h2h.evaluation import evaluate
from f1tenth_h2h.scenarios import Scenario

scs = [Scenario(track="procedural:3", s0=5.0 + 10 * i, delta_s0=3.0, r_opp="left", alpha_opp=0.5,
                duration=0.25, seed=i) for i in range(2)]
print(evaluate("pure_pursuit", scs, workers=2, batch_size=1, progress=False).summary)
'''


def test_missing_main_guard_gets_a_hint(tmp_path):
    (tmp_path / "noguard.py").write_text(NO_GUARD)
    proc = subprocess.run([sys.executable, "noguard.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert "WorkerError: a worker process exited before it could report" in last
    assert 'must keep that call under `if __name__ == "__main__":`' in last


# ------------------------------------------------------------------- a fresh clone, online
def paper_archive(folder: Path) -> bytes:
    """The paper tracks as a GitHub-style archive (``f1tenth_racetracks-<commit>/<Name>/...``)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name in lookup.PAPER_TRACKS:
            tar.add(Path(PAPER) / name, arcname=f"f1tenth_racetracks-{lookup.ARCHIVE_COMMIT}/{name}")
    return buf.getvalue()


def fresh_clone(dest: Path) -> Path:
    """The files ``git clone`` of this working tree would give (tracked and new, not ignored)."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True,
                           text=True, check=True).stdout.split()
    for rel in files:
        if (REPO / rel).is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, dest / rel)
    return dest


@pytest.mark.slow
@pytest.mark.paper_tracks
def test_fresh_clone_downloads_tracks_on_first_use(tmp_path, archive_server):
    archive_server.payload = paper_archive(tmp_path)
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs a git checkout")
    clone = fresh_clone(tmp_path / "clone")
    env = {k: v for k, v in os.environ.items() if k != lookup.ENV_TRACKS}
    # the installed package runs the clone's recipe (the clone's own copy would recompile every numba kernel)
    env.update(F1TENTH_H2H_CACHE=str(tmp_path / "cache"), MPLBACKEND="Agg")
    recipe = [sys.executable, "recipes/end2race.py", "--preset", "smoke", "--stages", "demos", "--workers", "1",
              "--out", str(tmp_path / "run")]
    offline = subprocess.run(recipe, cwd=clone, capture_output=True, text=True, timeout=300,
                             env={**env, lookup.ENV_ARCHIVE_URL: closed_port_url()})
    assert offline.returncode == 2 and "[end2race] error: track 'Austin' is not on disk" in offline.stderr
    assert "Traceback" not in offline.stderr and not (tmp_path / "run").exists()
    online = subprocess.run(recipe, cwd=clone, capture_output=True, text=True, timeout=900,
                            env={**env, lookup.ENV_ARCHIVE_URL: archive_server.url})
    assert online.returncode == 0, online.stderr[-3000:]
    assert (tmp_path / "cache" / "tracks" / "Austin" / "Austin_map.yaml").is_file()
    assert (tmp_path / "run" / "demos").is_dir() and "stage demos done" in online.stdout


# ------------------------------------------------------------------ wheel and sdist
QUICK_START = '''
import f1tenth_h2h, gymnasium as gym
from f1tenth_h2h.scenarios import load_scenario_set
assert "site-packages" in f1tenth_h2h.__file__, f1tenth_h2h.__file__
env = gym.make("f1tenth_h2h/H2H-v0", track="procedural:7")
env.reset(seed=0)
env.step(env.action_space.sample())
print(len(load_scenario_set("procedural_grid_v1")))
'''


def venv_with_deps(folder: Path) -> Path:
    """A fresh venv that sees this environment's dependencies (numpy, torch, ...) but not
    this checkout's f1tenth_h2h: a plain path line in a .pth runs no editable finder."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    python = folder / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    ours = [p for p in sys.path if p.endswith("site-packages")]
    Path(site, "deps_of_the_test_env.pth").write_text("\n".join(ours) + "\n")
    return python


@pytest.mark.slow
def test_built_wheel_and_sdist_install_and_run_the_quick_start(tmp_path):
    pytest.importorskip("build")
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(dist), str(REPO)],
                   check=True, capture_output=True, timeout=600)
    [wheel] = dist.glob("*.whl")
    [sdist] = dist.glob("*.tar.gz")
    with tarfile.open(sdist) as tar:
        names = tar.getnames()
    assert any(n.endswith("recipes/end2race.py") for n in names) and any(n.endswith("scenario_sets/austin_grid_v1.json") for n in names)
    (tmp_path / "quick_start.py").write_text(QUICK_START)
    for name, artefact in (("wheel", wheel), ("sdist", sdist)):
        python = venv_with_deps(tmp_path / name)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", str(artefact)],
                       check=True, capture_output=True, timeout=600)
        proc = subprocess.run([str(python), "quick_start.py"], cwd=tmp_path, capture_output=True, text=True,
                              timeout=300, env={**os.environ, "PYTHONPATH": ""})
        assert proc.returncode == 0, f"{name}: {proc.stderr[-3000:]}"
        assert proc.stdout.strip().splitlines()[-1] == "360"
        cli = subprocess.run([str(tmp_path / name / "bin" / "f1tenth-h2h"), "tracks", "list"], capture_output=True,
                             text=True, timeout=120)
        assert cli.returncode == 0 and "Austin" in cli.stdout


def test_recipe_help_names_only_scripts_that_exist():
    proc = subprocess.run([sys.executable, "recipes/end2race.py", "--help"], cwd=REPO, capture_output=True, text=True,
                          timeout=120, check=True)
    named = set(__import__("re").findall(r"recipes/\w+\.py", proc.stdout))
    assert "recipes/collect_demos.py" in named
    assert [n for n in sorted(named) if not (REPO / n).is_file()] == []
