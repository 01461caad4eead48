"""load_track lookup order, name errors, and the download cache against a local HTTP server."""
from __future__ import annotations

import hashlib
import io
import os
import re
import socket
import tarfile
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.errors import DownloadError, TrackNotFoundError
from f1tenth_h2h.track import lookup
from f1tenth_h2h.track.files import write_track_dir
from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.lookup import download_tracks, list_tracks, load_track
from f1tenth_h2h.track.occupancy import rasterise_corridor
from f1tenth_h2h.track.track import Track

PAPER = os.environ.get("F1TENTH_H2H_TRACKS")
COMMIT = "0123456789abcdef0123456789abcdef01234567"


def ring_track(radius: float) -> Track:
    a = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    curve = ClosedCurve(radius * np.stack([np.cos(a), np.sin(a)], axis=1))
    half = np.full(len(curve.s), 1.1)
    occ = rasterise_corridor(curve, half, half, resolution=0.1)
    return Track("ring", curve, half, half.copy(), occ)


@pytest.fixture(scope="module")
def rings():
    return {r: ring_track(r) for r in (5.0, 6.0, 7.0)}


@pytest.fixture(autouse=True)
def isolated(tmp_path, monkeypatch):
    """Each test gets an empty cache, no track folder env var and no process cache."""
    monkeypatch.setenv(lookup.ENV_CACHE, str(tmp_path / "cache"))
    for var in (lookup.ENV_TRACKS, lookup.ENV_ARCHIVE_URL, lookup.ENV_ARCHIVE_SHA256):
        monkeypatch.delenv(var, raising=False)
    lookup.clear_track_cache()
    yield
    lookup.clear_track_cache()


def make_archive(root: Path, tracks: dict[str, Track], extra: dict[str, bytes] | None = None) -> bytes:
    """A .tar.gz in the GitHub archive layout ``f1tenth_racetracks-<commit>/<Name>/...``."""
    top = root / f"f1tenth_racetracks-{COMMIT}"
    top.mkdir(parents=True)
    for name, track in tracks.items():
        write_track_dir(track, top / name)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(top, arcname=top.name)
        for name, data in (extra or {}).items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def closed_port_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/archive.tar.gz"


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# --- lookup order ------------------------------------------------------------------------
def test_lookup_order_directory_env_cache(tmp_path, monkeypatch, rings):
    for where, radius in (("arg", 5.0), ("env", 6.0), ("cache/tracks", 7.0)):
        write_track_dir(rings[radius], tmp_path / where / "Ring")
    monkeypatch.setenv(lookup.ENV_TRACKS, str(tmp_path / "env"))

    def radius_of(track):
        return track.length / (2 * np.pi)

    assert radius_of(load_track("Ring", directory=tmp_path / "arg")) == pytest.approx(5.0, abs=1e-3)
    assert radius_of(load_track("Ring", directory=tmp_path / "arg" / "Ring")) == pytest.approx(5.0, abs=1e-3)
    assert radius_of(load_track("Ring")) == pytest.approx(6.0, abs=1e-3)
    monkeypatch.delenv(lookup.ENV_TRACKS)
    track = load_track("Ring")
    assert radius_of(track) == pytest.approx(7.0, abs=1e-3)
    assert track.source == str((tmp_path / "cache" / "tracks" / "Ring").resolve())
    # a directory without the track falls through to the next places
    (tmp_path / "empty").mkdir()
    assert load_track("Ring", directory=tmp_path / "empty") is track


def test_paths_names_and_process_cache(tmp_path, rings):
    folder = write_track_dir(rings[5.0], tmp_path / "tracks" / "Mexico City", name="MexicoCity")
    first = load_track(folder)
    assert first.name == "Mexico City"
    assert load_track(str(folder)) is first
    assert load_track("MexicoCity", directory=tmp_path / "tracks") is first  # spaces/case ignored
    assert load_track("mexico_city", directory=tmp_path / "tracks") is first
    assert "Mexico City" not in list_tracks()  # only under directory=
    assert "MexicoCity" in list_tracks(directory=tmp_path / "tracks")


def test_procedural_names():
    track = load_track("procedural:3")
    assert track.name == "procedural:3" and load_track("procedural:3") is track
    with pytest.raises(TrackNotFoundError, match=re.escape("expected 'procedural:<non-negative integer>'")):
        load_track("procedural:-2")


def test_bad_paths_and_directories(tmp_path):
    with pytest.raises(TrackNotFoundError, match=re.escape(f"track path {tmp_path / 'nope'} does not exist")):
        load_track(tmp_path / "nope")
    with pytest.raises(TrackNotFoundError, match="is not a track folder"):
        load_track(str(tmp_path))
    with pytest.raises(TrackNotFoundError, match=re.escape(f"directory= {tmp_path / 'x'} does not exist")):
        load_track("Austin", directory=tmp_path / "x")


def test_env_var_not_a_folder_warns(tmp_path, monkeypatch):
    monkeypatch.setenv(lookup.ENV_TRACKS, str(tmp_path / "missing"))
    with pytest.warns(UserWarning, match="is not a folder; ignoring it"):
        with pytest.raises(TrackNotFoundError):
            load_track("Austin", download=False)


def test_unknown_name_lists_known_and_close_match():
    with pytest.raises(TrackNotFoundError) as info:
        load_track("Austn")
    msg = str(info.value)
    assert msg.startswith("unknown track 'Austn'. Did you mean 'Austin'?")
    assert "Known tracks: Austin, BrandsHatch" in msg and "'procedural:<seed>'" in msg
    with pytest.raises(TrackNotFoundError, match=re.escape("Did you mean 'Nuerburgring'?")):
        load_track("Nurburgring")


def test_known_but_offline_says_how_to_provide():
    with pytest.raises(TrackNotFoundError) as info:
        load_track("Austin", download=False)
    msg = str(info.value)
    assert "track 'Austin' is not on disk" in msg and "download=False" in msg
    for hint in (f"set {lookup.ENV_TRACKS}=", "pass directory=", "f1tenth-h2h tracks download"):
        assert hint in msg


# --- download ----------------------------------------------------------------------------
def test_download_unpacks_atomically_and_load_uses_it(tmp_path, archive_server, rings):
    archive_server.payload = make_archive(tmp_path / "build", {"Ring": rings[6.0]})
    dest = download_tracks(url=archive_server.url, sha256=sha(archive_server.payload), progress=False, manifest={})
    assert dest == tmp_path / "cache" / "tracks"
    assert (dest / "Ring" / "Ring_map.png").is_file() and (dest / lookup.MARKER).is_file()
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == ["tracks"]  # no temp left
    assert load_track("Ring").length == pytest.approx(2 * np.pi * 6.0, rel=1e-4)
    # already there: no second request unless forced
    assert download_tracks(url=archive_server.url, sha256=sha(archive_server.payload), progress=False, manifest={}) == dest
    assert archive_server.requests == 1
    archive_server.payload = make_archive(tmp_path / "build2", {"Ring2": rings[5.0]})
    download_tracks(url=archive_server.url, sha256=sha(archive_server.payload), progress=True, manifest={}, force=True)
    assert archive_server.requests == 2
    assert sorted(p.name for p in dest.iterdir()) == [lookup.MARKER, "Ring2"]


def test_manifest_verifies_when_archive_sha_unknown(tmp_path, archive_server, rings):
    archive_server.payload = make_archive(tmp_path / "build", {"Ring": rings[5.0]})
    top = tmp_path / "build" / f"f1tenth_racetracks-{COMMIT}"
    good = {"Ring/Ring_map.yaml": sha((top / "Ring" / "Ring_map.yaml").read_bytes())}
    dest = download_tracks(url=archive_server.url, progress=False, manifest=good)
    assert (dest / "Ring" / "Ring_centerline.csv").is_file()

    cache2 = tmp_path / "cache2"
    with pytest.raises(DownloadError, match=re.escape("Ring/Ring_map.yaml has sha256")):
        download_tracks(cache2 / "tracks", url=archive_server.url, progress=False, manifest={"Ring/Ring_map.yaml": "0" * 64})
    with pytest.raises(DownloadError, match=re.escape("lacks Austin/Austin_centerline.csv (required by the track manifest)")):
        download_tracks(cache2 / "tracks", url=archive_server.url, progress=False)  # default: paper-track manifest
    assert list(cache2.iterdir()) == []
    with pytest.raises(DownloadError, match="nothing to verify"):
        download_tracks(cache2 / "tracks", url=archive_server.url, progress=False, manifest={})


def test_sha_mismatch_leaves_nothing(tmp_path, archive_server, rings, monkeypatch):
    archive_server.payload = make_archive(tmp_path / "build", {"Ring": rings[5.0]})
    with pytest.raises(DownloadError, match=re.escape(f"sha256 mismatch for {archive_server.url}: expected {'a' * 64}, got {sha(archive_server.payload)}")):
        download_tracks(url=archive_server.url, sha256="A" * 64, progress=False, manifest={})
    assert list((tmp_path / "cache").iterdir()) == []
    monkeypatch.setenv(lookup.ENV_ARCHIVE_SHA256, "b" * 64)  # the env var is honoured too
    with pytest.raises(DownloadError, match="sha256 mismatch"):
        download_tracks(url=archive_server.url, progress=False, manifest={})
    with pytest.raises(DownloadError, match="sha256 must be 64 hex digits"):
        download_tracks(url=archive_server.url, sha256="abc", progress=False, manifest={})


def test_bad_archives_are_rejected(tmp_path, archive_server, rings):
    archive_server.payload = b"not a tarball"
    with pytest.raises(DownloadError, match="not a readable .tar.gz archive"):
        download_tracks(url=archive_server.url, sha256=sha(archive_server.payload), progress=False, manifest={})
    archive_server.payload = make_archive(tmp_path / "b1", {"Ring": rings[5.0]}, extra={"../evil.txt": b"x"})
    with pytest.raises(DownloadError, match="not a readable .tar.gz archive"):
        download_tracks(url=archive_server.url, sha256=sha(archive_server.payload), progress=False, manifest={})
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path / "cache" / "evil.txt").exists()
    archive_server.payload = make_archive(tmp_path / "b2", {})
    with pytest.raises(DownloadError, match="holds no track folders"):
        download_tracks(url=archive_server.url, sha256=sha(archive_server.payload), progress=False, manifest={})
    assert list((tmp_path / "cache").iterdir()) == []


def test_offline_download_error_and_load_track_hint(monkeypatch):
    url = closed_port_url()
    with pytest.raises(DownloadError, match=re.escape(f"could not download {url}")):
        download_tracks(url=url, sha256="0" * 64, progress=False)
    monkeypatch.setenv(lookup.ENV_ARCHIVE_URL, url)
    with pytest.raises(TrackNotFoundError) as info:
        load_track("Hockenheim")
    msg = str(info.value)
    assert "not on disk" in msg and "the download failed: could not download" in msg
    assert "f1tenth-h2h tracks download" in msg and isinstance(info.value.__cause__, DownloadError)


def test_load_track_downloads_known_names(tmp_path, archive_server, rings, monkeypatch):
    archive_server.payload = make_archive(tmp_path / "build", {"Ring": rings[7.0]})
    monkeypatch.setattr(lookup, "KNOWN_TRACKS", lookup.KNOWN_TRACKS + ("Ring",))
    monkeypatch.setattr(lookup, "PAPER_TRACK_MANIFEST", {})
    monkeypatch.setenv(lookup.ENV_ARCHIVE_URL, archive_server.url)
    monkeypatch.setenv(lookup.ENV_ARCHIVE_SHA256, sha(archive_server.payload))
    track = load_track("Ring")
    assert track.length == pytest.approx(2 * np.pi * 7.0, rel=1e-4) and archive_server.requests == 1


def test_cache_dir_resolution(tmp_path, monkeypatch):
    assert lookup.cache_dir() == tmp_path / "cache"
    monkeypatch.delenv(lookup.ENV_CACHE)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert lookup.cache_dir() == tmp_path / "xdg" / "f1tenth_h2h"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert lookup.cache_dir() == Path.home() / ".cache" / "f1tenth_h2h"


def test_pinned_archive_constants():
    assert re.fullmatch(r"[0-9a-f]{40}", lookup.ARCHIVE_COMMIT)
    assert lookup.ARCHIVE_URL == f"https://github.com/f1tenth/f1tenth_racetracks/archive/{lookup.ARCHIVE_COMMIT}.tar.gz"
    assert len(lookup.PAPER_TRACK_MANIFEST) == 16
    assert {p.split("/")[0] for p in lookup.PAPER_TRACK_MANIFEST} == set(lookup.PAPER_TRACKS)


@pytest.mark.paper_tracks
def test_paper_tracks_via_env_match_manifest(monkeypatch):
    monkeypatch.setenv(lookup.ENV_TRACKS, PAPER)
    for name in lookup.PAPER_TRACKS:
        assert load_track(name, download=False).name == name
    for rel, digest in lookup.PAPER_TRACK_MANIFEST.items():
        assert sha((Path(PAPER) / rel).read_bytes()) == digest
