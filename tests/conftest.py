"""Shared test setup: the ``paper_tracks`` skip, the demonstration dataset, a circle line, thread limits.

Tests that read the four paper tracks carry ``@pytest.mark.paper_tracks``; without them
(``F1TENTH_H2H_TRACKS`` unset, or a folder lacking one of the tracks) those tests are
skipped, with the reason saying what to set. ``slow`` tests stay out of the default run
(``addopts`` in ``pyproject.toml``); run them with ``-m slow``.
"""
from __future__ import annotations

import http.server
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.scenarios import Scenario
from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.reference import ReferenceLine
from f1tenth_h2h.track.lookup import ENV_TRACKS, PAPER_TRACKS

CIRCLE_RADIUS = 5.0
"""Radius of the `circle` reference line, m."""
DEMO_TRACK = "procedural:3"
"""The track of the demonstration datasets (a procedural one: no download)."""


def paper_tracks_dir() -> Path | None:
    """The folder ``$F1TENTH_H2H_TRACKS`` if it holds all four paper tracks, else ``None``."""
    root = os.environ.get(ENV_TRACKS)
    if not root or not all((Path(root) / name).is_dir() for name in PAPER_TRACKS):
        return None
    return Path(root)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the ``paper_tracks`` tests when the tracks are not on disk."""
    if paper_tracks_dir() is not None:
        return
    skip = pytest.mark.skip(reason=f"needs the paper tracks: set {ENV_TRACKS} to a folder holding "
                                   + ", ".join(PAPER_TRACKS))
    for item in items:
        if item.get_closest_marker("paper_tracks") is not None:
            item.add_marker(skip)


def demo_scenarios(n_clean: int, spacing: float) -> list[Scenario]:
    """``n_clean`` clean 1 s runs ``spacing`` metres apart, then one where the ego rams a
    crawling opponent 1.5 m ahead on its line (a collision episode, dropped from BC)."""
    base = dict(track=DEMO_TRACK, r_opp="left", alpha_opp=0.6, duration=1.0)
    out = [Scenario(s0=spacing * i, delta_s0=4.0, seed=i, scenario_id=f"t/{i}", **base) for i in range(n_clean)]
    out.append(Scenario(track=DEMO_TRACK, s0=70.0, delta_s0=1.5, r_opp="center", alpha_opp=0.02, duration=1.0,
                        seed=n_clean, scenario_id=f"t/{n_clean}"))
    return out


@pytest.fixture(scope="session")
def circle() -> ReferenceLine:
    """A counter-clockwise circle of radius `CIRCLE_RADIUS` as a reference line, 4 m/s everywhere."""
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    r = CIRCLE_RADIUS
    curve = ClosedCurve(np.stack([r * np.cos(t), r * np.sin(t)], axis=-1), spacing=0.05)
    speed = np.full(len(curve.s), 4.0)
    return ReferenceLine("center", 0.5, curve, speed, curve.length / 4.0)


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Pure Pursuit demonstrations of seven clean 1 s runs and one collision run."""
    from f1tenth_h2h.training import DemonstrationDataset, collect_demonstrations

    path = collect_demonstrations(demo_scenarios(7, 15.0), tmp_path_factory.mktemp("bc") / "ds",
                                  expert="pure_pursuit", workers=1, chunk_size=8, progress=False)
    assert DemonstrationDataset(path).kept() == list(range(7))
    return path


@pytest.fixture()
def one_torch_thread():
    """torch on one thread for the test (the runs are tiny; more threads only spin)."""
    torch = pytest.importorskip("torch")
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture()
def archive_server():
    """A local HTTP server for track downloads: serves ``archive_server.payload`` (bytes) at
    ``archive_server.url`` (…/archive.tar.gz) and counts ``archive_server.requests``."""

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 (http.server API)
            srv.requests += 1
            body = srv.payload
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    srv.payload, srv.requests = b"", 0
    srv.url = f"http://127.0.0.1:{srv.server_address[1]}/archive.tar.gz"
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()
