"""Geometry checks of a track folder, so a broken track fails at load, not as a crash at step 1.

`load_track_dir` runs them in order: the map image lies inside the track folder, the
map is big enough and has free space, no coordinate is absurd, every centerline point
is on the map, and the fitted centerline is simple and runs through free space.
Each error names the file and the offending value.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from f1tenth_h2h.errors import TrackFormatError

if TYPE_CHECKING:
    from f1tenth_h2h.track.geometry import ClosedCurve
    from f1tenth_h2h.track.occupancy import OccupancyMap

MIN_MAP_PIXELS = 16
"""A map image must be at least this many pixels on each side: smaller holds no track."""
MAX_COORDINATE = 1e5
"""Metres: coordinates beyond ±this from the map frame's origin lose the precision the
simulator needs (float32 scans and footprints resolve ~1 cm at 1e5 m)."""


def check_image_inside(image: Path, directory: Path, yaml_path: Path) -> None:
    """The map image a YAML names must be a file inside its track folder."""
    folder = Path(directory).resolve()
    if not Path(image).resolve().is_relative_to(folder):
        raise TrackFormatError(
            f"{yaml_path}: field 'image' points outside the track folder {folder}: {image}; "
            "a track folder must hold its own map image"
        )


def check_map(occupancy: "OccupancyMap", yaml_path: Path) -> None:
    """The map is at least `MIN_MAP_PIXELS` on each side, has free pixels and a sane origin."""
    h, w = occupancy.shape
    if min(h, w) < MIN_MAP_PIXELS:
        raise TrackFormatError(
            f"{yaml_path}: map image is {w}x{h} pixels; a track needs at least "
            f"{MIN_MAP_PIXELS}x{MIN_MAP_PIXELS}"
        )
    if occupancy.occupied.all():
        raise TrackFormatError(f"{yaml_path}: map image has no free pixel (all walls): nowhere to drive")
    ox, oy = occupancy.origin
    if max(abs(ox), abs(oy)) > MAX_COORDINATE:
        raise TrackFormatError(
            f"{yaml_path}: field 'origin' is ({ox:g}, {oy:g}); coordinates beyond ±{MAX_COORDINATE:g} m "
            "lose the simulator's precision: shift the map and the centerline toward (0, 0)"
        )


def check_centerline_points(xy: np.ndarray, occupancy: "OccupancyMap", csv_path: Path) -> None:
    """Every centerline CSV point has a sane coordinate and lies on the map image.

    A single bad row is named (an outlier such as 1e30 would otherwise collapse the
    spline fit into "needs at least 3 distinct points").
    """
    far = np.flatnonzero(np.abs(xy).max(axis=1) > MAX_COORDINATE)
    if 0 < far.size < len(xy):
        i = int(far[0])
        raise TrackFormatError(
            f"{csv_path}: data row {i + 1} ({xy[i, 0]:g}, {xy[i, 1]:g}) is an outlier: beyond "
            f"±{MAX_COORDINATE:g} m while the other points span {_span(np.delete(xy, far, axis=0))}"
        )
    x0, x1, y0, y1 = occupancy.extent
    off = np.flatnonzero((xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1))
    if off.size == len(xy):
        raise TrackFormatError(
            f"{csv_path}: the centerline lies wholly off the map image (points span {_span(xy)}, "
            f"the image x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m): shifted coordinates, or another map's CSV?"
        )
    if off.size:
        i = int(off[0])
        raise TrackFormatError(
            f"{csv_path}: data row {i + 1} ({xy[i, 0]:g}, {xy[i, 1]:g}) lies off the map image "
            f"(x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m); {off.size} of {len(xy)} points do"
        )


def check_centerline(curve: "ClosedCurve", occupancy: "OccupancyMap", csv_path: Path) -> None:
    """The fitted centerline does not cross itself and runs through free space all the way."""
    import shapely
    from shapely.validation import explain_validity

    ring = shapely.LinearRing(curve.xy)
    if not ring.is_simple:
        where = explain_validity(shapely.Polygon(curve.xy))
        raise TrackFormatError(f"{csv_path}: the centerline crosses itself ({where}); a lap must be a simple loop")
    walled = np.flatnonzero(occupancy.is_occupied(curve.xy))
    if walled.size:
        i = int(walled[0])
        x, y = curve.xy[i]
        raise TrackFormatError(
            f"{csv_path}: the centerline leaves the drivable area: {walled.size} of {len(curve.xy)} samples "
            f"lie in walls of the map, first at s = {curve.s[i]:.2f} m ({x:.2f}, {y:.2f})"
        )


def _span(xy: np.ndarray) -> str:
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return f"x {lo[0]:g}..{hi[0]:g}, y {lo[1]:g}..{hi[1]:g} m"
