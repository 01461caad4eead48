"""Mirror images of tracks: ``y -> -y`` with the driving order kept, by name as ``"<track>:mirror"``."""
from __future__ import annotations

import numpy as np
import pytest

from f1tenth_h2h.sim.collisions import car_corners
from f1tenth_h2h.sim.lidar import LidarConfig, scan_worlds
from f1tenth_h2h.sim.segment_grid import SegmentGrid
from f1tenth_h2h.track.lookup import load_track
from f1tenth_h2h.track.mirror import is_mirror_name, mirror_name, mirror_track
from f1tenth_h2h.training.mirror import mirror_beam_order

TRACK = "procedural:2"
FLIP = np.array([1.0, -1.0])


@pytest.fixture(scope="module")
def pair():
    return load_track(TRACK), load_track(TRACK + ":mirror")


def test_names():
    assert mirror_name("Austin") == "Austin:mirror" and mirror_name("Austin:mirror") == "Austin"
    assert is_mirror_name("procedural:3:mirror") and not is_mirror_name("procedural:3")
    assert not is_mirror_name(":mirror") and not is_mirror_name(None)


def test_the_mirror_reflects_the_centerline_widths_and_walls(pair):
    track, mirror = pair
    assert mirror.name == TRACK + ":mirror" and load_track(TRACK + ":mirror") is mirror  # cached
    assert mirror.length == pytest.approx(track.length, abs=1e-4)
    s = np.linspace(0.0, track.length, 301, endpoint=False)
    np.testing.assert_allclose(mirror.centerline.position(s), track.centerline.position(s) * FLIP, atol=1e-4)
    np.testing.assert_allclose(mirror.centerline.curvature_at(s), -track.centerline.curvature_at(s), atol=1e-3)
    assert np.abs(track.centerline.curvature_at(s)).max() > 0.05  # the track bends: the sign test can fail
    wl, wr = track.widths_at(s)
    mwl, mwr = mirror.widths_at(s)
    np.testing.assert_allclose(mwl, wr, atol=1e-6)
    np.testing.assert_allclose(mwr, wl, atol=1e-6)
    for d in (-0.6, 0.0, 0.45):  # the free space around the line: the wall distance at mirrored points
        got = mirror.occupancy.distance_at(mirror.centerline.to_cartesian(s, -d))
        want = track.occupancy.distance_at(track.centerline.to_cartesian(s, d))
        np.testing.assert_allclose(got, want, atol=1e-6)
    twice = mirror_track(mirror)
    assert twice.name == TRACK
    np.testing.assert_allclose(twice.centerline.position(s), track.centerline.position(s), atol=1e-4)
    assert np.array_equal(twice.occupancy.occupied, track.occupancy.occupied)


def test_a_raceline_changes_the_sign_of_y_heading_and_curvature(pair):
    track, _ = pair
    raceline = np.column_stack([np.arange(4.0), np.arange(4.0), np.full(4, 2.0), np.full(4, 0.3),
                                np.full(4, 0.1), np.full(4, 5.0), np.zeros(4)])
    import dataclasses

    mirrored = mirror_track(dataclasses.replace(track, raceline=raceline, _cache={})).raceline
    np.testing.assert_array_equal(mirrored[:, [0, 1, 5, 6]], raceline[:, [0, 1, 5, 6]])
    np.testing.assert_array_equal(mirrored[:, 2:5], -raceline[:, 2:5])


def test_the_lidar_on_the_mirror_sees_the_mirrored_scan(pair):
    """A car at (s, d, yaw) on the track and at (s, -d, -yaw) on the mirror: the scans are each
    other's in `mirror_beam_order` (left and right beams swapped), within the walls' tracing."""
    track, mirror = pair
    angles = LidarConfig().angles()
    scans = []
    for t, sign in ((track, 1.0), (mirror, -1.0)):
        grid = SegmentGrid.build(np.asarray(t.walls, float))
        s, d = 37.0, 0.2 * sign
        xy = t.centerline.to_cartesian(s, d)
        yaw = float(t.centerline.heading_at(s)) + 0.15 * sign
        other = t.centerline.to_cartesian(s + 2.5, -0.1 * sign)
        poses = np.array([[[xy[0], xy[1], yaw], [other[0], other[1], float(t.centerline.heading_at(s + 2.5))]]])
        corners = np.empty((1, 2, 4, 2))
        car_corners(poses, np.full((1, 2, 2), (0.58, 0.31)), corners)
        out = np.empty((1, 2, len(angles)), np.float32)
        scan_worlds(poses, corners, grid, angles, 10.0, out)
        scans.append(out[0, 0])
    original, mirrored = scans
    assert np.sum(original < 10.0) > 1000  # walls and the other car are in view
    np.testing.assert_allclose(mirrored, original[mirror_beam_order(len(angles))], atol=0.05)
