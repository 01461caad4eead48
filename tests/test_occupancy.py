"""OccupancyMap: the map_server rule, row order, distance field, walls, corridor rasteriser."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.errors import TrackError, TrackFormatError
from f1tenth_h2h.track.files import MapMeta
from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.occupancy import OccupancyMap, rasterise_corridor

PAPER = os.environ.get("F1TENTH_H2H_TRACKS")


def meta(**kw) -> MapMeta:
    base = dict(image=Path("x.png"), resolution=0.5, origin=(10.0, -2.0, 0.0), negate=False, occupied_thresh=0.45)
    base.update(kw)
    return MapMeta(**base)


def test_from_image_map_server_rule_and_row_order():
    # top image row is the highest y; dark pixels are occupied
    image = np.array([[0, 255, 140], [255, 255, 141]], dtype=np.uint8)
    occ = OccupancyMap.from_image(image, meta(), rule="map_server")
    # (255-140)/255 = 0.451 > 0.45 occupied; (255-141)/255 = 0.447 free
    np.testing.assert_array_equal(occ.occupied, [[False, False, False], [True, False, True]])
    neg = OccupancyMap.from_image(image, meta(negate=True), rule="map_server")
    np.testing.assert_array_equal(neg.occupied, [[True, True, True], [False, True, True]])
    assert occ.extent == (10.0, 11.5, -2.0, -1.0)


def test_from_image_defaults_to_the_gym_rule():
    """The F1TENTH gym: grey <= 128 is a wall, whatever occupied_thresh says; grey 140,
    a wall for map_server at 0.45, is free."""
    image = np.array([[0, 128, 129], [140, 255, 127]], dtype=np.uint8)
    occ = OccupancyMap.from_image(image, meta())
    np.testing.assert_array_equal(occ.occupied, [[False, False, True], [True, True, False]])
    neg = OccupancyMap.from_image(image, meta(negate=True))  # 255 - v <= 128
    np.testing.assert_array_equal(neg.occupied, [[True, True, True], [False, True, True]])
    with pytest.raises(TrackError, match=re.escape("rule must be one of ('gym', 'map_server'), got 'ros'")):
        OccupancyMap.from_image(image, meta(), rule="ros")


def test_is_occupied_cells_outside_and_nan():
    occupied = np.zeros((2, 3), dtype=bool)
    occupied[1, 2] = True  # covers x in [11, 11.5), y in [-1.5, -1)
    occ = OccupancyMap(occupied, 0.5, (10.0, -2.0))
    pts = np.array([
        [11.2, -1.2],  # the occupied cell
        [11.0, -1.5],  # its lower-left corner belongs to it
        [10.99, -1.2],  # just left of it
        [10.1, -1.9],  # free
        [9.9, -1.9],  # left of the image
        [10.1, -1.0],  # top edge of the image is outside
        [np.nan, 0.0],
    ])
    np.testing.assert_array_equal(occ.is_occupied(pts), [True, True, False, False, True, True, True])
    assert occ.is_occupied(pts.reshape(7, 1, 2)).shape == (7, 1)


def test_distance_known_answers():
    occupied = np.zeros((9, 9), dtype=bool)
    occupied[4, 4] = True
    occ = OccupancyMap(occupied, 0.1, (0.0, 0.0))
    d = occ.distance
    assert d.dtype == np.float32 and d.shape == (9, 9)
    assert d[4, 4] == 0
    assert d[4, 6] == pytest.approx(0.2)
    assert d[5, 5] == pytest.approx(0.1 * np.sqrt(2))
    # the frame outside the image is occupied: cell (0, 0) is one cell from it
    assert d[0, 0] == pytest.approx(0.1)
    assert d[2, 4] == pytest.approx(0.2)  # wall cell is 2 up, frame is 3 down
    assert occ.distance_at(np.array([[0.45, 0.65]])) == pytest.approx(0.2)
    assert occ.distance_at(np.array([[-1.0, 0.0]])) == 0.0


def _check_on_pixel_boundary(occ: OccupancyMap, walls: np.ndarray) -> None:
    """Every wall vertex sits on an edge shared by a free and an occupied cell."""
    res = occ.resolution
    v = np.concatenate([walls[:, :2], walls[:, 2:]])
    u = (v - np.asarray(occ.origin)) / res
    frac = u - np.floor(u)
    on_x = np.isclose(frac[:, 0], 0, atol=1e-6) | np.isclose(frac[:, 0], 1, atol=1e-6)
    on_y = np.isclose(frac[:, 1], 0, atol=1e-6) | np.isclose(frac[:, 1], 1, atol=1e-6)
    mid_x, mid_y = np.isclose(frac[:, 0], 0.5, atol=1e-6), np.isclose(frac[:, 1], 0.5, atol=1e-6)
    assert np.all((on_x & mid_y) | (on_y & mid_x))
    # the cells either side of the vertex (across the grid line it lies on) differ
    step = np.where(on_x[:, None], [0.5 * res, 0.0], [0.0, 0.5 * res])
    assert np.all(occ.is_occupied(v - step) != occ.is_occupied(v + step))


def test_wall_segments_of_a_free_rectangle():
    # 6 x 4 free cells inside an occupied frame: marching squares cuts each corner
    occupied = np.ones((6, 8), dtype=bool)
    occupied[1:5, 1:7] = False
    res = 0.1
    occ = OccupancyMap(occupied, res, (2.0, 3.0))
    walls = occ.wall_segments()
    assert walls.dtype == np.float64 and walls.shape == (8, 4)
    length = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]).sum()
    assert length == pytest.approx(2 * 5 * res + 2 * 3 * res + 4 * res / np.sqrt(2))
    _check_on_pixel_boundary(occ, walls)
    # the straight sides are the pixel edges x = 2.1 and x = 2.7
    xs = walls[np.isclose(walls[:, 0], walls[:, 2]), 0]
    np.testing.assert_allclose(np.sort(xs), [2.1, 2.7])


def test_wall_segments_image_border_closes_and_simplifies():
    # an all-free image: the only wall is the frame outside it (one ring), straight
    # sides simplified to single segments
    occ = OccupancyMap(np.zeros((50, 200), dtype=bool), 0.05, (0.0, 0.0))
    walls = occ.wall_segments()
    assert walls.shape == (8, 4)
    _check_on_pixel_boundary(occ, walls)
    assert OccupancyMap(np.ones((3, 3), dtype=bool), 0.1, (0, 0)).wall_segments().shape == (0, 4)


def test_wall_segments_diagonal_edge_is_simplified():
    # a 45-degree staircase of occupied cells: one straight diagonal wall, not 100 steps
    n = 100
    occupied = np.tri(n, n, -1, dtype=bool)  # occupied below the diagonal
    walls = OccupancyMap(occupied, 0.1, (0.0, 0.0)).wall_segments()
    assert len(walls) < 12
    _check_on_pixel_boundary(OccupancyMap(occupied, 0.1, (0.0, 0.0)), walls)


def test_wall_tolerance_trades_count_for_fidelity():
    # a free disc: raw marching squares has many vertices, a coarse tolerance few
    c = np.arange(80) - 39.5
    occupied = np.hypot(*np.meshgrid(c, c)) > 30
    occ = OccupancyMap(occupied, 0.1, (0.0, 0.0))
    raw, default, coarse = (occ.wall_segments(t) for t in (0.0, None, 0.1))
    assert len(raw) > len(default) > len(coarse)
    for walls in (raw, default, coarse):
        _check_on_pixel_boundary(occ, walls)
    with pytest.raises(ValueError, match="tolerance must be >= 0 metres"):
        occ.wall_segments(-1.0)


def test_bad_construction():
    with pytest.raises(TrackFormatError, match=r"non-empty \(H, W\) array, got shape \(3,\)"):
        OccupancyMap(np.zeros(3, dtype=bool), 0.1, (0, 0))
    with pytest.raises(TrackFormatError, match="resolution must be a finite number > 0, got -0.1"):
        OccupancyMap(np.zeros((3, 3), dtype=bool), -0.1, (0, 0))
    with pytest.raises(TrackFormatError, match="origin must be two finite numbers"):
        OccupancyMap(np.zeros((3, 3), dtype=bool), 0.1, (0, 0, 1))


def test_rasterise_corridor_on_a_circle():
    a = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    curve = ClosedCurve(5.0 * np.stack([np.cos(a), np.sin(a)], axis=1))  # counter-clockwise
    occ = rasterise_corridor(curve, 1.0, 0.5, resolution=0.05, margin=1.0)
    h, w = occ.shape
    assert occ.resolution == 0.05
    assert occ.origin[0] == pytest.approx(-5.5 - 1.0, abs=1e-3)
    cx = occ.origin[0] + (np.arange(w) + 0.5) * 0.05
    cy = occ.origin[1] + (np.arange(h) + 0.5) * 0.05
    r = np.hypot(*np.meshgrid(cx, cy))
    # left of a counter-clockwise circle is the inside: free for 4.0 <= r <= 5.5
    expected_free = (r > 4.0) & (r < 5.5)
    clear = (np.abs(r - 4.0) > 2e-3) & (np.abs(r - 5.5) > 2e-3)
    np.testing.assert_array_equal(~occ.occupied[clear], expected_free[clear])
    assert occ.occupied[0].all() and occ.occupied[:, -1].all()  # the margin is wall


def test_rasterise_corridor_rejects_bad_widths():
    a = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    curve = ClosedCurve(5.0 * np.stack([np.cos(a), np.sin(a)], axis=1))
    with pytest.raises(TrackError, match="width_left must be finite and > 0 everywhere"):
        rasterise_corridor(curve, 0.0, 1.0)
    with pytest.raises(TrackError, match=re.escape(f"width_right must be a scalar or shape ({len(curve.s)},)")):
        rasterise_corridor(curve, 1.0, np.ones(3))


@pytest.mark.paper_tracks
def test_austin_walls():
    occ = OccupancyMap.from_yaml(Path(PAPER) / "Austin" / "Austin_map.yaml")
    assert occ.shape == (2000, 2000) and occ.resolution == 0.08089
    walls = occ.wall_segments()
    assert 2000 < len(walls) < 20000
    _check_on_pixel_boundary(occ, walls)


@pytest.mark.paper_tracks
def test_austin_gym_binarisation():
    """Austin is anti-aliased: the gym's rule (grey <= 128) is what the gym's scan
    simulator sees, and it has fewer wall pixels than map_server's grey <= 140."""
    from PIL import Image

    yaml_path = Path(PAPER) / "Austin" / "Austin_map.yaml"
    grey = np.asarray(Image.open(yaml_path.with_name("Austin_map.png")).convert("L"))
    gym = OccupancyMap.from_yaml(yaml_path)
    np.testing.assert_array_equal(gym.occupied, np.flipud(grey <= 128))
    ros = OccupancyMap.from_yaml(yaml_path, rule="map_server")
    assert ros.occupied.sum() > gym.occupied.sum()
    assert not (gym.occupied & ~ros.occupied).any()
    from f1tenth_h2h.track.lookup import load_track

    folder = yaml_path.parent
    np.testing.assert_array_equal(load_track(folder).occupancy.occupied, gym.occupied)
    np.testing.assert_array_equal(load_track(folder, wall_rule="map_server").occupancy.occupied, ros.occupied)
    with pytest.raises(TrackError, match=re.escape("wall_rule must be one of ('gym', 'map_server'), got 'ros'")):
        load_track(folder, wall_rule="ros")
