"""Known-answer tests for ClosedCurve: circle length/curvature, Frenet round trip, lap wrap."""
from __future__ import annotations

import numpy as np
import pytest

from f1tenth_h2h.track.geometry import ClosedCurve

R = 5.0


def circle(radius: float = R, n: int = 80, ccw: bool = True, closing: bool = False) -> np.ndarray:
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=closing)
    if not ccw:
        th = -th
    return np.c_[radius * np.cos(th), radius * np.sin(th)]


@pytest.fixture(scope="module")
def curve() -> ClosedCurve:
    return ClosedCurve(circle())


def test_circle_length_curvature_and_frames(curve):
    assert curve.length == pytest.approx(2 * np.pi * R, rel=1e-6)
    np.testing.assert_allclose(curve.curvature, 1.0 / R, rtol=1e-3)
    np.testing.assert_allclose(np.diff(curve.s), curve.length / len(curve.s), rtol=1e-9)
    assert curve.s[0] == 0.0 and abs(np.diff(curve.s).mean() - 0.1) < 0.005
    np.testing.assert_allclose(np.linalg.norm(curve.xy, axis=1), R, atol=1e-5)
    # counter-clockwise circle: left normal points to the centre, tangent is +90° from radius
    np.testing.assert_allclose(curve.normal, -curve.xy / R, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(curve.tangent, axis=1), 1.0)
    theta = np.arctan2(curve.xy[:, 1], curve.xy[:, 0])
    np.testing.assert_allclose(np.cos(curve.heading - theta - np.pi / 2), 1.0, atol=1e-9)


def test_clockwise_circle_has_negative_curvature():
    c = ClosedCurve(circle(ccw=False))
    np.testing.assert_allclose(c.curvature, -1.0 / R, rtol=1e-3)
    np.testing.assert_allclose(c.normal, c.xy / R, atol=1e-5)  # left of a clockwise lap is outside


def test_closing_point_is_dropped():
    a, b = ClosedCurve(circle()), ClosedCurve(circle(closing=False))
    c = ClosedCurve(np.vstack([circle(), circle()[:1]]))
    assert a.length == b.length == c.length
    assert len(c.input_s) == 80


def test_evaluation_at_arbitrary_s_is_periodic(curve):
    s = np.array([[0.3, 7.7], [-1.0, curve.length + 2.0]])
    p = curve.position(s)
    assert p.shape == (2, 2, 2)
    np.testing.assert_allclose(curve.position(-1.0), curve.position(curve.length - 1.0), atol=1e-12)
    ang = s / R
    np.testing.assert_allclose(p, np.stack([R * np.cos(ang), R * np.sin(ang)], -1), atol=1e-5)
    np.testing.assert_allclose(curve.curvature_at(s), 1 / R, rtol=1e-3)
    np.testing.assert_allclose(curve.normal_at(s), -p / R, atol=1e-5)


def test_frenet_round_trip_and_sign(curve):
    rng = np.random.default_rng(0)
    s = rng.uniform(0, curve.length, (50, 3))
    d = rng.uniform(-2.0, 2.0, (50, 3))
    s2, d2 = curve.project(curve.to_cartesian(s, d))
    assert s2.shape == d2.shape == (50, 3)
    np.testing.assert_allclose(curve.progress(s, s2), 0.0, atol=1e-9)
    np.testing.assert_allclose(d2, d, atol=1e-9)
    # inside a CCW circle is left (d > 0), outside is right (d < 0)
    _, d_in = curve.project(np.array([R - 1.0, 0.0]))
    _, d_out = curve.project(np.array([R + 1.0, 0.0]))
    assert d_in == pytest.approx(1.0, abs=1e-9) and d_out == pytest.approx(-1.0, abs=1e-9)


def test_projection_of_arbitrary_points_matches_geometry(curve):
    rng = np.random.default_rng(1)
    xy = rng.uniform(-8, 8, (200, 2))
    xy = xy[np.linalg.norm(xy, axis=1) > 0.5]
    s, d = curve.project(xy)
    np.testing.assert_allclose(d, R - np.linalg.norm(xy, axis=1), atol=1e-5)
    ang = np.mod(np.arctan2(xy[:, 1], xy[:, 0]), 2 * np.pi)
    np.testing.assert_allclose(curve.progress(ang * R, s), 0.0, atol=2e-4)  # input spline ~1e-6 off the circle


def test_lap_wrap(curve):
    eps = 0.01
    before = np.array([R * np.cos(-eps / R), R * np.sin(-eps / R)])
    after = np.array([R * np.cos(eps / R), R * np.sin(eps / R)])
    s_b, _ = curve.project(before)
    s_a, _ = curve.project(after)
    assert s_b == pytest.approx(curve.length - eps, abs=1e-6)
    assert s_a == pytest.approx(eps, abs=1e-6)
    assert curve.progress(s_b, s_a) == pytest.approx(2 * eps, abs=1e-6)
    assert curve.progress(s_a, s_b) == pytest.approx(-2 * eps, abs=1e-6)
    assert 0.0 <= curve.wrap(-1e-18) < curve.length
    assert curve.progress(0.0, curve.length / 2) == pytest.approx(curve.length / 2)


def test_windowed_projection_across_the_seam(curve):
    s_true = np.array([curve.length - 0.3, 0.2, 0.05])
    xy = curve.to_cartesian(s_true, np.array([0.4, -0.2, 0.0]))
    hint = np.array([0.4, curve.length - 0.5, curve.length - 0.1])  # hints on the other side
    s, d = curve.project(xy, s_hint=hint, window=1.0)
    np.testing.assert_allclose(curve.progress(s_true, s), 0.0, atol=1e-9)
    np.testing.assert_allclose(d, [0.4, -0.2, 0.0], atol=1e-9)


def test_window_restricts_the_search():
    # a long thin loop: two straights 1 m apart; the global projection of a point near the
    # lower straight is the lower one, a hint on the upper one keeps it there
    x = np.linspace(0, 20, 60)
    pts = np.vstack([np.c_[x, np.zeros_like(x)], np.c_[x[::-1], np.ones_like(x)]])
    c = ClosedCurve(pts)
    p = np.array([10.0, 0.2])
    s_g, d_g = c.project(p)
    s_upper, _ = c.project(np.array([10.0, 1.0]))
    s_w, d_w = c.project(p, s_hint=s_upper, window=1.5)
    assert d_g == pytest.approx(0.2, abs=1e-3)
    assert abs(c.progress(s_w, s_upper)) < 1.6 and d_w == pytest.approx(0.8, abs=1e-3)  # left of a leftward straight is -y


def test_offset(curve):
    np.testing.assert_allclose(np.linalg.norm(curve.offset(0.5), axis=1), R - 0.5, atol=1e-5)
    d = np.linspace(-1, 1, len(curve.s))
    np.testing.assert_allclose(np.linalg.norm(curve.offset(d), axis=1), R - d, atol=1e-5)
    with pytest.raises(ValueError, match="offset d must be a scalar or shape"):
        curve.offset(np.zeros(3))


@pytest.mark.parametrize(
    ("points", "message"),
    [
        (np.zeros((5, 3)), "shape (K, 2)"),
        (np.array([[0, 0], [1, 0], [np.nan, 1], [0, 1]]), "NaN or inf at rows [2]"),
        (np.array([[0, 0], [1, 0], [0, 0]]), "at least 3 distinct points"),
        ("abc", "numeric"),
    ],
)
def test_bad_points_raise(points, message):
    with pytest.raises(ValueError, match=re_escape(message)):
        ClosedCurve(points)


def test_bad_inputs_raise(curve):
    with pytest.raises(ValueError, match="spacing must be a positive"):
        ClosedCurve(circle(), spacing=0.0)
    with pytest.raises(ValueError, match=re_escape("xy must have shape (..., 2)")):
        curve.project(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="NaN"):
        curve.project(np.array([np.nan, 0.0]))
    s, d = curve.project(np.zeros((0, 2)))
    assert s.shape == d.shape == (0,)


def re_escape(text: str) -> str:
    import re

    return re.escape(text)
