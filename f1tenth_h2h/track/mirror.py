"""Left-right mirror images of tracks: the same circuit with every left-hander a right-hander.

Austin, the paper's training track, turns mostly left; the novel tracks have right-hand
hairpins sharper than any right-hander on it (Hockenheim's at s ≈ 166 m, Moscow's at
s ≈ 150 m). A policy trained on Austin and on its mirror image has driven both kinds.

The mirror is ``y -> -y`` with the driving order kept, so the car still drives forward:
headings and curvatures change sign, the left and right widths swap, and the map image is
flipped top to bottom. ``load_track("Austin:mirror")`` gives it by name (`MIRROR_SUFFIX`),
so scenario sets, workers and agents can name it like any other track.
"""
from __future__ import annotations

import numpy as np

from f1tenth_h2h.track.track import Track

MIRROR_SUFFIX = ":mirror"
"""A track name ending in this names the mirror image of the track before it."""


def is_mirror_name(name: object) -> bool:
    """Whether ``name`` names a mirrored track (``"Austin:mirror"``)."""
    return isinstance(name, str) and name.endswith(MIRROR_SUFFIX) and len(name) > len(MIRROR_SUFFIX)


def mirror_name(name: str) -> str:
    """The name of the mirror image of track ``name``; mirroring twice gives the original name."""
    return name[: -len(MIRROR_SUFFIX)] if is_mirror_name(name) else name + MIRROR_SUFFIX


def mirror_track(track: Track) -> Track:
    """The mirror image of ``track`` (``y -> -y``, driving order kept), named `mirror_name`.

    The centerline is refitted through the mirrored dense samples (the same arc lengths
    to well under a millimetre), the occupancy grid is flipped exactly, and a raceline's
    ``y``, heading and curvature change sign.
    """
    from f1tenth_h2h.track.files import widths_on_curve
    from f1tenth_h2h.track.geometry import ClosedCurve
    from f1tenth_h2h.track.occupancy import OccupancyMap

    xy = track.centerline.xy * np.array([1.0, -1.0])
    curve = ClosedCurve(xy, spacing=track.centerline.ds)
    # the left side of the mirror is the right side of the original
    width_left, width_right = widths_on_curve(curve, xy, track.width_right, track.width_left)
    occ = track.occupancy
    rows = occ.occupied.shape[0]
    ox, oy = occ.origin
    # cell row r covers y in [oy + r·res, oy + (r+1)·res): mirrored, row rows-1-r covers the negated span
    occupancy = OccupancyMap(np.flipud(occ.occupied).copy(), occ.resolution, (ox, -(oy + rows * occ.resolution)))
    raceline = None
    if track.raceline is not None:
        raceline = np.array(track.raceline, dtype=float, copy=True)
        raceline[:, 2:5] *= -1.0  # y, psi (heading from +x), kappa
    return Track(name=mirror_name(track.name), centerline=curve, width_left=width_left, width_right=width_right,
                 occupancy=occupancy, raceline=raceline, source=f"mirror of {track.source or track.name}")
