"""Known-answer tests for speed profiles and reference lines."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.errors import TrackError
from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.reference import (
    A_ACCEL,
    A_BRAKE,
    CORRIDOR,
    MU,
    lap_time,
    make_reference_lines,
    speed_profile,
)
from f1tenth_h2h.track.track import Track

MU_G = MU * 9.81


def make_track(points: np.ndarray, width: float = 2.2, name: str = "test") -> Track:
    c = ClosedCurve(points)
    w = np.full(len(c.s), width / 2)
    return Track(name=name, centerline=c, width_left=w, width_right=w.copy(), occupancy=None)


def circle_points(radius: float, n: int = 200) -> np.ndarray:
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[radius * np.cos(th), radius * np.sin(th)]


def stadium_points(straight: float, radius: float, step: float = 0.05) -> np.ndarray:
    """Counter-clockwise stadium: two straights joined by semicircles."""
    n_s = int(straight / step)
    n_a = max(int(np.pi * radius / step), 8)
    x = np.linspace(0, straight, n_s, endpoint=False)
    a = np.linspace(-np.pi / 2, np.pi / 2, n_a, endpoint=False)
    return np.vstack([
        np.c_[x, np.full(n_s, -radius)],
        np.c_[straight + radius * np.cos(a), radius * np.sin(a)],
        np.c_[straight - x, np.full(n_s, radius)],
        np.c_[-radius * np.cos(a), -radius * np.sin(a)],
    ])


@pytest.mark.parametrize("radius", [2.0, 4.0, 10.0])
def test_speed_on_a_circle_is_the_lateral_limit(radius):
    v = speed_profile(np.full(300, 1.0 / radius), 0.1, v_max=7.5)
    np.testing.assert_allclose(v, min(7.5, np.sqrt(MU_G * radius)), rtol=1e-12)
    v_cw = speed_profile(np.full(300, -1.0 / radius), 0.1, v_max=7.5)  # sign does not matter
    np.testing.assert_allclose(v_cw, v)


def test_ramps_on_straight_with_one_corner_obey_constant_acceleration():
    ds, radius = 0.1, 2.0
    kappa = np.zeros(2000)
    kappa[500:560] = 1.0 / radius
    v = speed_profile(kappa, ds, v_max=7.5)
    v_corner = np.sqrt(MU_G * radius)
    np.testing.assert_allclose(v[500:560], v_corner, rtol=1e-12)
    assert v.max() == pytest.approx(7.5)
    dv2 = np.diff(v**2)
    straight = (kappa[:-1] == 0) & (kappa[1:] == 0)
    up = straight & (dv2 > 1e-9)
    down = straight & (dv2 < -1e-9)
    np.testing.assert_allclose(dv2[up][:-1], 2 * A_ACCEL * ds, rtol=1e-9)  # last: partial step to v_max
    np.testing.assert_allclose(dv2[down][1:], -2 * A_BRAKE * ds, rtol=1e-9)
    # ramp lengths: (v_max² − v_c²) / (2 a) metres
    assert up.sum() * ds == pytest.approx((7.5**2 - v_corner**2) / (2 * A_ACCEL), abs=2 * ds)
    assert down.sum() * ds == pytest.approx((7.5**2 - v_corner**2) / (2 * A_BRAKE), abs=2 * ds)
    # closed loop: the braking zone for a corner just after index 0 wraps to the end
    kappa2 = np.roll(kappa, -495)
    np.testing.assert_allclose(speed_profile(kappa2, ds), np.roll(v, -495), rtol=1e-12)


def test_open_profile_leaves_ends_free():
    kappa = np.zeros(100)
    kappa[-5:] = 1.0
    v = speed_profile(kappa, 0.1, closed=False)
    assert v[0] == 7.5 and v[-1] == pytest.approx(np.sqrt(MU_G))


def test_lap_time_of_constant_speed():
    assert lap_time(np.full(100, 5.0), 0.2) == pytest.approx(100 * 0.2 / 5.0)


def test_speed_profile_rejects_bad_input():
    with pytest.raises(ValueError, match="ds must be a positive"):
        speed_profile(np.zeros(10), 0.0)
    with pytest.raises(ValueError, match="curvature contains NaN"):
        speed_profile(np.array([0.0, np.nan, 0.0]), 0.1)
    with pytest.raises(ValueError, match="1-D array"):
        speed_profile(np.zeros((3, 3)), 0.1)


@pytest.fixture(scope="module")
def circle_lines():
    return make_reference_lines(make_track(circle_points(10.0)))


def test_circular_track_gives_concentric_circles(circle_lines):
    # counter-clockwise: left is inside; d = w_left − f·w = 1.1 − f·2.2
    expected = {"left": 10.0 - 0.33, "center": 10.0, "right": 10.0 + 0.33}
    assert list(circle_lines) == ["left", "center", "right"]
    for name, line in circle_lines.items():
        r = np.linalg.norm(line.curve.xy, axis=1)
        np.testing.assert_allclose(r, expected[name], atol=5e-4)
        np.testing.assert_allclose(line.curve.curvature, 1 / expected[name], rtol=2e-3)
        assert line.curve.length == pytest.approx(2 * np.pi * expected[name], rel=1e-4)
        np.testing.assert_allclose(line.speed, 7.5)  # sqrt(mu g r) > 7.5 for r > 5.5 m
        assert line.lap_time == pytest.approx(line.curve.length / 7.5, rel=1e-9)
        assert line.speed_at(np.array([-1.0, 3.0])).shape == (2,)


def test_smoothing_removes_kinks_within_the_corridor():
    # a polygonal centerline (kinked corners), like the paper tracks' CSVs
    sq = np.array([[0, 0], [20, 0], [24, 4], [24, 14], [20, 18], [0, 18], [-4, 14], [-4, 4]], float)
    pts = np.vstack([np.linspace(a, b, 25, endpoint=False) for a, b in zip(sq, np.roll(sq, -1, 0))])
    track = make_track(pts)
    c = track.centerline
    lines = make_reference_lines(track)
    for name, line in lines.items():
        f = line.fraction
        nominal = ClosedCurve(c.offset(1.1 - f * 2.2))
        k, k_nom = line.curve.curvature, nominal.curvature
        assert np.abs(k).max() < 0.8 * np.abs(k_nom).max()  # corner peaks lowered
        assert np.abs(np.diff(k)).max() < 0.5 * np.abs(np.diff(k_nom)).max()  # no spikes
        _, d = c.project(line.curve.xy)
        assert np.abs(d - (1.1 - f * 2.2)).max() <= CORRIDOR + 5e-3  # + spline between samples
        assert np.all(np.abs(np.diff(line.curve.s) - line.curve.ds) < 1e-9)


def test_offset_larger_than_corner_radius_makes_no_loop():
    from shapely.geometry import LinearRing

    track = make_track(stadium_points(8.0, 0.3))  # inside line (d = 0.33) beyond the 0.3 m radius
    lines = make_reference_lines(track)
    for line in lines.values():
        assert LinearRing(line.curve.xy).is_simple
        assert np.isfinite(line.curve.curvature).all() and np.isfinite(line.lap_time)
    s, d = track.centerline.project(lines["left"].curve.xy)
    assert np.all(d > 0) and np.all(d < 0.33 + CORRIDOR + 1e-3)  # on the left, clamped in the bends


def test_width_shape_mismatch_raises():
    t = make_track(circle_points(5.0))
    t.width_left = t.width_left[:-1]
    with pytest.raises(TrackError, match="must match centerline.s"):
        make_reference_lines(t)


def load_paper_track(name: str) -> Track:
    root = os.environ["F1TENTH_H2H_TRACKS"]  # callers are marked paper_tracks
    a = np.loadtxt(Path(root) / name / f"{name}_centerline.csv", delimiter=",")
    c = ClosedCurve(a[:, :2])
    keep = len(c.input_s)  # a repeated closing row would have been dropped
    wr = np.interp(c.s, c.input_s, a[:keep, 2], period=c.length)
    wl = np.interp(c.s, c.input_s, a[:keep, 3], period=c.length)
    return Track(name=name, centerline=c, width_left=wl, width_right=wr, occupancy=None)


@pytest.mark.paper_tracks
def test_austin_line_spacing():
    lines = make_reference_lines(load_paper_track("Austin"))
    for a, b in (("left", "center"), ("center", "right")):
        _, d = lines[a].curve.project(lines[b].curve.xy)
        assert np.abs(d).mean() == pytest.approx(0.33, abs=0.01)
        assert np.all(d < 0)  # each line lies to the right of the one before
    for line in lines.values():
        assert 55.0 < line.lap_time < 70.0
