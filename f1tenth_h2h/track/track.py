"""The `Track` a simulator and an agent need: walls, centerline, widths, reference lines."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # imported lazily to keep `import f1tenth_h2h` light
    from shapely.geometry import LineString

    from f1tenth_h2h.track.geometry import ClosedCurve
    from f1tenth_h2h.track.occupancy import OccupancyMap
    from f1tenth_h2h.track.reference import ReferenceLine

REFERENCE_FRACTIONS: dict[str, float] = {"left": 0.35, "center": 0.50, "right": 0.65}
"""Reference lines as a fraction of the track width measured from the left boundary."""


@dataclass
class Track:
    """A closed racetrack.

    Attributes:
        name: e.g. ``"Austin"`` or ``"procedural:7"``.
        centerline: closed spline through the centerline CSV points (arc length ``s``).
        width_left: ``(K,)`` metres to the nominal left boundary at ``centerline.s``.
        width_right: ``(K,)`` metres to the nominal right boundary at ``centerline.s``.
        occupancy: the map image as an occupancy grid (walls are what the image says).
        raceline: optional ``(R, 7)`` array of the raceline CSV
            (s, x, y, psi, kappa, vx, ax) when the track ships one.
        source: where the files came from (a directory, or ``"procedural"``).
    """

    name: str
    centerline: "ClosedCurve"
    width_left: np.ndarray
    width_right: np.ndarray
    occupancy: "OccupancyMap"
    raceline: np.ndarray | None = None
    source: str = ""
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def length(self) -> float:
        """Centerline lap length in metres."""
        return float(self.centerline.length)

    @property
    def walls(self) -> np.ndarray:
        """``(M, 4)`` wall segments ``[x0, y0, x1, y1]`` traced on the map image (cached)."""
        if "walls" not in self._cache:
            self._cache["walls"] = self.occupancy.wall_segments()
        return self._cache["walls"]

    def widths_at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal ``(w_left, w_right)`` at arc lengths ``s`` (periodic interpolation)."""
        s = np.mod(np.asarray(s, dtype=float), self.length)
        xp = np.append(self.centerline.s, self.length)
        wl = np.interp(s, xp, np.append(self.width_left, self.width_left[0]))
        wr = np.interp(s, xp, np.append(self.width_right, self.width_right[0]))
        return wl, wr

    def reference_lines(self) -> dict[str, "ReferenceLine"]:
        """The ``left``/``center``/``right`` reference lines with speed profiles (cached)."""
        if "reference_lines" not in self._cache:
            from f1tenth_h2h.track.reference import make_reference_lines

            self._cache["reference_lines"] = make_reference_lines(self)
        return self._cache["reference_lines"]

    def reference_line(self, name: str) -> "ReferenceLine":
        """One reference line by name (``left``, ``center`` or ``right``)."""
        lines = self.reference_lines()
        if name not in lines:
            raise KeyError(f"unknown reference line {name!r}; expected one of {sorted(lines)}")
        return lines[name]

    def boundaries(self) -> tuple["LineString", "LineString"]:
        """Nominal left and right boundaries (centerline ± width) as shapely rings."""
        if "boundaries" not in self._cache:
            from shapely.geometry import LinearRing

            c = self.centerline
            n = c.normal
            left = c.xy + n * self.width_left[:, None]
            right = c.xy - n * self.width_right[:, None]
            self._cache["boundaries"] = (LinearRing(left), LinearRing(right))
        return self._cache["boundaries"]
