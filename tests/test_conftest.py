"""The shared test setup: the ``paper_tracks`` marker skips without the tracks and runs with them."""
from __future__ import annotations

from pathlib import Path

import pytest

from f1tenth_h2h.track.lookup import ENV_TRACKS, PAPER_TRACKS

pytest_plugins = ["pytester"]

MARKED = '''
import pytest

@pytest.mark.paper_tracks
def test_needs_tracks():
    pass

def test_plain():
    pass
'''


@pytest.fixture()
def suite(pytester: pytest.Pytester) -> pytest.Pytester:
    """A two-test suite under this project's conftest and marker registration."""
    pytester.makeconftest(Path(__file__).with_name("conftest.py").read_text())
    pytester.makeini("[pytest]\nmarkers =\n    paper_tracks: needs the paper tracks\n    slow: long\n")
    pytester.makepyfile(test_marked=MARKED)
    return pytester


@pytest.mark.parametrize("setting", ["unset", "incomplete"])
def test_paper_tracks_marker_skips_without_the_tracks(suite, monkeypatch, tmp_path, setting):
    if setting == "unset":
        monkeypatch.delenv(ENV_TRACKS, raising=False)
    else:  # a folder with only some of the tracks
        (tmp_path / PAPER_TRACKS[0]).mkdir()
        monkeypatch.setenv(ENV_TRACKS, str(tmp_path))
    result = suite.runpytest("-rs")
    result.assert_outcomes(passed=1, skipped=1)
    result.stdout.fnmatch_lines([f"*needs the paper tracks: set {ENV_TRACKS} to a folder holding Austin*"])


def test_paper_tracks_marker_runs_with_the_tracks(suite, monkeypatch, tmp_path):
    for name in PAPER_TRACKS:
        (tmp_path / name).mkdir()
    monkeypatch.setenv(ENV_TRACKS, str(tmp_path))
    suite.runpytest().assert_outcomes(passed=2)
