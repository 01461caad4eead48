"""Footprints, car–wall and car–car collisions at known distances (touching counts)."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.sim.collisions import car_corners, car_overlap, wall_collisions
from f1tenth_h2h.sim.segment_grid import SegmentGrid

L, W = 0.58, 0.31
HALF_DIAG_45 = (L / 2 + W / 2) * math.sqrt(0.5)  # reach of a corner at yaw 45°, along x or y

# free 20 m × 20 m map centred on the origin (1 cell = 0.1 m), one wall at y = 1
FREE = np.zeros((200, 200), dtype=bool)
ORIGIN = np.array([-10.0, -10.0])
WALL = SegmentGrid.build(np.array([[-10.0, 1.0, 10.0, 1.0]]))


def _corners(poses, dims=(L, W)):
    poses = np.asarray(poses, dtype=float).reshape(-1, 2, 3)
    out = np.empty((len(poses), 2, 4, 2))
    car_corners(poses, np.broadcast_to(np.asarray(dims, float), (len(poses), 2, 2)).copy(), out)
    return poses, out


def _wall_hits(ego, grid=WALL, occupied=FREE, origin=ORIGIN, dims=(L, W)):
    poses, corners = _corners([ego, (0.0, -5.0, 0.0)], dims)
    out = np.zeros((1, 2), dtype=bool)
    wall_collisions(poses, corners, grid, occupied, 0.1, origin, out)
    assert not out[0, 1]
    return bool(out[0, 0])


def test_corners_are_counter_clockwise_from_rear_right():
    _, c = _corners([(1.0, 2.0, math.pi / 2), (0.0, 0.0, 0.0)])
    np.testing.assert_allclose(c[0, 0], [[1.155, 1.71], [1.155, 2.29], [0.845, 2.29], [0.845, 1.71]], atol=1e-12)
    np.testing.assert_allclose(c[0, 1], [[-0.29, -0.155], [0.29, -0.155], [0.29, 0.155], [-0.29, 0.155]])
    x, y = c[0, 0, :, 0], c[0, 0, :, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(L * W)  # positive: CCW


@pytest.mark.parametrize(
    "ego, hit",
    [
        ((0.0, 1.0 - W / 2, 0.0), True),  # just touching
        ((0.0, 1.0 - W / 2 - 0.001, 0.0), False),  # 1 mm clear
        ((3.0, 1.0 - L / 2, math.pi / 2), True),  # nose touching, car facing the wall
        ((3.0, 1.0 - L / 2 - 0.001, math.pi / 2), False),
        ((0.0, 1.0 - HALF_DIAG_45 + 0.001, math.pi / 4), True),  # rotated corner pokes 1 mm in
        ((0.0, 1.0 - HALF_DIAG_45 - 0.001, math.pi / 4), False),
        ((0.0, 1.0, 0.3), True),  # straddling the wall
    ],
)
def test_car_against_a_wall(ego, hit):
    assert _wall_hits(ego) is hit


def test_car_inside_an_occupied_region_is_a_collision():
    occupied = FREE.copy()
    occupied[150:190, 150:190] = True  # x, y in [5, 9): a solid block, walls traced only around it
    block = np.array([[5, 5, 9, 5], [9, 5, 9, 9], [9, 9, 5, 9], [5, 9, 5, 5]], dtype=float)
    grid = SegmentGrid.build(block)
    assert _wall_hits((7.0, 7.0, 0.4), grid=grid, occupied=occupied)  # no edge crosses: centre test
    assert not _wall_hits((4.0, 4.0, 0.4), grid=grid, occupied=occupied)
    assert _wall_hits((-10.5, 0.0, 0.0), grid=grid, occupied=occupied)  # outside the map


def test_a_wall_entirely_inside_the_footprint_is_a_collision():
    pebble = SegmentGrid.build(np.array([[0.1, 0.0, 0.12, 0.05]]))
    assert _wall_hits((0.0, 0.0, 0.0), grid=pebble)
    assert not _wall_hits((0.0, 0.5, 0.0), grid=pebble)


def test_cars_larger_than_the_contact_reach_fall_back_to_a_wider_search():
    grid = SegmentGrid.build(np.array([[-10.0, 1.0, 10.0, 1.0]]), contact_reach=0.2)
    assert _wall_hits((0.0, 1.0 - W / 2, 0.0), grid=grid)
    assert not _wall_hits((0.0, 1.0 - W / 2 - 0.001, 0.0), grid=grid)
    assert _wall_hits((0.0, 1.0 - 1.5, 0.0), grid=grid, dims=(6.0, 3.0))  # 3 m wide truck


@pytest.mark.parametrize(
    "other, hit",
    [
        ((0.3, 0.1, 0.2), True),  # overlapping
        ((L + 0.001, 0.0, 0.0), False),  # 1 mm behind the front face
        ((L, 0.0, 0.0), True),  # face to face, touching
        ((L, W, 0.0), True),  # touching at the corners
        ((L + 0.001, W + 0.001, 0.0), False),
        ((0.0, W + 0.001, 0.0), False),  # side by side, 1 mm apart
        ((L / 2 + HALF_DIAG_45 - 0.001, 0.0, math.pi / 4), True),  # rotated corner into the front face
        ((L / 2 + HALF_DIAG_45 + 0.001, 0.0, math.pi / 4), False),
    ],
)
def test_car_overlap_known_distances(other, hit):
    _, c = _corners([(0.0, 0.0, 0.0), other])
    out = np.zeros(1, dtype=bool)
    car_overlap(c, out)
    assert bool(out[0]) is hit


def test_sat_separates_rotated_cars_whose_bounding_boxes_overlap():
    yaw = math.pi / 4
    n = np.array([-math.sin(yaw), math.cos(yaw)])  # the cars' left normal
    for gap, hit in ((0.001, False), (-0.001, True)):
        off = (W + gap) * n
        _, c = _corners([(0.0, 0.0, yaw), (off[0], off[1], yaw)])
        lo = np.maximum(c[0, 0].min(0), c[0, 1].min(0))
        hi = np.minimum(c[0, 0].max(0), c[0, 1].max(0))
        assert np.all(lo < hi)  # axis-aligned boxes overlap either way
        out = np.zeros(1, dtype=bool)
        car_overlap(c, out)
        assert bool(out[0]) is hit


def test_batched_results_match_one_by_one():
    rng = np.random.default_rng(2)
    n = 300
    poses = np.column_stack([rng.uniform(-2, 2, (n, 2)), rng.uniform(0.5, 1.2, n), rng.uniform(-3, 3, n)])
    poses = np.stack([poses[:, [0, 2, 3]], np.column_stack([poses[:, 1], poses[:, 2] + 0.2, -poses[:, 3]])], 1)
    poses, corners = _corners(poses)
    walls, cars = np.zeros((n, 2), dtype=bool), np.zeros(n, dtype=bool)
    wall_collisions(poses, corners, WALL, FREE, 0.1, ORIGIN, walls)
    car_overlap(corners, cars)
    assert 0 < walls.sum() < 2 * n and 0 < cars.sum() < n
    for i in range(0, n, 37):
        one = np.zeros((1, 2), dtype=bool)
        wall_collisions(poses[i : i + 1], corners[i : i + 1], WALL, FREE, 0.1, ORIGIN, one)
        assert np.array_equal(one[0], walls[i])


def test_bad_shapes_raise():
    with pytest.raises(SimulationError, match=re.escape("out (N, 2)")):
        wall_collisions(np.zeros((2, 2, 3)), np.zeros((2, 2, 4, 2)), WALL, FREE, 0.1, ORIGIN, np.zeros(2, bool))
    with pytest.raises(SimulationError, match="occupied must be a 2-D bool array"):
        wall_collisions(np.zeros((1, 2, 3)), np.zeros((1, 2, 4, 2)), WALL, FREE.astype(int), 0.1, ORIGIN,
                        np.zeros((1, 2), bool))
