"""Find a track by name or path: local folders, the per-user cache, else a verified download.

Lookup order for a name such as ``"Austin"``:

1. the ``directory=`` argument (a track folder, or a folder of track folders);
2. ``$F1TENTH_H2H_TRACKS`` (a folder of track folders);
3. the per-user cache ``<cache>/tracks`` (``$F1TENTH_H2H_CACHE``, else
   ``$XDG_CACHE_HOME/f1tenth_h2h``, else ``~/.cache/f1tenth_h2h``);
4. download the public ``f1tenth/f1tenth_racetracks`` archive at :data:`ARCHIVE_COMMIT`
   into that cache (:func:`download_tracks`).

``"procedural:<seed>"`` builds a generated track instead. Loaded tracks are cached in
the process, because tracing walls and building reference lines is not free.

Verification, honestly: this package was written without network access, so the
archive's own sha256 (:data:`ARCHIVE_SHA256`) is not known and is ``None`` unless you
set it (``download_tracks(sha256=...)`` or ``$F1TENTH_H2H_ARCHIVE_SHA256``). What is
always checked after unpacking is :data:`PAPER_TRACK_MANIFEST`, the sha256 of every
file of the four paper tracks (Austin, Hockenheim, MoscowRaceway, Nuerburgring),
computed from the copies the End2Race experiments used. An archive whose paper-track
files differ is rejected and nothing is written to the cache.
"""
from __future__ import annotations

import difflib
import functools
import hashlib
import json
import os
import re
import shutil
import sys
import tarfile
import tempfile
import warnings
from pathlib import Path
from typing import Mapping, Sequence

from f1tenth_h2h.errors import DownloadError, TrackError, TrackNotFoundError
from f1tenth_h2h.fingerprints import sha256_file
from f1tenth_h2h.track.files import load_track_dir
from f1tenth_h2h.track.mirror import MIRROR_SUFFIX, is_mirror_name, mirror_track
from f1tenth_h2h.track.occupancy import WALL_RULES
from f1tenth_h2h.track.procedural import PREFIX, generate_procedural_track
from f1tenth_h2h.track.track import Track

ENV_TRACKS = "F1TENTH_H2H_TRACKS"
ENV_CACHE = "F1TENTH_H2H_CACHE"
ENV_ARCHIVE_URL = "F1TENTH_H2H_ARCHIVE_URL"
ENV_ARCHIVE_SHA256 = "F1TENTH_H2H_ARCHIVE_SHA256"

ARCHIVE_COMMIT = "b95c4eff766f6367d66b310ea20cd2c9563712c0"
"""A commit of github.com/f1tenth/f1tenth_racetracks whose README describes the
``.png`` maps + centerline/raceline CSV layout read here."""
ARCHIVE_URL = f"https://github.com/f1tenth/f1tenth_racetracks/archive/{ARCHIVE_COMMIT}.tar.gz"
ARCHIVE_SHA256: str | None = None
"""sha256 of the archive at :data:`ARCHIVE_URL`; unknown (no network when this was
written), so the per-file :data:`PAPER_TRACK_MANIFEST` is what verifies by default."""

PAPER_TRACK_MANIFEST: dict[str, str] = {
    "Austin/Austin_centerline.csv": "74b5f86d89ca0a276e6b158c923161a0e47ed88404729852b6c13ada05d5af04",
    "Austin/Austin_map.png": "16501f0cf2333305c305efb6cc3110c7a31e2843263067ddc52edfe826633318",
    "Austin/Austin_map.yaml": "047b64a29679a0e15bfeb126399bd6f0f46ae77ca273aa3023a1520c7bb35a45",
    "Austin/Austin_raceline.csv": "f984fc20bc0a08eb584be75ef7dfad137a95747981f0f1dc0afcbf4332671779",
    "Hockenheim/Hockenheim_centerline.csv": "47c888fe26a5ffa01758b613c57e5eaf8d165b3507c2e9b277b0715031cc9ce9",
    "Hockenheim/Hockenheim_map.png": "39a31a54cd59b1c1b983d2c5a57c9324d08148bb554034be335db8efed66c9fa",
    "Hockenheim/Hockenheim_map.yaml": "1d883171b48cf65a04a5133a22274de5f54371a664a5ae1b699627cd8c732058",
    "Hockenheim/Hockenheim_raceline.csv": "a797ec0bec60fa913c18c8e4a1ec1391d4064d4519a03fe92c45849fc36fe561",
    "MoscowRaceway/MoscowRaceway_centerline.csv": "d4db7d3419f17b86564ad447790be8d356f6c6f10235dd5abdc51bf990d959cd",
    "MoscowRaceway/MoscowRaceway_map.png": "af4c9818717b9f4066acd971fc65311c2794bc12f0fa5e1b742904e9bd634381",
    "MoscowRaceway/MoscowRaceway_map.yaml": "235f837e4e63bc2ca2847dc1a0680619a50877f55f9f5ab4f96fb05d23caaf39",
    "MoscowRaceway/MoscowRaceway_raceline.csv": "0dcbffc5677f42dcdc63ce6e1d8645aa4dca9d535e15da85c594b8d7b027f53a",
    "Nuerburgring/Nuerburgring_centerline.csv": "7b7c2f1d122d92e66fecb1d7510f70901b27cee9ad093bd946e5432590f5eeb2",
    "Nuerburgring/Nuerburgring_map.png": "6f933ceb7718bae7649ecbe6c20359c1d881ba109c2a76cf378fccb9fec2215b",
    "Nuerburgring/Nuerburgring_map.yaml": "fcd451ee80f8cd8581403869fb104f01e3f382602539dd1d986f694c59b43e32",
    "Nuerburgring/Nuerburgring_raceline.csv": "c4a60b8ab2330c063046b08a39dc8563e61bc75322af66133e829e7784a3f007",
}
"""sha256 of each paper-track file, relative to the archive's top folder."""

KNOWN_TRACKS: tuple[str, ...] = (
    "Austin", "BrandsHatch", "Budapest", "Catalunya", "Hockenheim", "IMS", "Melbourne",
    "MexicoCity", "Montreal", "Monza", "MoscowRaceway", "Nuerburgring", "Oschersleben",
    "Sakhir", "SaoPaulo", "Sepang", "Shanghai", "Silverstone", "Sochi", "Spa",
    "Spielberg", "YasMarina", "Zandvoort",
)
"""Tracks of the f1tenth_racetracks archive (its README's list)."""

PAPER_TRACKS: tuple[str, ...] = ("Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring")
MARKER = ".f1tenth_h2h_archive.json"
"""Written into the cache folder after a verified download: where it came from."""


def unavailable_message(names: Sequence[str], reason: str, searched: Sequence[str] | None = None) -> str:
    """One paragraph for tracks that are nowhere on disk: which, where we looked, the two ways to provide them.

    Args:
        names: the missing track names.
        reason: why they could not be fetched either (``"the download failed: ..."``).
        searched: the places looked in (default: ``$F1TENTH_H2H_TRACKS`` and the cache).
    """
    names = list(names)
    if searched is None:
        searched = [f"{label} {root}" for label, root in _search_roots(None)]
    searched = list(searched)
    if not os.environ.get(ENV_TRACKS):
        searched.append(f"${ENV_TRACKS} (not set)")
    which = (f"track {names[0]!r} is" if len(names) == 1 else f"tracks {', '.join(repr(n) for n in names)} are")
    example = names[0] if names else "Austin"
    url = os.environ.get(ENV_ARCHIVE_URL) or ARCHIVE_URL
    return (
        f"{which} not on disk (searched: {'; '.join(searched)}) and {reason}. Provide the files in one of "
        f"two ways: (1) run `f1tenth-h2h tracks download` with a network connection (it fetches "
        f"f1tenth/f1tenth_racetracks@{ARCHIVE_COMMIT[:10]} from {url} into {tracks_cache_dir()}; "
        f"${ENV_ARCHIVE_URL} points it at a mirror or a local copy of that archive), or (2) set "
        f"{ENV_TRACKS}=/path/to/folder-of-track-folders holding {example}/{example}_map.yaml "
        f"(in Python you can also pass directory=...)."
    )


# --- locations --------------------------------------------------------------------------
def cache_dir() -> Path:
    """Per-user cache root: ``$F1TENTH_H2H_CACHE``, else ``$XDG_CACHE_HOME/f1tenth_h2h``,
    else ``~/.cache/f1tenth_h2h``."""
    if os.environ.get(ENV_CACHE):
        return Path(os.environ[ENV_CACHE]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "f1tenth_h2h"


def tracks_cache_dir() -> Path:
    """The folder of track folders a download unpacks to."""
    return cache_dir() / "tracks"


def _norm(name: str) -> str:
    """Names compare without case, spaces, dashes or underscores (``Mexico City``)."""
    return re.sub(r"[\s_\-]+", "", name).lower()


def _is_track_dir(path: Path) -> bool:
    return path.is_dir() and any(path.glob("*_map.yaml"))


def _subfolder(root: Path, name: str) -> Path | None:
    """The track folder called ``name`` (normalised) inside ``root``, if any."""
    exact = root / name
    if _is_track_dir(exact):
        return exact
    if not root.is_dir():
        return None
    for child in sorted(root.iterdir()):
        if _norm(child.name) == _norm(name) and _is_track_dir(child):
            return child
    return None


def _search_roots(directory: str | Path | None) -> list[tuple[str, Path]]:
    """(label, folder of track folders) in lookup order, without the explicit directory."""
    roots = []
    env = os.environ.get(ENV_TRACKS)
    if env:
        path = Path(env).expanduser()
        if not path.is_dir():
            warnings.warn(f"{ENV_TRACKS}={env} is not a folder; ignoring it", stacklevel=3)
        else:
            roots.append((f"${ENV_TRACKS}", path))
    roots.append(("cache", tracks_cache_dir()))
    return roots


def _locate(name: str, directory: str | Path | None) -> tuple[Path | None, list[str]]:
    """The track folder for ``name`` and the places searched."""
    searched = []
    if directory is not None:
        d = Path(directory).expanduser()
        if not d.is_dir():
            raise TrackNotFoundError(f"directory= {d} does not exist or is not a folder")
        if _is_track_dir(d) and (_norm(d.name) == _norm(name) or (d / f"{name}_map.yaml").is_file()):
            return d, searched
        found = _subfolder(d, name)
        searched.append(f"directory= {d}")
        if found is not None:
            return found, searched
    for label, root in _search_roots(directory):
        found = _subfolder(root, name)
        searched.append(f"{label} {root}")
        if found is not None:
            return found, searched
    return None, searched


# --- loading ----------------------------------------------------------------------------
@functools.lru_cache(maxsize=16)
def _load_dir_cached(path: str, name: str, wall_rule: str = "gym") -> Track:
    return load_track_dir(path, name=name, wall_rule=wall_rule)


@functools.lru_cache(maxsize=64)
def _procedural_cached(seed: int) -> Track:
    return generate_procedural_track(seed)


def _mirror_cached(base: Track) -> Track:
    """The mirror image, kept in the (cached) base track's own cache: it goes when the base goes."""
    if "mirror" not in base._cache:
        base._cache["mirror"] = mirror_track(base)
    return base._cache["mirror"]


def clear_track_cache() -> None:
    """Forget the tracks loaded in this process (after editing files on disk)."""
    _load_dir_cached.cache_clear()
    _procedural_cached.cache_clear()


def _parse_seed(name: str) -> int:
    text = name[len(PREFIX):].strip()
    if not re.fullmatch(r"\d+", text):
        raise TrackNotFoundError(
            f"bad procedural track name {name!r}: expected '{PREFIX}<non-negative integer>', "
            f"e.g. '{PREFIX}0'"
        )
    return int(text)


def load_track(
    name_or_path: str | os.PathLike, *, directory: str | os.PathLike | None = None, download: bool = True,
    wall_rule: str = "gym",
) -> Track:
    """A :class:`Track` by name (``"Austin"``, ``"procedural:7"``, ``"Austin:mirror"``) or by track-folder path.

    The same name gives the same (cached) object within a process.

    Args:
        name_or_path: a track name, ``"procedural:<seed>"``, or the path of a track folder;
            a name ending in ``":mirror"`` is the left-right mirror image of the track it names
            (`f1tenth_h2h.track.mirror`).
        directory: a track folder or a folder of track folders, searched first.
        download: whether a known track that is nowhere on disk may be downloaded.
        wall_rule: how the map image becomes walls: ``"gym"`` (grey <= 128, the F1TENTH
            gym's and the paper's) or ``"map_server"`` (the YAML's ``occupied_thresh``).
            Procedural tracks have exact walls either way.

    Raises:
        TrackNotFoundError: unknown name (with close matches and the known names), or a
            known track that is not on disk and could not be downloaded (with how to
            provide the files).
        TrackFormatError: the files exist but are malformed (names the file and field).
    """
    if wall_rule not in WALL_RULES:
        raise TrackError(f"wall_rule must be one of {WALL_RULES}, got {wall_rule!r}")
    if is_mirror_name(name_or_path):
        base = str(name_or_path)[: -len(MIRROR_SUFFIX)]
        return _mirror_cached(load_track(base, directory=directory, download=download, wall_rule=wall_rule))
    if isinstance(name_or_path, str) and name_or_path.startswith(PREFIX):
        return _procedural_cached(_parse_seed(name_or_path))
    name = os.fspath(name_or_path)
    if is_track_path(name_or_path):
        path = Path(name).expanduser()
        if _is_track_dir(path):
            return _load_dir_cached(str(path.resolve()), path.name, wall_rule)
        what = "is not a track folder (no *_map.yaml inside)" if path.is_dir() else "does not exist"
        raise TrackNotFoundError(f"track path {path} {what}")
    if not name.strip():
        raise TrackNotFoundError("track name is empty")

    found, searched = _locate(name, directory)
    if found is not None:
        return _load_dir_cached(str(found.resolve()), found.name, wall_rule)

    known = {_norm(k): k for k in KNOWN_TRACKS}
    if _norm(name) in known:
        if download:
            try:
                root = download_tracks()
            except DownloadError as err:
                raise TrackNotFoundError(
                    unavailable_message([name], f"the download failed: {err}", searched)
                ) from err
            found = _subfolder(root, name)
            if found is not None:
                return _load_dir_cached(str(found.resolve()), found.name, wall_rule)
            raise TrackNotFoundError(f"the downloaded archive in {root} has no track {name!r}")
        raise TrackNotFoundError(unavailable_message([name], "download=False", searched))
    names = list_tracks(directory=directory)
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    if not close:
        close = [n for n in names if _norm(n).startswith(_norm(name)[:3])][:3] if len(name) >= 3 else []
    hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    raise TrackNotFoundError(
        f"unknown track {name!r}.{hint} Known tracks: {', '.join(names)}; "
        f"or '{PREFIX}<seed>' for a generated one, or the path of a track folder."
    )


def resolve_track(track: "Track | str | os.PathLike") -> Track:
    """A `Track` as given, or loaded by name or path (`load_track`); anything else is refused."""
    if isinstance(track, Track):
        return track
    if isinstance(track, (str, os.PathLike)):
        return load_track(track)
    raise TrackNotFoundError(
        f"track must be a track name (e.g. 'Austin', 'procedural:0'), a track folder path or a Track, "
        f"got {track!r}"
    )


def list_tracks(directory: str | os.PathLike | None = None) -> list[str]:
    """Sorted names :func:`load_track` accepts: tracks on disk plus the downloadable ones
    (``"procedural:<seed>"`` is accepted too but not listed)."""
    names = {_norm(k): k for k in KNOWN_TRACKS}
    roots = [root for _, root in _search_roots(directory)]
    if directory is not None:
        d = Path(directory).expanduser()
        roots.insert(0, d.parent if _is_track_dir(d) else d)
    for root in roots:
        if root.is_dir():
            for child in root.iterdir():
                if _is_track_dir(child):
                    names.setdefault(_norm(child.name), child.name)
    return sorted(names.values(), key=str.lower)


def locate_track(name: str, directory: str | os.PathLike | None = None) -> Path | None:
    """The folder ``load_track(name)`` would read without downloading, or ``None``."""
    return _locate(name, directory)[0]


def require_tracks(names: Sequence[str], *, download: bool = True) -> dict[str, Path | None]:
    """Check, before a long run starts, that every track it needs is on disk (downloading once if allowed).

    Procedural names need nothing and map to ``None``; track-folder paths must exist.

    Returns:
        ``{name: track folder}`` for every name (``None`` for procedural tracks).

    Raises:
        TrackNotFoundError: one paragraph naming every missing track, where it looked and
            the two ways to provide the files; or the unknown-name error of `load_track`.
    """
    found: dict[str, Path | None] = {}
    missing: list[str] = []
    searched: list[str] = []
    for name in dict.fromkeys(names):
        if name.startswith(PREFIX):
            _parse_seed(name)
            found[name] = None
            continue
        if is_track_path(name):
            path = Path(name).expanduser()
            if not _is_track_dir(path):
                load_track(path)  # raises: names the path and what is wrong with it
            found[name] = path
            continue
        if _norm(name) not in {_norm(k) for k in KNOWN_TRACKS} and locate_track(name) is None:
            load_track(name, download=False)  # raises the unknown-name error with close matches
        where, searched = _locate(name, None)
        if where is None:
            missing.append(name)
        else:
            found[name] = where
    if missing:
        if not download:
            raise TrackNotFoundError(unavailable_message(missing, "download=False", searched))
        try:
            root = download_tracks()
        except DownloadError as err:
            raise TrackNotFoundError(unavailable_message(missing, f"the download failed: {err}", searched)) from err
        for name in missing:
            where = _subfolder(root, name)
            if where is None:
                raise TrackNotFoundError(f"the downloaded archive in {root} has no track {name!r}")
            found[name] = where
    return found


def is_track_path(name: str | os.PathLike) -> bool:
    """Whether ``name`` names a track by its folder path rather than by name."""
    text = os.fspath(name)
    return isinstance(name, os.PathLike) or "/" in text or os.sep in text or text.startswith("~")


def names_track(name: str, track: Track) -> bool:
    """Whether a scenario's ``track`` field (a name or a track-folder path) means ``track``.

    A scenario set made from a folder path (``make_standard_sets(["/maps/Spa"])``) records
    the path; an env loaded from that folder, by path or by name, runs the same track.
    """
    if name == track.name:
        return True
    if is_track_path(name) and track.source and track.source != "procedural":
        return Path(name).expanduser().resolve() == Path(track.source).resolve()
    return False


# --- download ---------------------------------------------------------------------------
def _fetch(url: str, target: Path, progress: bool, timeout: float) -> str:
    """Stream ``url`` into ``target``; return its sha256."""
    import urllib.error
    import urllib.request

    h = hashlib.sha256()
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response, open(target, "wb") as out:
            total = int(response.headers.get("Content-Length") or 0) or None
            bar = None
            if progress:
                from tqdm.auto import tqdm

                bar = tqdm(total=total, unit="B", unit_scale=True, desc="f1tenth_racetracks", file=sys.stderr)
            try:
                for block in iter(lambda: response.read(1 << 16), b""):
                    out.write(block)
                    h.update(block)
                    if bar is not None:
                        bar.update(len(block))
            finally:
                if bar is not None:
                    bar.close()
    except (urllib.error.URLError, OSError, ValueError) as err:
        reason = getattr(err, "reason", err)
        raise DownloadError(f"could not download {url}: {reason} (offline?)") from err
    return h.hexdigest()


def _unpack(archive: Path, into: Path) -> Path:
    """Extract safely (no absolute paths, links out or devices); return the top folder."""
    try:
        with tarfile.open(archive, "r:*") as tar:
            if hasattr(tarfile, "data_filter"):
                tar.extractall(into, filter="data")
            else:  # Python < 3.10.12: only plain files and folders, inside `into`
                for member in tar.getmembers():
                    target = (into / member.name).resolve()
                    if not (member.isfile() or member.isdir()) or into.resolve() not in target.parents:
                        raise tarfile.TarError(f"unsafe member {member.name!r}")
                tar.extractall(into)
    except (tarfile.TarError, OSError, EOFError) as err:
        raise DownloadError(f"{archive.name}: not a readable .tar.gz archive ({err})") from err
    entries = [p for p in into.iterdir()]
    if len(entries) == 1 and entries[0].is_dir():
        return entries[0]
    return into


def _verify_manifest(root: Path, manifest: Mapping[str, str], url: str) -> None:
    for rel, expected in sorted(manifest.items()):
        path = root / rel
        if not path.is_file():
            raise DownloadError(f"archive {url} lacks {rel} (required by the track manifest)")
        got = sha256_file(path)
        if got != expected.lower():
            raise DownloadError(f"archive {url}: {rel} has sha256 {got}, the manifest expects {expected}")


def download_tracks(
    dest: str | os.PathLike | None = None,
    url: str | None = None,
    sha256: str | None = None,
    progress: bool = True,
    *,
    manifest: Mapping[str, str] | None = None,
    force: bool = False,
    timeout: float = 60.0,
) -> Path:
    """Download, verify and unpack the f1tenth_racetracks archive; return the folder of
    track folders (default ``<cache>/tracks``).

    The archive goes to a temporary folder beside ``dest``; only after every check it is
    moved into place with ``os.replace``, so a failed or interrupted download leaves the
    cache as it was.

    Args:
        dest: target folder (default :func:`tracks_cache_dir`).
        url: archive URL (default ``$F1TENTH_H2H_ARCHIVE_URL``, else :data:`ARCHIVE_URL`).
        sha256: expected archive sha256 (default ``$F1TENTH_H2H_ARCHIVE_SHA256``, else
            :data:`ARCHIVE_SHA256` for the pinned URL); not checked when unknown.
        progress: show a progress bar on stderr.
        manifest: ``{relative path: sha256}`` checked after unpacking (default
            :data:`PAPER_TRACK_MANIFEST`); with neither it nor ``sha256`` nothing could
            verify the archive, so that is refused.
        force: download again even when ``dest`` already holds a verified download.
        timeout: socket timeout in seconds.

    Raises:
        DownloadError: no connection, sha256 mismatch, unreadable archive, manifest mismatch.
    """
    dest = Path(dest).expanduser() if dest is not None else tracks_cache_dir()
    url = url or os.environ.get(ENV_ARCHIVE_URL) or ARCHIVE_URL
    expected = sha256 or os.environ.get(ENV_ARCHIVE_SHA256) or (ARCHIVE_SHA256 if url == ARCHIVE_URL else None)
    manifest = PAPER_TRACK_MANIFEST if manifest is None else dict(manifest)
    if not expected and not manifest:
        raise DownloadError(f"nothing to verify {url} against: pass sha256= or a manifest")
    if expected and not re.fullmatch(r"[0-9a-fA-F]{64}", expected):
        raise DownloadError(f"sha256 must be 64 hex digits, got {expected!r}")
    if not force and (dest / MARKER).is_file():
        return dest

    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".download-", dir=dest.parent))
    try:
        archive = tmp / "archive.tar.gz"
        digest = _fetch(url, archive, progress, timeout)
        if expected and digest != expected.lower():
            raise DownloadError(f"sha256 mismatch for {url}: expected {expected.lower()}, got {digest}")
        unpacked = tmp / "unpacked"
        unpacked.mkdir()
        root = _unpack(archive, unpacked)
        _verify_manifest(root, manifest, url)
        if not any(_is_track_dir(p) for p in root.iterdir()):
            raise DownloadError(f"archive {url} holds no track folders (<Name>/<Name>_map.yaml)")
        (root / MARKER).write_text(json.dumps({"url": url, "sha256": digest}, indent=1))
        if dest.exists():
            os.replace(dest, tmp / "previous")
        try:
            os.replace(root, dest)
        except OSError:
            if not (dest / MARKER).is_file():  # not a concurrent download that won the race
                raise
    except OSError as err:
        raise DownloadError(f"could not unpack into {dest}: {err}") from err
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return dest


__all__ = [
    "ARCHIVE_COMMIT", "ARCHIVE_SHA256", "ARCHIVE_URL", "KNOWN_TRACKS", "PAPER_TRACKS",
    "PAPER_TRACK_MANIFEST", "cache_dir", "clear_track_cache", "download_tracks",
    "is_track_path", "list_tracks", "load_track", "names_track", "require_tracks", "resolve_track", "tracks_cache_dir",
    "unavailable_message",
]
