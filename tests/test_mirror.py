"""Mirror images of demonstrations: a reflected scene gives the reflected scan, and BC trains on it."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from f1tenth_h2h.errors import TrainingError
from f1tenth_h2h.sim.collisions import car_corners
from f1tenth_h2h.sim.lidar import LidarConfig, scan_worlds
from f1tenth_h2h.sim.segment_grid import SegmentGrid
from f1tenth_h2h.training.mirror import check_mirrorable, mirror_beam_order, mirror_inputs, mirror_targets

CAR = (0.58, 0.31)


def _scan(segments: np.ndarray, ego, other) -> np.ndarray:
    grid = SegmentGrid.build(np.asarray(segments, float).reshape(-1, 4))
    poses = np.array([[ego, other]], dtype=float)
    corners = np.empty((1, 2, 4, 2))
    car_corners(poses, np.full((1, 2, 2), CAR), corners)
    out = np.empty((1, 2, 1440), np.float32)
    scan_worlds(poses, corners, grid, LidarConfig().angles(), 10.0, out)
    return out[0, 0]


def test_the_mirrored_scan_is_the_scan_of_the_mirrored_scene():
    """Reflect walls and cars about the ego's heading (y -> -y, yaw -> -yaw): the 180 policy
    beams it sees are the original ones in `mirror_beam_order`."""
    rng = np.random.default_rng(0)
    segments = rng.uniform(-6, 6, size=(12, 4))
    other = (1.5, 0.8, 0.3)
    scan = _scan(segments, (0.0, 0.0, 0.0), other)[::8]
    mirrored_segments = segments * np.array([1, -1, 1, -1])
    mirrored = _scan(mirrored_segments, (0.0, 0.0, 0.0), (other[0], -other[1], -other[2]))[::8]
    assert np.sum(scan < 10.0) > 60  # the scene is in view
    np.testing.assert_allclose(mirrored, scan[mirror_beam_order(180)], atol=1e-4)
    assert list(mirror_beam_order(4)) == [0, 3, 2, 1]  # behind stays behind, left and right swap
    with pytest.raises(TrainingError, match="beams"):
        mirror_beam_order(0)


def test_mirror_inputs_and_targets_touch_only_the_flagged_sequences():
    torch.manual_seed(0)
    x, y = torch.randn(3, 5, 9), torch.randn(3, 5, 3)  # 8 beams + speed; steer, speed, side
    order = torch.from_numpy(mirror_beam_order(8))
    flip = torch.tensor([True, False, True])
    xm, ym = mirror_inputs(x, flip, order), mirror_targets(y, flip)
    assert torch.equal(xm[1], x[1]) and torch.equal(ym[1], y[1])
    assert torch.equal(xm[0, :, :8], x[0, :, order]) and torch.equal(xm[:, :, 8], x[:, :, 8])  # speed kept
    assert torch.equal(ym[2, :, 0], -y[2, :, 0]) and torch.equal(ym[2, :, 1], y[2, :, 1])
    assert torch.equal(ym[2, :, 2], -y[2, :, 2])
    assert torch.equal(mirror_inputs(xm, flip, order), x) and torch.equal(mirror_targets(ym, flip), y)  # twice = once
    assert mirror_inputs(x, torch.zeros(3, dtype=torch.bool), order) is x


def test_only_full_circle_scans_can_be_mirrored():
    lidar = {"n_beams": 1440, "fov": 2 * math.pi, "layout": "circle"}
    check_mirrorable({"lidar": lidar, "beam_stride": 8})
    with pytest.raises(TrainingError, match="full-circle"):
        check_mirrorable({"lidar": {**lidar, "layout": "gym", "fov": 4.7}, "beam_stride": 6})
    with pytest.raises(TrainingError, match="stride"):
        check_mirrorable({"lidar": lidar, "beam_stride": 7})


def test_bc_with_every_sequence_mirrored_trains_on_the_mirrored_data():
    """The loss of an epoch with ``mirror=1`` is the plain loss on mirrored copies of the data."""
    from f1tenth_h2h.policies.network import End2RaceNet
    from f1tenth_h2h.training.bc import BCConfig, _Mirror, _run_epoch

    torch.manual_seed(0)
    net = End2RaceNet().eval()
    x = torch.rand(4, 6, 181) * 5
    y = torch.randn(4, 6, 2) * 0.1
    m = torch.ones(4, 6)
    rows = np.arange(4)
    all_flipped = torch.ones(4, dtype=torch.bool)
    order = torch.from_numpy(mirror_beam_order(180))
    plain = _run_epoch(net, (mirror_inputs(x, all_flipped, order), mirror_targets(y, all_flipped), m), rows, 4,
                       torch.device("cpu"), 0.05)
    mirrored = _run_epoch(net, (x, y, m), rows, 4, torch.device("cpu"), 0.05,
                          mirror=_Mirror(1.0, 0, 1, order))
    unmirrored = _run_epoch(net, (x, y, m), rows, 4, torch.device("cpu"), 0.05)
    assert mirrored["loss"] == pytest.approx(plain["loss"], rel=1e-6)
    assert mirrored["loss"] != pytest.approx(unmirrored["loss"], rel=1e-3)
    for bad in (-0.1, 1.5, True, "half"):
        with pytest.raises(TrainingError, match="mirror"):
            BCConfig(mirror=bad)


def test_with_a_mirror_distance_no_sequence_near_the_other_car_is_mirrored():
    from f1tenth_h2h.training.bc import _Mirror

    near_steps = np.zeros((3, 10), bool)
    near_steps[1, 6] = True  # episode 1 has the other car near at step 6
    near = np.concatenate([np.zeros((3, 1), np.int64), np.cumsum(near_steps, axis=1)], axis=1)
    order = torch.from_numpy(mirror_beam_order(8))
    rows = np.array([0, 1, 1, 2])
    flips = _Mirror(1.0, 0, 1, order, near).draw(rows, np.array([0, 0, 5, -5]), np.array([10, 5, 12, 3]))
    assert flips.tolist() == [True, True, False, True]  # only the sequence over step 6 (5 to 12) stays as recorded
    assert _Mirror(1.0, 0, 1, order, near).draw(rows, 0, 10).tolist() == [True, False, False, True]
    assert _Mirror(0.0, 0, 1, order).draw(rows, 0, 10).tolist() == [False] * 4
