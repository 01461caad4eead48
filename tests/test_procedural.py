"""Procedural tracks: deterministic, closed, simple, F1TENTH-sized, walls where the corridor ends."""
from __future__ import annotations

import re

import numpy as np
import pytest
from shapely.geometry import LinearRing

from f1tenth_h2h.errors import TrackError
from f1tenth_h2h.track.procedural import generate_procedural_track

SEEDS = range(6)


@pytest.fixture(scope="module")
def tracks():
    return {seed: generate_procedural_track(seed) for seed in SEEDS}


def test_same_seed_identical_arrays(tracks):
    again = generate_procedural_track(4)
    first = tracks[4]
    np.testing.assert_array_equal(again.centerline.xy, first.centerline.xy)
    np.testing.assert_array_equal(again.occupancy.occupied, first.occupancy.occupied)
    assert again.occupancy.origin == first.occupancy.origin
    np.testing.assert_array_equal(again.walls, first.walls)


def test_seeds_differ(tracks):
    lengths = {round(t.length, 6) for t in tracks.values()}
    assert len(lengths) == len(SEEDS)


@pytest.mark.parametrize("seed", SEEDS)
def test_track_properties(tracks, seed):
    track = tracks[seed]
    c = track.centerline
    assert track.name == f"procedural:{seed}" and track.source == "procedural"
    assert track.raceline is None
    assert 60.0 <= track.length <= 150.0
    np.testing.assert_array_equal(track.width_left, 1.1)
    np.testing.assert_array_equal(track.width_right, 1.1)
    assert np.abs(c.curvature).max() <= 1 / 2.0  # min radius 2 m
    # a mix of straights and corners, not a blob
    assert (np.abs(c.curvature) < 0.01).mean() > 0.1
    assert (np.abs(c.curvature) > 0.1).mean() > 0.1
    # closed and simple, and so are both boundaries, which do not meet
    assert np.hypot(*(c.position(c.length) - c.position(0.0))) < 1e-9
    assert LinearRing(c.xy).is_simple
    left, right = track.boundaries()
    assert left.is_simple and right.is_simple and not left.intersects(right)


@pytest.mark.parametrize("seed", [0, 3])
def test_occupancy_is_the_corridor(tracks, seed):
    track = tracks[seed]
    c, occ = track.centerline, track.occupancy
    assert occ.resolution == 0.05
    for d in (0.0, 1.0, -1.0):
        assert not occ.is_occupied(c.to_cartesian(c.s, d)).any()
    for d in (1.2, -1.2, 1.55, -1.55):  # beyond the corridor: wall, at least 0.5 m thick
        assert occ.is_occupied(c.to_cartesian(c.s, d)).all()
    # every traced wall vertex is about half a width from the centerline
    walls = track.walls
    _, dist = c.project(np.concatenate([walls[:, :2], walls[:, 2:]]))
    np.testing.assert_allclose(np.abs(dist), 1.1, atol=0.05)


def test_starts_on_a_straight(tracks):
    for track in tracks.values():
        k = track.centerline.curvature
        near_start = np.concatenate([k[:10], k[-10:]])  # +-1 m around s = 0
        assert np.abs(near_start).max() < 0.1


def test_options_are_honoured():
    track = generate_procedural_track(1, width=1.6, length_range=(100.0, 150.0), min_radius=3.0, resolution=0.1)
    assert 100.0 <= track.length <= 150.0
    np.testing.assert_array_equal(track.width_left, 0.8)
    assert np.abs(track.centerline.curvature).max() <= 1 / 3.0
    assert track.occupancy.resolution == 0.1


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(seed=-1), "seed must be a non-negative integer, got -1"),
        (dict(seed="3"), "seed must be a non-negative integer, got '3'"),
        (dict(seed=True), "seed must be a non-negative integer, got True"),
        (dict(seed=0, width=0.0), "width must be in (0, 10] metres, got 0.0"),
        (dict(seed=0, min_radius=1.0), "min_radius (1.0) must exceed half the width (1.1)"),
        (dict(seed=0, length_range=(50, 40)), "length_range must be (min, max) with 10 <= min < max"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(TrackError, match=re.escape(message)):
        generate_procedural_track(**kwargs)


def test_impossible_request_fails_clearly():
    with pytest.raises(TrackError, match=re.escape("no valid procedural track for seed 2 in 5 attempts")):
        generate_procedural_track(2, length_range=(20.0, 21.0), min_radius=6.0, max_attempts=5)
