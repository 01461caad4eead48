"""Lattice-planner expert: known-answer costs, obstacle avoidance, feasibility, determinism, a lap."""
from __future__ import annotations

import math

import numpy as np
import pytest

from f1tenth_h2h.agents import make_agent
from f1tenth_h2h.agents.checks import synthetic_scan
from f1tenth_h2h.agents.lattice import DEFAULT_OFFSETS, DEFAULT_SPEED_SCALES, LatticePlanner, lattice_cost
from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.occupancy import rasterise_corridor
from f1tenth_h2h.track.reference import ReferenceLine, lap_time, speed_profile

X0 = 40.0  # the car starts mid-way along the stadium's 100 m straight (y = 0, heading +x)
WALLS = np.array([[0.0, 1.1, 100.0, 1.1], [0.0, -1.1, 100.0, -1.1]])
ZERO = list(DEFAULT_OFFSETS).index(0.0)
FULL = len(DEFAULT_SPEED_SCALES) - 1


def _oval(straight: float, radius: float, n_straight: int, n_bend: int) -> ReferenceLine:
    """Two straights along x joined by half circles, with the paper's speed profile."""
    t = np.linspace(0, math.pi, n_bend, endpoint=False)
    pts = np.concatenate([
        np.stack([np.linspace(0, straight, n_straight, endpoint=False), np.zeros(n_straight)], axis=1),
        np.stack([straight + radius * np.sin(t), radius - radius * np.cos(t)], axis=1),
        np.stack([np.linspace(straight, 0, n_straight, endpoint=False), np.full(n_straight, 2 * radius)], axis=1),
        np.stack([-radius * np.sin(t), radius + radius * np.cos(t)], axis=1),
    ])
    curve = ClosedCurve(pts)
    v = speed_profile(curve.curvature, curve.ds)
    return ReferenceLine("center", 0.5, curve, v, lap_time(v, curve.ds))


@pytest.fixture(scope="module")
def stadium() -> ReferenceLine:
    """A 100 m straight and two r = 20 m half circles: profile speed 7.5 m/s everywhere."""
    return _oval(100.0, 20.0, 100, 60)


@pytest.fixture(scope="module")
def stadium_track(stadium):
    """The stadium as a Track whose map has walls 1.1 m either side of the line, as ``WALLS``."""
    from f1tenth_h2h.track.track import Track

    curve = stadium.curve
    half = np.full(len(curve.s), 1.1)
    return Track("stadium", curve, half, half, rasterise_corridor(curve, 1.1, 1.1, resolution=0.05))


def _obs(scan: np.ndarray, speed: float, pose=(X0, 0.0, 0.0)) -> dict:
    return {"scan": np.asarray(scan, np.float32), "pose": np.array(pose, np.float32),
            "speed": np.array([speed], np.float32)}


def _box(x0: float, y: float, length: float = 0.58, half: float = 0.155) -> np.ndarray:
    """The four sides of a car-sized box starting ``x0`` metres along the straight."""
    a, b = (x0, y - half), (x0 + length, y + half)
    return np.array([[a[0], a[1], b[0], a[1]], [b[0], a[1], b[0], b[1]],
                     [b[0], b[1], a[0], b[1]], [a[0], b[1], a[0], a[1]]])


def test_cost_known_values():
    v = np.full(6, 7.5)
    assert lattice_cost(v, np.full(6, 9.0)) == 0.0
    # progress term only: mean(1 - v/7.5) over 3.75 m/s and 7.5 m/s halves
    assert lattice_cost(np.r_[np.full(3, 3.75), np.full(3, 7.5)], np.full(6, 1.0)) == pytest.approx(0.25)
    # clearance term: worst point at 0.25 m → 5·(1 - 0.25/0.5)² = 1.25 (the max, not the mean)
    d = np.array([1.0, 0.4, 0.25, 0.3, 2.0, 0.5])
    assert lattice_cost(v, d) == pytest.approx(1.25)
    assert lattice_cost(np.full(6, 0.0), np.zeros(6)) == pytest.approx(1.0 + 5.0)


def test_empty_straight_keeps_the_line_at_profile_speed(stadium):
    agent = LatticePlanner(reference=stadium)
    steer, speed = agent.act(_obs(synthetic_scan(WALLS, np.array([X0, 0.0, 0.0]), 1440), 7.5))
    plan = agent.last_plan
    assert plan["offset"][0] == 0.0 and plan["speed_scale"][0] == 1.0
    assert abs(steer) < 1e-3 and speed == pytest.approx(7.5, abs=1e-6)
    assert plan["clear_term"][0, ZERO].max() == 0.0  # walls are 1.1 m away from the line
    assert plan["speed_term"][0, ZERO, FULL] == pytest.approx(0.0, abs=1e-9)
    # scale 0.5: brake at 7 m/s² from 7.5 toward 3.75 → 6.8, 6.1, 5.4, 4.7, 4.0, 3.75
    half = list(DEFAULT_SPEED_SCALES).index(0.5)
    v = np.array([6.8, 6.1, 5.4, 4.7, 4.0, 3.75])
    assert plan["speed_term"][0, ZERO, half] == pytest.approx(np.mean(1 - v / 7.5), abs=1e-9)


def test_profile_v_max_raises_the_line_speed_not_the_cost_scale(stadium):
    """``profile_v_max=9``: the stadium's r = 20 m bends allow 14.3 m/s, so the profile is 9 m/s
    everywhere; at 9 m/s the plan keeps 9 m/s, and the cost's speed term is the paper's
    ``1 - v/7.5`` = -0.2 (speed and clearance trade as in the paper)."""
    agent = LatticePlanner(reference=stadium, profile_v_max=9.0)
    assert np.allclose(agent.reference.speed, 9.0) and np.allclose(stadium.speed, 7.5)
    assert agent.reference.curve is stadium.curve
    _, speed = agent.act(_obs(synthetic_scan(WALLS, np.array([X0, 0.0, 0.0]), 1440), 9.0))
    assert speed == pytest.approx(9.0, abs=1e-6)
    assert agent.last_plan["speed_term"][0, ZERO, FULL] == pytest.approx(1 - 9.0 / 7.5, abs=1e-9)
    assert LatticePlanner(reference=stadium).reference is stadium  # the paper's profile: the line as given
    for bad in (0.0, -1.0, float("nan"), 30.0):
        with pytest.raises(AgentError, match="profile_v_max"):
            LatticePlanner(reference=stadium, profile_v_max=bad)
    for bad in (0.0, -2.0, float("inf")):
        with pytest.raises(AgentError, match="profile_brake"):
            LatticePlanner(reference=stadium, profile_brake=bad)


def test_profile_brake_starts_braking_earlier():
    """A 60 m straight into an r = 4 m hairpin: braking from the 9 m/s cap to the bend's speed
    ``v`` at 4 m/s² instead of 7 starts ``(81 - v²)/8`` metres before the bend, not ``(81 - v²)/14``."""
    line = _oval(60.0, 4.0, 300, 40)
    curve = line.curve
    x_at = curve.xy[:, 0]
    on_straight = (curve.xy[:, 1] < 0.01) & (x_at > 30.0) & (x_at < 59.0)  # past the acceleration

    def braking_starts(agent):  # metres before the bend where the speed first falls below the cap
        speed = agent.reference.speed
        return 60.0 - x_at[on_straight & (speed < 9.0 - 1e-6)].min()

    paper_brake = braking_starts(LatticePlanner(reference=line, profile_v_max=9.0))
    gentle = braking_starts(LatticePlanner(reference=line, profile_v_max=9.0, profile_brake=4.0))
    v_bend = float(line.speed.min())  # 6.1 m/s: the sampled bend is a little tighter than r = 4 m
    assert paper_brake == pytest.approx((81 - v_bend ** 2) / 14, abs=0.3)
    assert gentle == pytest.approx((81 - v_bend ** 2) / 8, abs=0.3)


def test_clearance_term_uses_the_nearest_return(stadium):
    # one return straight ahead at 4.75 m; the full-speed centre candidate's last point is at
    # 6 × 0.75 = 4.5 m ahead, 0.25 m from it → 5·(1 − 0.25/0.5)² = 1.25
    scan = np.full(1440, 10.0)
    scan[720] = 4.75
    agent = LatticePlanner(reference=stadium)
    agent.act(_obs(scan, 7.5))
    assert agent.last_plan["clear_term"][0, ZERO, FULL] == pytest.approx(1.25, abs=1e-6)
    assert agent.last_plan["speed_term"][0, ZERO, FULL] == pytest.approx(0.0, abs=1e-9)


def test_static_obstacle_ahead_is_passed(stadium):
    pose = np.array([X0, 0.0, 0.0])
    scan = synthetic_scan(np.vstack([WALLS, _box(X0 + 3.0, 0.0)]), pose, 1440)
    agent = LatticePlanner(reference=stadium)
    steer, _ = agent.act(_obs(scan, 7.0))
    offset = agent.last_plan["offset"][0]
    assert abs(offset) >= 0.45  # clear of the 0.31 m wide box by d_c
    # the 10 m transition at 7 m/s starts gently: ~5 mrad toward the offset on the first step
    assert np.sign(steer) == np.sign(offset) and abs(steer) > 2e-3
    # an obstacle on the left of the line sends the car right
    scan = synthetic_scan(np.vstack([WALLS, _box(X0 + 3.0, 0.3)]), pose, 1440)
    agent.reset()
    steer, _ = agent.act(_obs(scan, 7.0))
    assert agent.last_plan["offset"][0] < 0 and steer < 0


def test_infeasible_candidates_are_dropped(stadium):
    # a 1 m lateral transition: any offset change at 7.5 m/s needs far more than a_lat
    agent = LatticePlanner(reference=stadium, lateral_length=(1.0, 1.0))
    pose = np.array([X0, 0.0, 0.0])
    scan = synthetic_scan(np.vstack([WALLS, _box(X0 + 3.0, 0.0)]), pose, 1440)
    agent.act(_obs(scan, 7.5))
    plan = agent.last_plan
    feasible = plan["feasible"][0]
    assert feasible[ZERO].all() and not np.delete(feasible, ZERO, axis=0).any()
    assert plan["offset"][0] == 0.0 and plan["speed_scale"][0] < 1.0  # brakes instead of swerving
    # a narrow corridor rules out offsets whose edge (0.155 + 0.05 m) would leave it
    narrow = LatticePlanner(reference=stadium, corridor=0.5)
    narrow.act(_obs(synthetic_scan(WALLS, pose, 1440), 0.0))
    wide = np.abs(narrow.offsets) + 0.205 > 0.5
    assert not narrow.last_plan["feasible"][0][wide].any() and narrow.last_plan["feasible"][0][~wide].all()


def test_deterministic_and_batched_equals_single(stadium):
    poses = [np.array([X0 + 0.3 * i, 0.02 * i, 0.01 * i]) for i in range(5)]
    seg = np.vstack([WALLS, _box(X0 + 4.0, 0.1)])
    observations = [_obs(synthetic_scan(seg, p, 1440), 6.0, p) for p in poses]
    runs = []
    for _ in range(2):
        agent = LatticePlanner(reference=stadium)
        runs.append(np.array([agent.act(o) for o in observations]))
    np.testing.assert_array_equal(runs[0], runs[1])
    batched = LatticePlanner(reference=stadium)
    for t, o in enumerate(observations):
        out = batched.act_batch({k: np.stack([v] * 3) for k, v in o.items()})
        np.testing.assert_array_equal(out, np.tile(runs[0][t], (3, 1)))


def test_registered_and_checks_its_arguments(stadium):
    assert isinstance(make_agent("lattice", reference=stadium, track=None), LatticePlanner)
    with pytest.raises(AgentError, match="needs a track"):
        LatticePlanner()
    with pytest.raises(AgentError, match="speed_scales"):
        LatticePlanner(reference=stadium, speed_scales=(0.0, 1.0))
    with pytest.raises(AgentError, match="lateral_length"):
        LatticePlanner(reference=stadium, lateral_length=(3.0, 2.0))


def test_laps_a_procedural_track_alone():
    from f1tenth_h2h.evaluation import timed_trial
    from f1tenth_h2h.sim.simulator import SimConfig

    result = timed_trial("lattice", "procedural:3", max_time=40.0, sim_config=SimConfig(beam_stride=8))
    assert result["completed"] and not result["crashed"]
    assert result["mean_speed"] > 6.0


def test_lookahead_shrinks_only_on_a_curved_plan(stadium):
    """``lookahead_curvature`` shortens Pure Pursuit's lookahead where the plan bends."""
    pose = np.array([X0, 0.0, 0.0])
    straight = synthetic_scan(WALLS, pose, 1440)
    swerve = synthetic_scan(np.vstack([WALLS, _box(X0 + 3.0, 0.0)]), pose, 1440)
    steers = {}
    for c in (0.0, 3.0):
        for name, scan in (("straight", straight), ("swerve", swerve)):
            agent = LatticePlanner(reference=stadium, lookahead_curvature=c)
            steers[c, name] = agent.act(_obs(scan, 7.0))[0]
    # a straight plan has no curvature: the setting changes nothing
    assert steers[0.0, "straight"] == steers[3.0, "straight"]
    # the swerve bends the plan, so the lookahead (and the steer) changes, still toward the offset;
    # at the start of a quintic the target point nearer the car sits even closer to the line
    assert np.sign(steers[3.0, "swerve"]) == np.sign(steers[0.0, "swerve"])
    assert abs(steers[3.0, "swerve"] - steers[0.0, "swerve"]) > 1e-4


def test_side_bias_turns_a_centred_obstacle_into_a_left_pass(stadium):
    """A car dead ahead on the line: the symmetric cost leaves left and right tied; the bias picks left."""
    pose = np.array([X0, 0.0, 0.0])
    scan = synthetic_scan(np.concatenate([WALLS, _box(X0 + 2.0, 0.0)]), pose, 1440)
    sym = LatticePlanner(reference=stadium)
    sym.act(_obs(scan, 2.0))
    total = sym.last_plan["speed_term"][0] + sym.last_plan["clear_term"][0]
    ok = sym.last_plan["feasible"][0]
    left = np.where(ok, total, np.inf)[ZERO + 1:].min()
    right = np.where(ok, total, np.inf)[:ZERO].min()
    assert left == pytest.approx(right, abs=1e-6)  # mirror images of each other
    biased = LatticePlanner(reference=stadium, side_bias=0.05)
    biased.act(_obs(scan, 2.0))
    assert sym.last_plan["offset"][0] < 0.0 < biased.last_plan["offset"][0]  # the tie: loop order vs the bias
    mirrored = LatticePlanner(reference=stadium, side_bias=0.05)
    mirrored.act(_obs(synthetic_scan(np.concatenate([WALLS, _box(X0 + 2.0, 0.3)]), pose, 1440), 2.0))
    assert mirrored.last_plan["offset"][0] < 0.0  # a clear cost difference still wins over the bias


def test_keep_pace_blocks_the_cut_back_while_a_car_is_alongside(stadium):
    """The ego at +0.5 m with a car beside it on the line: the static scan lets it return to the
    line ahead of the car; with keep_pace the car is assumed to keep up, so the return is blocked."""
    pose = np.array([X0, 0.5, 0.0])
    scan = synthetic_scan(np.concatenate([WALLS, _box(X0 - 0.5, 0.0)]), pose, 1440)
    static = LatticePlanner(reference=stadium)
    static.act(_obs(scan, 6.0, pose=pose))
    assert static.last_plan["offset"][0] < 0.5  # moves back toward the line, across the car's lane
    paced = LatticePlanner(reference=stadium, keep_pace=1.0)
    paced.act(_obs(scan, 6.0, pose=pose))
    assert paced.last_plan["offset"][0] >= 0.45
    with pytest.raises(AgentError, match="keep_pace"):
        LatticePlanner(reference=stadium, keep_pace=1.5)
    with pytest.raises(AgentError, match="side_bias"):
        LatticePlanner(reference=stadium, side_bias=-1.0)


def test_replan_gap_restarts_the_plan_from_where_the_car_is(stadium):
    """A car put 0.5 m off its plan (as when a student drove it there): the paper's planner (gap
    0.8 m) continues its plan from the line, so Pure Pursuit must turn back 0.5 m; with a 0.25 m
    gap the new plan starts at the car's measured offset."""
    start, moved = np.array([X0, 0.0, 0.0]), np.array([X0 + 0.15, 0.5, 0.0])
    plan_start = {}
    for gap in (0.8, 0.25):
        agent = LatticePlanner(reference=stadium, replan_gap=gap)
        agent.act(_obs(synthetic_scan(WALLS, start, 1440), 7.5, pose=start))
        assert agent._prev[0, 2] == pytest.approx(0.0, abs=1e-6)
        steer, _ = agent.act(_obs(synthetic_scan(WALLS, moved, 1440), 7.5, pose=moved))
        plan_start[gap] = (float(agent._prev[0, 2]), float(steer))
    assert plan_start[0.8][0] == pytest.approx(0.0, abs=0.02)
    assert plan_start[0.25][0] == pytest.approx(0.5, abs=0.02)
    assert abs(plan_start[0.25][1]) < abs(plan_start[0.8][1])  # a gentler turn back
    with pytest.raises(AgentError, match="replan_gap"):
        LatticePlanner(reference=stadium, replan_gap=0.0)


def test_car_clearance_applies_to_returns_off_the_walls_only(stadium, stadium_track):
    """A return in the free track is another car: with ``car_clearance=1.0`` the full-speed centre
    candidate's last point, 0.25 m from a return 4.75 m ahead, costs 5·(1 − 0.25/1)² instead of
    5·(1 − 0.25/0.5)²; the walls keep ``clearance``."""
    scan = np.full(1440, 10.0)
    scan[720] = 4.75
    paper = LatticePlanner(reference=stadium, track=stadium_track)
    paper.act(_obs(scan, 7.5))
    assert paper.last_plan["clear_term"][0, ZERO, FULL] == pytest.approx(1.25, abs=1e-6)
    wide = LatticePlanner(reference=stadium, track=stadium_track, car_clearance=1.0)
    wide.act(_obs(scan, 7.5))
    assert wide.last_plan["clear_term"][0, ZERO, FULL] == pytest.approx(5 * 0.75 ** 2, abs=1e-6)
    # the ego 0.75 m left of the line: the candidate that stays there runs 0.35 m from the wall,
    # which costs 5·(1 − 0.35/0.5)² = 0.45 with the paper's clearance, car clearance or not
    pose = np.array([X0, 0.75, 0.0])
    walls = synthetic_scan(WALLS, pose, 1440)
    costs = []
    for kwargs in ({}, {"car_clearance": 1.0}, {"clearance": 0.3, "car_clearance": 1.0}):
        agent = LatticePlanner(reference=stadium, track=stadium_track, **kwargs)
        agent.act(_obs(walls, 7.5, pose=pose))
        costs.append(agent.last_plan["clear_term"][0, -1, FULL])
    assert costs[0] == pytest.approx(0.45, abs=5e-3) and costs[1] == costs[0]
    assert costs[2] == 0.0


def test_car_clearance_keeps_more_room_in_a_pass(stadium, stadium_track):
    """The ego 0.6 m left of a car alongside on the line (0.445 m between them): the paper's
    clearance holds that line, a car clearance of 0.6 m (the walls at 0.4) moves out to 0.75 m."""
    pose = np.array([X0, 0.6, 0.0])
    scan = synthetic_scan(np.concatenate([WALLS, _box(X0 - 0.3, 0.0)]), pose, 1440)
    offsets = []
    for kwargs in ({}, {"clearance": 0.4, "car_clearance": 0.6}):
        agent = LatticePlanner(reference=stadium, track=stadium_track, keep_pace=0.7, side_bias=0.05, **kwargs)
        agent.act(_obs(scan, 6.0, pose=pose))
        offsets.append(agent.last_plan["offset"][0])
    assert offsets == [0.6, 0.75]


def test_car_clearance_checks_its_arguments(stadium, stadium_track):
    with pytest.raises(AgentError, match="needs a track"):
        LatticePlanner(reference=stadium, car_clearance=0.6)
    with pytest.raises(AgentError, match="car_clearance"):
        LatticePlanner(reference=stadium, track=stadium_track, car_clearance=-1.0)
    with pytest.raises(AgentError, match="clearance"):
        LatticePlanner(reference=stadium, clearance=0.0)
    with pytest.raises(AgentError, match="wall_tolerance"):
        LatticePlanner(reference=stadium, track=stadium_track, car_clearance=0.6, wall_tolerance=float("nan"))
