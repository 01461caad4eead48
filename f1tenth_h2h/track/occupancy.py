"""Occupancy grid of a track: the map image as booleans, its distance field and wall segments.

Conventions (docs/architecture.md): ``occupied[row, col]`` with row 0 at the BOTTOM
(``y = origin_y``); cell ``(r, c)`` covers ``[ox + c·res, ox + (c+1)·res) ×
[oy + r·res, oy + (r+1)·res)``; everything outside the image is occupied.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from f1tenth_h2h.errors import TrackError, TrackFormatError

if TYPE_CHECKING:
    from f1tenth_h2h.track.files import MapMeta
    from f1tenth_h2h.track.geometry import ClosedCurve

WALL_RULES = ("gym", "map_server")
"""How a grey map image becomes walls (`OccupancyMap.from_image`): the F1TENTH gym's
binarisation (the default: the paper's numbers come from it) or ROS map_server's."""
GYM_OCCUPIED_GREY = 128
"""The gym's rule (``ScanSimulator2D.set_map``): a pixel with grey value <= 128 is a wall."""

WALL_SIMPLIFY_FRACTION = 0.25
"""Douglas–Peucker tolerance of the traced walls, as a fraction of the resolution."""


class OccupancyMap:
    """A boolean occupancy grid in the world frame.

    Args:
        occupied: ``(H, W)`` bool, row 0 at the bottom.
        resolution: metres per cell (> 0).
        origin: ``(x, y)`` world position of the bottom-left corner of cell ``(0, 0)``.
    """

    def __init__(self, occupied: np.ndarray, resolution: float, origin: tuple[float, float]):
        occupied = np.asarray(occupied)
        if occupied.ndim != 2 or occupied.size == 0:
            raise TrackFormatError(f"occupied must be a non-empty (H, W) array, got shape {occupied.shape}")
        resolution = float(resolution)
        if not np.isfinite(resolution) or resolution <= 0:
            raise TrackFormatError(f"resolution must be a finite number > 0, got {resolution}")
        origin = np.asarray(origin, dtype=np.float64).reshape(-1)
        if origin.shape != (2,) or not np.all(np.isfinite(origin)):
            raise TrackFormatError(f"origin must be two finite numbers (x, y), got {origin.tolist()}")
        self.occupied = np.ascontiguousarray(occupied.astype(bool))
        self.resolution = resolution
        self.origin = (float(origin[0]), float(origin[1]))
        self._distance: np.ndarray | None = None

    # --- construction -------------------------------------------------------------------
    @classmethod
    def from_image(cls, image: np.ndarray, meta: "MapMeta", rule: str = "gym") -> "OccupancyMap":
        """Binarise a grey image stored top row first.

        ``rule="gym"`` (default, as the F1TENTH gym): a pixel is occupied when its grey
        value ``v <= 128``; with ``negate`` the image is inverted first (``255 - v <= 128``);
        the YAML thresholds are ignored, as the gym ignores them.
        ``rule="map_server"`` (ROS): occupied when the occupancy probability
        ``p = (255 - v) / 255`` (``v / 255`` when ``negate``) exceeds ``occupied_thresh``
        (grey <= 140 at the usual 0.45). On anti-aliased maps the two differ by up to a
        pixel at the walls.
        """
        v = np.asarray(image, dtype=np.float64)
        if meta.negate:
            v = 255.0 - v
        if rule == "gym":
            occupied = v <= GYM_OCCUPIED_GREY
        elif rule == "map_server":
            occupied = (255.0 - v) / 255.0 > meta.occupied_thresh
        else:
            raise TrackError(f"rule must be one of {WALL_RULES}, got {rule!r}")
        return cls(np.flipud(occupied), meta.resolution, meta.origin[:2])

    @classmethod
    def from_yaml(cls, yaml_path: str | Path, rule: str = "gym") -> "OccupancyMap":
        """Read ``<Name>_map.yaml`` and the image it names (``rule``: see `from_image`)."""
        from f1tenth_h2h.track.files import read_map_image, read_map_yaml

        meta = read_map_yaml(yaml_path)
        return cls.from_image(read_map_image(meta.image), meta, rule)

    # --- geometry -------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in cells."""
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the image in metres (for ``imshow(origin="lower")``)."""
        h, w = self.shape
        ox, oy = self.origin
        return ox, ox + w * self.resolution, oy, oy + h * self.resolution

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(row, col, inside)`` of the cells holding points ``xy (..., 2)``; NaN is outside."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.shape[-1:] != (2,):
            raise ValueError(f"xy must have shape (..., 2), got {xy.shape}")
        with np.errstate(invalid="ignore"):
            fc = np.floor((xy[..., 0] - self.origin[0]) / self.resolution)
            fr = np.floor((xy[..., 1] - self.origin[1]) / self.resolution)
            h, w = self.shape
            inside = (fr >= 0) & (fr < h) & (fc >= 0) & (fc < w)  # False for NaN
        row = np.where(inside, fr, 0).astype(np.intp)
        col = np.where(inside, fc, 0).astype(np.intp)
        return row, col, inside

    def is_occupied(self, xy: np.ndarray) -> np.ndarray:
        """Bool ``(...)``: whether each point ``xy (..., 2)`` lies in an occupied cell
        (points outside the image, or NaN, count as occupied)."""
        row, col, inside = self.cells(xy)
        return np.where(inside, self.occupied[row, col], True)

    @property
    def distance(self) -> np.ndarray:
        """``(H, W)`` float32 metres from each cell centre to the nearest occupied cell
        centre (0 in occupied cells; the frame outside the image counts as occupied)."""
        if self._distance is None:
            from scipy.ndimage import distance_transform_edt

            free = np.pad(~self.occupied, 1, constant_values=False)
            edt = distance_transform_edt(free)[1:-1, 1:-1]
            self._distance = (edt * self.resolution).astype(np.float32)
        return self._distance

    def distance_at(self, xy: np.ndarray) -> np.ndarray:
        """:attr:`distance` of the cell holding each point ``xy (..., 2)`` (0 outside)."""
        row, col, inside = self.cells(xy)
        return np.where(inside, self.distance[row, col], np.float32(0.0))

    def wall_segments(self, tolerance: float | None = None) -> np.ndarray:
        """``(M, 4)`` float64 segments ``[x0, y0, x1, y1]`` on the free/occupied boundary.

        Marching squares at level 0.5 over the cell-centre values (the grid padded with
        occupied cells so every contour closes) puts each vertex exactly on the edge
        shared by a free and an occupied cell; Douglas–Peucker keeps a subset of those
        vertices, so no segment strays more than ``tolerance`` metres (default
        ``0.25·resolution``) from the traced boundary. On Austin: 9714 segments at
        0.25·res, 4932 at 0.5·res, 521 at 1.0·res.
        """
        import contourpy
        import shapely

        occ = np.pad(self.occupied, 1, constant_values=True).astype(np.float64)
        h, w = occ.shape
        res = self.resolution
        # padded index j is original index j-1, whose centre is origin + (j - 1 + 0.5)·res
        x = self.origin[0] + (np.arange(w) - 0.5) * res
        y = self.origin[1] + (np.arange(h) - 0.5) * res
        lines = contourpy.contour_generator(x, y, occ, line_type="Separate").lines(0.5)
        lines = [ln for ln in lines if len(ln) >= 2]
        if not lines:
            return np.zeros((0, 4), dtype=np.float64)
        ids = np.repeat(np.arange(len(lines)), [len(ln) for ln in lines])
        geoms = shapely.linestrings(np.concatenate(lines), indices=ids)
        tol = WALL_SIMPLIFY_FRACTION * res if tolerance is None else float(tolerance)
        if not tol >= 0:
            raise ValueError(f"tolerance must be >= 0 metres, got {tolerance!r}")
        geoms = shapely.simplify(geoms, tol, preserve_topology=True)
        coords, index = shapely.get_coordinates(geoms, return_index=True)
        same = index[1:] == index[:-1]
        segs = np.hstack([coords[:-1][same], coords[1:][same]])
        keep = np.any(segs[:, :2] != segs[:, 2:], axis=1)
        return np.ascontiguousarray(segs[keep], dtype=np.float64)

    def __repr__(self) -> str:
        h, w = self.shape
        return f"OccupancyMap({h}x{w}, resolution={self.resolution}, origin={self.origin})"


def rasterise_corridor(
    centerline: "ClosedCurve",
    width_left: float | np.ndarray,
    width_right: float | np.ndarray,
    resolution: float = 0.05,
    margin: float = 1.0,
) -> OccupancyMap:
    """An occupancy map that is free exactly inside the corridor ``-w_right ≤ d ≤ w_left``.

    The corridor is the union of the quads between consecutive left/right boundary
    samples (``xy ± normal·w`` at ``centerline.s``); a cell is free when its centre lies
    inside it. ``margin`` metres of occupied cells surround the corridor.

    Args:
        centerline: the closed centerline.
        width_left, width_right: scalars or ``(K,)`` arrays at ``centerline.s`` (metres, > 0).
        resolution: metres per cell.
        margin: occupied border around the corridor's bounding box (metres).
    """
    import shapely

    xy = np.asarray(centerline.xy, dtype=np.float64)
    normal = np.asarray(centerline.normal, dtype=np.float64)
    k = len(xy)
    widths = []
    for label, value in (("width_left", width_left), ("width_right", width_right)):
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape not in ((), (k,)):
            raise TrackError(f"{label} must be a scalar or shape ({k},) like centerline.s, got {arr.shape}")
        if not np.all(np.isfinite(arr) & (arr > 0)):
            raise TrackError(f"{label} must be finite and > 0 everywhere")
        widths.append(np.broadcast_to(arr, (k,)))
    wl, wr = widths
    if not resolution > 0 or not margin >= 0:
        raise TrackError(f"resolution must be > 0 and margin >= 0, got {resolution}, {margin}")
    left = xy + normal * wl[:, None]
    right = xy - normal * wr[:, None]
    nxt = np.roll(np.arange(k), -1)
    quads = np.stack([left, left[nxt], right[nxt], right, left], axis=1)  # (K, 5, 2)
    polys = shapely.polygons(quads)
    bad = ~shapely.is_valid(polys)
    if np.any(bad):
        polys[bad] = shapely.make_valid(polys[bad])
    corridor = shapely.union_all(polys)
    shapely.prepare(corridor)

    pts = np.concatenate([left, right])
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    w, h = np.ceil((hi - lo) / resolution).astype(int)
    cx = lo[0] + (np.arange(w) + 0.5) * resolution
    cy = lo[1] + (np.arange(h) + 0.5) * resolution
    gx, gy = np.meshgrid(cx, cy)  # (h, w), row 0 = lowest y
    free = shapely.contains_xy(corridor, gx.ravel(), gy.ravel()).reshape(h, w)
    return OccupancyMap(~free, resolution, (float(lo[0]), float(lo[1])))
