"""Pass geometry on hand-made trajectories along a track's centre line: known separations and closing speeds."""
from __future__ import annotations

import numpy as np
import pytest

from f1tenth_h2h.envs.outcomes import CAR_LENGTH
from f1tenth_h2h.evaluation.passes import pass_geometry, summarise_passes
from f1tenth_h2h.track.lookup import load_track

DT = 0.025


@pytest.fixture(scope="module")
def track():
    return load_track("procedural:3")


def _traj(track, s, d):
    return track.centerline.to_cartesian(np.asarray(s, float), np.asarray(d, float))


def test_a_pass_with_room_reports_its_separation_and_no_closing(track):
    t = np.arange(200) * DT
    s_opp = 20.0 + 3.0 * t
    s_ego = 20.0 - 2.0 + 4.0 * t  # 2 m behind, 1 m/s faster: level from t = 1 + ... s
    d_ego = np.where(t < 1.0, 0.6 * t, 0.6)  # out to 0.6 m before it is level
    g = pass_geometry(track, _traj(track, s_ego, d_ego), _traj(track, s_opp, 0.0), DT)
    assert g["level"]
    assert g["entry_separation"] == pytest.approx(0.6, abs=0.01)
    assert g["min_separation"] == pytest.approx(0.6, abs=0.01)
    assert np.isnan(g["ego_closing"]) and np.isnan(g["opponent_closing"])  # no collision


def test_a_sideswipe_names_the_car_that_moved(track):
    t = np.arange(100) * DT
    s_opp = 30.0 + 3.0 * t
    s_ego = s_opp - CAR_LENGTH / 2  # level all along
    d_ego = np.where(t < t[-1] - 0.5, -0.6, -0.6 + 1.2 * (t - (t[-1] - 0.5)))  # then 1.2 m/s to the left
    g = pass_geometry(track, _traj(track, s_ego, d_ego), _traj(track, s_opp, 0.1), DT, collided=True)
    assert g["entry_separation"] == pytest.approx(0.7, abs=0.01)
    assert g["min_separation"] == pytest.approx(0.7 - 1.2 * 0.5, abs=0.02)
    assert g["ego_closing"] == pytest.approx(1.2, rel=0.05)  # toward the opponent, on its left
    assert g["opponent_closing"] == pytest.approx(0.0, abs=0.02)
    assert g["gap"] == pytest.approx(-CAR_LENGTH / 2, abs=0.02)  # still behind by half a car
    # the mirror image: the opponent drifts right onto a still ego
    g = pass_geometry(track, _traj(track, s_ego, -0.3), _traj(track, s_opp, 0.3 - 0.8 * np.maximum(0, t - 2.0)),
                      DT, collided=True)
    assert g["opponent_closing"] == pytest.approx(0.8, rel=0.05) and g["ego_closing"] == pytest.approx(0.0, abs=0.02)


def test_cars_never_level_and_bad_input(track):
    t = np.arange(50) * DT
    g = pass_geometry(track, _traj(track, 10.0 + t, 0.0), _traj(track, 20.0 + t, 0.0), DT, collided=True)
    assert not g["level"] and np.isnan(g["entry_separation"]) and np.isnan(g["ego_closing"])
    summary = summarise_passes([{**g, "outcome": "collision"}, {**g, "level": True, "entry_separation": 0.5,
                                                                 "outcome": "overtake"}])
    assert summary["episodes"] == 2 and summary["level"] == 1 and summary["alongside_collisions"] == 0
    assert summary["entry_separation"] == 0.5 and np.isnan(summary["ego_closing"]) and summary["ego_ahead"] == 0
    with pytest.raises(ValueError, match="trajectories"):
        pass_geometry(track, np.zeros((5, 2)), np.zeros((4, 2)), DT)
    with pytest.raises(ValueError, match="dt"):
        pass_geometry(track, np.zeros((5, 2)), np.zeros((5, 2)), 0.0)
