"""Readers for the F1TENTH racetracks file format, with errors that name the file and field.

A track folder ``<Name>/`` holds ``<Name>_map.png`` + ``<Name>_map.yaml`` (the ROS
``map_server`` image and its metadata), ``<Name>_centerline.csv``
(``x_m, y_m, w_tr_right_m, w_tr_left_m``) and optionally ``<Name>_raceline.csv``
(``s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from f1tenth_h2h.errors import TrackFormatError, TrackNotFoundError

if TYPE_CHECKING:
    from f1tenth_h2h.track.geometry import ClosedCurve
    from f1tenth_h2h.track.track import Track

MIN_CENTERLINE_POINTS = 4
"""A closed spline needs a few points; fewer is certainly a broken file."""

RACELINE_COLUMNS = ("s_m", "x_m", "y_m", "psi_rad", "kappa_radpm", "vx_mps", "ax_mps2")
CENTERLINE_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")


@dataclass(frozen=True)
class MapMeta:
    """The fields of a ``map_server`` YAML file that matter here.

    Attributes:
        image: absolute path of the map image (resolved against the YAML's folder).
        resolution: metres per pixel (> 0).
        origin: ``(x, y, yaw)`` of the bottom-left pixel's corner in the world frame.
        negate: whether white means occupied.
        occupied_thresh: a pixel is occupied when its occupancy probability exceeds this
            (used by the ``"map_server"`` wall rule only; the default ``"gym"`` rule is
            grey <= 128, see `f1tenth_h2h.track.occupancy.OccupancyMap.from_image`).
        free_thresh: below this a pixel is free (kept for completeness; walls use
            ``occupied_thresh`` only, so "unknown" pixels count as free).
    """

    image: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196


def _require_file(path: Path, what: str) -> None:
    if not path.is_file():
        raise TrackNotFoundError(f"{what} not found: {path}")


def _number(value: object, path: Path, field: str) -> float:
    """A finite real number from YAML (bools are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TrackFormatError(
            f"{path}: field {field!r} must be a number, got {type(value).__name__} {value!r}"
        )
    if not math.isfinite(value):
        raise TrackFormatError(f"{path}: field {field!r} must be finite, got {value!r}")
    return float(value)


def read_map_yaml(path: str | Path) -> MapMeta:
    """Parse a ``map_server`` YAML file (``image``, ``resolution``, ``origin`` required)."""
    import yaml

    path = Path(path)
    _require_file(path, "map YAML")
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise TrackFormatError(f"{path}: not valid YAML ({err})") from err
    if not isinstance(data, dict):
        raise TrackFormatError(f"{path}: expected a mapping of fields, got {type(data).__name__}")
    for key in ("image", "resolution", "origin"):
        if key not in data:
            raise TrackFormatError(f"{path}: missing required field {key!r}")

    image = data["image"]
    if not isinstance(image, str) or not image.strip():
        raise TrackFormatError(f"{path}: field 'image' must be a file name, got {image!r}")
    resolution = _number(data["resolution"], path, "resolution")
    if resolution <= 0:
        raise TrackFormatError(f"{path}: field 'resolution' must be > 0, got {resolution}")

    origin = data["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) not in (2, 3):
        raise TrackFormatError(f"{path}: field 'origin' must be [x, y, yaw], got {origin!r}")
    ox, oy, *rest = (_number(v, path, f"origin[{i}]") for i, v in enumerate(origin))
    yaw = rest[0] if rest else 0.0
    if abs(yaw) > 1e-9:
        raise TrackFormatError(
            f"{path}: field 'origin' has yaw {yaw}; rotated maps are not supported (use yaw 0)"
        )

    negate = data.get("negate", 0)
    if isinstance(negate, str) or negate not in (0, 1):
        raise TrackFormatError(f"{path}: field 'negate' must be 0 or 1, got {negate!r}")
    thresholds = {}
    for key, default in (("occupied_thresh", 0.65), ("free_thresh", 0.196)):
        value = _number(data.get(key, default), path, key)
        if not 0.0 <= value <= 1.0:
            raise TrackFormatError(f"{path}: field {key!r} must be in [0, 1], got {value}")
        thresholds[key] = value
    return MapMeta(
        image=(path.parent / image).resolve(),
        resolution=resolution,
        origin=(ox, oy, yaw),
        negate=bool(negate),
        **thresholds,
    )


def read_map_image(path: str | Path) -> np.ndarray:
    """The map image as ``(H, W)`` uint8 grey levels, row 0 at the TOP (as stored).

    Colour images are converted to grey like ``map_server`` does (channel mean);
    16-bit images are scaled to 0..255.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    _require_file(path, "map image")
    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                arr = np.asarray(im, dtype=np.float64)
                peak = 65535.0 if im.mode.startswith("I;16") else max(float(arr.max()), 1.0)
                return np.clip(np.round(arr * 255.0 / peak), 0, 255).astype(np.uint8)
            if im.mode in ("RGB", "RGBA"):
                rgb = np.asarray(im.convert("RGB"), dtype=np.float64)
                return np.round(rgb.mean(axis=2)).astype(np.uint8)
            return np.asarray(im.convert("L"), dtype=np.uint8).copy()
    except (UnidentifiedImageError, OSError, ValueError) as err:
        raise TrackFormatError(f"{path}: map image unreadable ({err})") from err


def _read_table(path: Path, sep: str, columns: tuple[str, ...]) -> np.ndarray:
    """Numeric rows of a text table; ``#`` lines and blank lines are skipped."""
    rows: list[list[float]] = []
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError as err:
        raise TrackFormatError(f"{path}: not a text file ({err})") from err
    for lineno, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        cells = [c.strip() for c in text.split(sep)]
        if len(cells) != len(columns):
            raise TrackFormatError(
                f"{path}: line {lineno} has {len(cells)} columns separated by {sep!r}, "
                f"expected {len(columns)} ({', '.join(columns)})"
            )
        try:
            values = [float(c) for c in cells]
        except ValueError:
            bad = next(i for i, c in enumerate(cells) if not _is_float(c))
            raise TrackFormatError(
                f"{path}: line {lineno}, column {columns[bad]!r}: {cells[bad]!r} is not a number"
            ) from None
        for name, v in zip(columns, values):
            if not math.isfinite(v):
                raise TrackFormatError(f"{path}: line {lineno}, column {name!r} is {v} (not finite)")
        rows.append(values)
    return np.asarray(rows, dtype=np.float64).reshape(-1, len(columns))


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_centerline_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xy (K0, 2), w_right (K0,), w_left (K0,))`` from a centerline CSV (comma-separated)."""
    path = Path(path)
    _require_file(path, "centerline CSV")
    table = _read_table(path, ",", CENTERLINE_COLUMNS)
    if len(table) < MIN_CENTERLINE_POINTS:
        raise TrackFormatError(
            f"{path}: {len(table)} centerline points, need at least {MIN_CENTERLINE_POINTS}"
        )
    for col, name in ((2, "w_tr_right_m"), (3, "w_tr_left_m")):
        bad = np.flatnonzero(table[:, col] <= 0)
        if bad.size:
            raise TrackFormatError(
                f"{path}: column {name!r} must be > 0, got {table[bad[0], col]} "
                f"at data row {bad[0] + 1}"
            )
    return table[:, :2].copy(), table[:, 2].copy(), table[:, 3].copy()


def read_raceline_csv(path: str | Path) -> np.ndarray:
    """``(R, 7)`` raceline rows ``s, x, y, psi, kappa, vx, ax`` (semicolon-separated)."""
    path = Path(path)
    _require_file(path, "raceline CSV")
    table = _read_table(path, ";", RACELINE_COLUMNS)
    if len(table) < 2:
        raise TrackFormatError(f"{path}: {len(table)} raceline rows, need at least 2")
    return table


def find_track_file(directory: Path, name: str, suffix: str) -> Path | None:
    """``<name><suffix>`` in ``directory``, else the only ``*<suffix>`` there (folder names
    such as ``Mexico City`` hold ``MexicoCity_*`` files), else None."""
    exact = directory / f"{name}{suffix}"
    if exact.is_file():
        return exact
    matches = sorted(directory.glob(f"*{suffix}"))
    return matches[0] if len(matches) == 1 else None


def widths_on_curve(curve: "ClosedCurve", xy: np.ndarray, w_left: np.ndarray,
                    w_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Widths given at the points ``xy`` the curve was fitted through, carried onto ``curve.s``
    by arc length (the curve drops repeated points; then the points are projected)."""
    s_in = curve.input_s if len(curve.input_s) == len(xy) else curve.project(xy)[0]
    return (np.interp(curve.s, s_in, w_left, period=curve.length),
            np.interp(curve.s, s_in, w_right, period=curve.length))


def load_track_dir(directory: str | Path, name: str | None = None, wall_rule: str = "gym") -> "Track":
    """Build a :class:`Track` from one track folder (the raceline file is optional).

    The centerline CSV points are fitted by a closed spline (``ClosedCurve``); the
    widths are interpolated to the spline's samples by arc length. ``wall_rule``
    binarises the map image: ``"gym"`` (grey <= 128 is a wall, as the F1TENTH gym) or
    ``"map_server"`` (the YAML's ``occupied_thresh``); see `OccupancyMap.from_image`.
    The geometry is checked (`f1tenth_h2h.track.checks`): the image inside the folder,
    a map with free space, sane coordinates, a simple centerline through free space.
    """
    from f1tenth_h2h.track import checks
    from f1tenth_h2h.track.geometry import ClosedCurve
    from f1tenth_h2h.track.occupancy import OccupancyMap
    from f1tenth_h2h.track.track import Track

    directory = Path(directory)
    if not directory.is_dir():
        raise TrackNotFoundError(f"track folder not found: {directory}")
    name = name or directory.name
    yaml_path = find_track_file(directory, name, "_map.yaml")
    csv_path = find_track_file(directory, name, "_centerline.csv")
    if yaml_path is None:
        raise TrackNotFoundError(f"{directory}: no map YAML ({name}_map.yaml)")
    if csv_path is None:
        raise TrackNotFoundError(f"{directory}: no centerline CSV ({name}_centerline.csv)")
    raceline_path = find_track_file(directory, name, "_raceline.csv")

    meta = read_map_yaml(yaml_path)
    checks.check_image_inside(meta.image, directory, yaml_path)
    occupancy = OccupancyMap.from_image(read_map_image(meta.image), meta, wall_rule)
    checks.check_map(occupancy, yaml_path)
    xy, w_right, w_left = read_centerline_csv(csv_path)
    checks.check_centerline_points(xy, occupancy, csv_path)
    if np.hypot(*(xy[0] - xy[-1])) < 1e-9:  # a closing duplicate of the first point
        xy, w_right, w_left = xy[:-1], w_right[:-1], w_left[:-1]
    try:
        curve = ClosedCurve(xy)
    except ValueError as err:  # degenerate points; say which file
        raise TrackFormatError(f"{csv_path}: centerline cannot be fitted ({err})") from err
    checks.check_centerline(curve, occupancy, csv_path)
    wl, wr = widths_on_curve(curve, xy, w_left, w_right)
    raceline = read_raceline_csv(raceline_path) if raceline_path is not None else None
    return Track(
        name=name,
        centerline=curve,
        width_left=wl,
        width_right=wr,
        occupancy=occupancy,
        raceline=raceline,
        source=str(directory.resolve()),
    )


def write_track_dir(track: "Track", directory: str | Path, name: str | None = None) -> Path:
    """Write ``track`` in the F1TENTH racetracks format (e.g. to use a procedural track in
    another simulator); returns the track folder. ``name`` defaults to the folder's name.

    The centerline CSV holds the spline's dense samples, so loading it back gives the
    same curve to well under a millimetre; the image is the occupancy grid (0 = occupied,
    255 = free), so walls come back exactly.
    """
    from PIL import Image

    directory = Path(directory)
    name = name or directory.name
    if not name or any(ch in name for ch in '/\\:*?"<>|'):
        raise TrackFormatError(f"track file name {name!r} is not a portable file name")
    directory.mkdir(parents=True, exist_ok=True)
    occ = track.occupancy
    image = np.where(np.flipud(occ.occupied), 0, 255).astype(np.uint8)
    Image.fromarray(image, mode="L").save(directory / f"{name}_map.png")
    ox, oy = occ.origin
    (directory / f"{name}_map.yaml").write_text(
        f"image: {name}_map.png\nresolution: {occ.resolution!r}\n"
        f"origin: [{ox!r}, {oy!r}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    c = track.centerline
    table = np.column_stack([c.xy, track.width_right, track.width_left])
    np.savetxt(directory / f"{name}_centerline.csv", table, delimiter=", ", fmt="%.9f",
               header=", ".join(CENTERLINE_COLUMNS), comments="# ")
    if track.raceline is not None:
        np.savetxt(directory / f"{name}_raceline.csv", np.asarray(track.raceline), delimiter=";",
                   fmt="%.7f", header="; ".join(RACELINE_COLUMNS), comments="# ")
    return directory
