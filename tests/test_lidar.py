"""LiDAR sweep: known-answer scenes and exact agreement with the brute-force reference."""
from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.sim.collisions import car_corners
from f1tenth_h2h.sim.lidar import LidarConfig, make_beam_layout, scan_reference, scan_worlds
from f1tenth_h2h.sim.segment_grid import SegmentGrid

CAR = (0.58, 0.31)
TOL = 1e-5  # m; float32 output


def _scan(segments, ego, other=None, angles=None, range_max=10.0, grid=None):
    """Scan from ``ego`` (x, y, yaw); the other car is parked far away unless given."""
    angles = LidarConfig().angles() if angles is None else angles
    grid = grid or SegmentGrid.build(np.asarray(segments, float).reshape(-1, 4))
    poses = np.array([[ego, other if other is not None else (1e4, 1e4, 0.0)]], dtype=float)
    corners = np.empty((1, 2, 4, 2))
    car_corners(poses, np.full((1, 2, 2), CAR), corners)
    out = np.empty((1, 2, len(angles)), np.float32)
    scan_worlds(poses, corners, grid, np.asarray(angles), range_max, out)
    return out[0, 0], out[0, 1], corners[0]


def test_angles_follow_the_documented_conventions():
    a = LidarConfig().angles()
    assert a.shape == (1440,) and a[0] == -math.pi and a[720] == 0.0
    assert np.allclose(np.diff(a), 2 * math.pi / 1440)
    g = LidarConfig(n_beams=1080, fov=4.71238898, layout="gym").angles()
    assert g[0] == pytest.approx(-4.71238898 / 2) and g[-1] == pytest.approx(4.71238898 / 2)
    assert np.array_equal(LidarConfig().beam_indices(8), np.arange(0, 1440, 8))
    assert np.array_equal(LidarConfig().beam_view(8).angles, a[::8])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(layout="polar"), "lidar layout must be one of ('circle', 'gym'), got 'polar'"),
        (dict(n_beams=0), "n_beams must be an integer >= 1"),
        (dict(n_beams=1, layout="gym"), "n_beams must be an integer >= 2"),
        (dict(fov=7.0), "fov must be in (0, 2π] rad, got 7.0"),
        (dict(range_max=-1.0), "range_max must be a positive number of metres, got -1.0"),
        (dict(dropout=1.0), "dropout must be a probability in [0, 1), got 1.0"),
        (dict(noise_std=-0.1), "noise_std must be >= 0 m, got -0.1"),
    ],
)
def test_config_errors_name_the_field(kwargs, message):
    with pytest.raises(SimulationError, match=re.escape(message)):
        LidarConfig(**kwargs)


def test_beam_errors():
    with pytest.raises(SimulationError, match="positive divisor of n_beams=1440, got 7"):
        LidarConfig().beam_indices(7)
    with pytest.raises(SimulationError, match="increase by at least"):
        make_beam_layout(np.array([0.0, 0.5, 0.4]))
    with pytest.raises(SimulationError, match="span at most 2π"):
        make_beam_layout(np.array([0.0, 7.0]))


@pytest.mark.parametrize("layout, stride", [("circle", 1), ("circle", 8), ("gym", 1)])
def test_straight_corridor_is_analytic(layout, stride):
    cfg = LidarConfig(layout=layout, fov=2 * math.pi if layout == "circle" else 6.28)
    angles = cfg.angles()[::stride]
    walls = [[-100, 1, 100, 1], [-100, -1, 100, -1]]
    scan, _, _ = _scan(walls, (0.0, 0.0, 0.3), angles=angles)
    with np.errstate(divide="ignore"):
        expected = np.minimum(1.0 / np.abs(np.sin(angles + 0.3)), 10.0)
    np.testing.assert_allclose(scan, expected, atol=TOL, rtol=0)


def test_circular_track_matches_ray_circle_intersection():
    k = np.arange(256)
    rings = []
    for r in (3.0, 6.0):
        p = r * np.stack([np.cos(2 * np.pi * k / 256), np.sin(2 * np.pi * k / 256)], 1)
        rings.append(np.hstack([p, np.roll(p, -1, 0)]))
    walls = np.vstack(rings)
    ego = np.array([4.5, 0.0, 1.0])
    angles = LidarConfig().angles()
    scan, _, _ = _scan(walls, ego)
    d = np.stack([np.cos(angles + 1.0), np.sin(angles + 1.0)], 1)
    p = ego[:2]
    b = d @ p  # |p + t d|^2 = r^2  ->  t = -b + sqrt(b^2 - |p|^2 + r^2)
    disc_in = b**2 - p @ p + 9.0
    t_in = np.where(disc_in > 0, -b - np.sqrt(np.maximum(disc_in, 0)), np.inf)
    t_in = np.where(t_in > 0, t_in, np.inf)
    t_out = -b + np.sqrt(b**2 - p @ p + 36.0)
    expected = np.minimum(np.minimum(t_in, t_out), 10.0)
    grazing = np.abs(disc_in) < 0.3  # near-tangent to the inner polygon: chord error grows
    assert (~grazing).sum() > 1300
    np.testing.assert_allclose(scan[~grazing], expected[~grazing], atol=2e-3)
    # and exactly the polygon's answer everywhere
    np.testing.assert_allclose(scan, scan_reference(ego, walls, angles, 10.0), atol=TOL, rtol=0)


def test_other_car_is_seen_ahead_behind_and_beside_but_never_itself():
    angles = LidarConfig().angles()
    ahead, seen_by_other, _ = _scan([], (0.0, 0.0, 0.0), other=(3.0, 0.0, 0.0))
    assert ahead[720] == pytest.approx(3.0 - 0.29, abs=TOL)  # gap to its rear face
    assert seen_by_other[0] == pytest.approx(3.0 - 0.29, abs=TOL)  # the other looks back at us
    assert np.sum(ahead < 10.0) < 100 and ahead[0] == 10.0
    behind, _, _ = _scan([], (0.0, 0.0, 0.0), other=(-3.0, 0.0, 0.0))
    assert behind[0] == pytest.approx(2.71, abs=TOL)
    side, _, _ = _scan([], (0.0, 0.0, 0.0), other=(0.0, 2.0, 0.0))
    assert side[1080] == pytest.approx(2.0 - 0.155, abs=TOL)
    alone, _, _ = _scan([], (0.0, 0.0, 0.0))
    assert np.all(alone == 10.0)
    assert angles[1080] == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("layout", ["circle", "gym"])
def test_segment_straddling_the_backward_seam(layout):
    cfg = LidarConfig(layout=layout, fov=2 * math.pi if layout == "circle" else 6.28)
    angles = cfg.angles()
    scan, _, _ = _scan([[-2.0, 1.0, -2.0, -1.0]], (0.0, 0.0, 0.0), angles=angles)
    span = np.abs(np.angle(np.exp(1j * angles) * -1)) <= math.atan2(1, 2) - 1e-9  # angle from -x
    expected = np.where(span, 2.0 / np.abs(np.cos(angles)), 10.0)
    edge = np.abs(np.abs(np.angle(np.exp(1j * angles) * -1)) - math.atan2(1, 2)) < 1e-9
    np.testing.assert_allclose(scan[~edge], expected[~edge], atol=TOL, rtol=0)
    assert scan[0] == pytest.approx(2.0, abs=TOL) and scan[-1] == pytest.approx(2.0 / abs(math.cos(angles[-1])), abs=TOL)


def test_beams_through_shared_vertices_always_hit():
    """200 wedges, each far from the others, with its apex (a shared vertex) on one beam."""
    rng = np.random.default_rng(3)
    angles = LidarConfig().angles()
    n = 200
    poses = np.zeros((n, 2, 3))
    poses[:, 0] = np.column_stack([100.0 * np.arange(n) + rng.uniform(-5, 5, n), rng.uniform(-5, 5, n),
                                   rng.uniform(-4, 4, n)])
    poses[:, 1] = (0.0, 1e4, 0.0)
    beam, r = rng.integers(0, 1440, n), rng.uniform(0.5, 9.0, n)
    walls = []
    for w in range(n):
        x, y, yaw = poses[w, 0]
        th = yaw + angles[beam[w]]
        v = np.array([x + r[w] * math.cos(th), y + r[w] * math.sin(th)])
        p1 = v + (math.cos(th + 0.7), math.sin(th + 0.7))
        p2 = v + (math.cos(th - 0.7), math.sin(th - 0.7))
        walls += [[*p1, *v], [*v, *p2]]
    corners = np.empty((n, 2, 4, 2))
    car_corners(poses, np.full((n, 2, 2), CAR), corners)
    out = np.empty((n, 2, 1440), np.float32)
    scan_worlds(poses, corners, SegmentGrid.build(np.array(walls)), angles, 10.0, out)
    np.testing.assert_allclose(out[np.arange(n), 0, beam], r, atol=TOL, rtol=0)


def test_collinear_segment_is_seen_at_its_near_end():
    scan, _, _ = _scan([[2.0, 0.0, 5.0, 0.0]], (0.0, 0.0, 0.0))
    assert scan[720] == pytest.approx(2.0, abs=TOL)
    assert np.all(np.delete(scan, 720) == 10.0)
    behind, _, _ = _scan([[-2.0, 0.0, -5.0, 0.0]], (0.0, 0.0, 0.0))
    assert behind[0] == pytest.approx(2.0, abs=TOL)


def _random_scene(rng, m=60):
    a = rng.uniform(-8, 8, (m, 2))
    b = a + rng.normal(0, 1.5, (m, 2))
    return np.hstack([a, b])


@pytest.mark.parametrize("layout, stride", [("circle", 1), ("circle", 8), ("gym", 1), ("gym", 8)])
def test_sweep_equals_brute_force_on_random_scenes(layout, stride):
    rng = np.random.default_rng(11)
    cfg = LidarConfig(n_beams=1440 if layout == "circle" else 1081, fov=2 * math.pi if layout == "circle" else 6.28,
                      layout=layout)
    angles = cfg.angles()[::stride]
    for _ in range(4):
        walls = _random_scene(rng)
        grid = SegmentGrid.build(walls, reach=8.0, cell_size=1.5)
        n = 8
        poses = np.stack([np.column_stack([rng.uniform(-6, 6, (n, 2)), rng.uniform(-4, 4, n)]) for _ in range(2)], 1)
        corners = np.empty((n, 2, 4, 2))
        car_corners(poses, np.full((n, 2, 2), CAR), corners)
        out = np.empty((n, 2, len(angles)), np.float32)
        scan_worlds(poses, corners, grid, angles, 8.0, out)
        for w in range(n):
            for k in range(2):
                segs = np.vstack([walls, np.hstack([corners[w, 1 - k], np.roll(corners[w, 1 - k], -1, 0)])])
                ref = scan_reference(poses[w, k], segs, angles, 8.0)
                np.testing.assert_allclose(out[w, k], ref, atol=TOL, rtol=0)


def test_lookup_table_bins_hold_at_most_one_beam():
    for cfg in (LidarConfig(), LidarConfig(n_beams=1081, fov=4.7, layout="gym")):
        for stride in (1, 8):
            layout = make_beam_layout(cfg.angles()[:: stride if cfg.n_beams % stride == 0 else 1])
            assert np.diff(layout.lut).max() <= 1
            assert layout.q.shape == (len(layout.angles) + 1,) and layout.q[-1] == 8.0


def test_dense_beam_clusters_beyond_the_lookup_table_match_brute_force():
    # beams 2e-7 rad apart: the table is capped, so lookups step over many beams per bin
    cluster = 0.3 + 2e-7 * np.arange(2000)
    angles = np.concatenate([np.linspace(-3.0, -2.0, 50), cluster, np.linspace(1.0, 3.1, 50)])
    assert np.diff(make_beam_layout(angles).lut).max() > 1
    rng = np.random.default_rng(3)
    # walls whose ends fall inside the cluster, seen from the origin
    a = rng.uniform(cluster[0], cluster[-1], (40, 2))
    r = rng.uniform(1.0, 7.0, (40, 2))
    walls = np.column_stack([r[:, 0] * np.cos(a[:, 0]), r[:, 0] * np.sin(a[:, 0]),
                             r[:, 1] * np.cos(a[:, 1]), r[:, 1] * np.sin(a[:, 1])])
    grid = SegmentGrid.build(walls, reach=8.0)
    for k in range(0, 40, 4):
        ego = (0.0, 0.0, 0.0)
        sub = walls[k:k + 4]
        scan, _, _ = _scan(sub, ego, angles=angles, range_max=8.0)
        np.testing.assert_allclose(scan, scan_reference(ego, sub, angles, 8.0), atol=TOL, rtol=0)
    scan, _, _ = _scan(None, (0.0, 0.0, 0.0), angles=angles, range_max=8.0, grid=grid)
    np.testing.assert_allclose(scan, scan_reference((0.0, 0.0, 0.0), walls, angles, 8.0), atol=TOL, rtol=0)


def test_scans_are_deterministic_and_thread_count_free():
    import numba

    rng = np.random.default_rng(5)
    walls = _random_scene(rng, 200)
    grid = SegmentGrid.build(walls)
    n = 64
    poses = rng.uniform(-6, 6, (n, 2, 3))
    corners = np.empty((n, 2, 4, 2))
    car_corners(poses, np.full((n, 2, 2), CAR), corners)
    angles = LidarConfig().angles()
    first, second = (np.empty((n, 2, 1440), np.float32) for _ in range(2))
    scan_worlds(poses, corners, grid, angles, 10.0, first)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        scan_worlds(poses, corners, grid, angles, 10.0, second)
    finally:
        numba.set_num_threads(threads)
    assert np.array_equal(first, second)


def test_one_sided_walls_from_an_occupancy_grid_match_two_sided():
    # corridor |y| < 1 free, everything else occupied; walls given in the "wrong" direction
    res = 0.05
    rows = np.arange(80)
    y = -2.0 + (rows + 0.5) * res
    occupied = np.repeat((np.abs(y) > 1.0)[:, None], 4000, axis=1)
    walls = np.array([[100, 1, -100, 1], [-100, -1, 100, -1.0]])
    grid = SegmentGrid.build(walls, occupancy=(occupied, res, (-100.0, -2.0)))
    assert grid.one_sided.all()
    assert grid.segments[0, 0] == -100 and grid.segments[1, 0] == 100  # turned: occupied on the left
    angles = LidarConfig().angles()
    for yaw in (0.0, 1.0, -2.5):
        one, _, _ = _scan(None, (0.3, 0.2, yaw), grid=grid)
        two, _, _ = _scan(walls, (0.3, 0.2, yaw))
        assert np.array_equal(one, two)
        with np.errstate(divide="ignore"):
            exp = np.minimum(np.where(np.sin(angles + yaw) > 0, 0.8, 1.2) / np.abs(np.sin(angles + yaw)), 10)
        np.testing.assert_allclose(one, exp, atol=TOL, rtol=0)


def test_range_beyond_grid_reach_warns_and_stays_exact():
    walls = [[-100, 1, 100, 1], [-100, -1, 100, -1]]
    grid = SegmentGrid.build(np.array(walls, float), reach=2.0)
    angles = LidarConfig().angles()
    with pytest.warns(UserWarning, match="exceeds the segment grid's reach"):
        scan, _, _ = _scan(None, (0.0, 0.0, 0.0), grid=grid, range_max=20.0)
    with np.errstate(divide="ignore"):
        np.testing.assert_allclose(scan, np.minimum(1 / np.abs(np.sin(angles)), 20.0), atol=TOL, rtol=0)


def test_bad_shapes_raise():
    grid = SegmentGrid.build(np.zeros((0, 4)))
    with pytest.raises(SimulationError, match=re.escape("out (N, 2, 1440)")):
        scan_worlds(np.zeros((1, 2, 3)), np.zeros((1, 2, 4, 2)), grid, LidarConfig().angles(), 10.0,
                    np.zeros((1, 2, 180), np.float32))
    with pytest.raises(SimulationError, match=re.escape("segments must have shape (M, 4)")):
        SegmentGrid.build(np.zeros((3, 3)))


@pytest.mark.paper_tracks
def test_austin_sweep_equals_brute_force_from_free_space():
    root = os.environ["F1TENTH_H2H_TRACKS"]
    from f1tenth_h2h.track.files import read_centerline_csv
    from f1tenth_h2h.track.occupancy import OccupancyMap

    occ = OccupancyMap.from_yaml(Path(root) / "Austin" / "Austin_map.yaml")
    walls = occ.wall_segments()
    grid = SegmentGrid.build(walls, occupancy=(occ.occupied, occ.resolution, occ.origin))
    assert grid.one_sided.mean() > 0.95
    xy, _, _ = read_centerline_csv(Path(root) / "Austin" / "Austin_centerline.csv")
    rng = np.random.default_rng(0)
    angles = LidarConfig().angles()
    for k in rng.integers(0, len(xy), 12):
        ego = (xy[k, 0], xy[k, 1], rng.uniform(-3, 3))
        scan, _, _ = _scan(None, ego, grid=grid)
        near = walls[np.hypot(*(0.5 * (walls[:, :2] + walls[:, 2:]) - xy[k]).T) < 12]
        np.testing.assert_allclose(scan, scan_reference(ego, near, angles, 10.0), atol=TOL, rtol=0)
