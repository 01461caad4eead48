"""The assembled simulator: stages together, determinism, views, resets, bad input."""
from __future__ import annotations

import re

import numpy as np
import pytest

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.sim.lidar import LidarConfig
from f1tenth_h2h.sim.simulator import (
    CAR, DIVERGED, NO_COLLISION, SLIP_LIMIT, SPEED_MARGIN, WALL, YAW_RATE_LIMIT, SimConfig, Simulator,
)

# A straight corridor 2.2 m wide along +x: walls at y = ±1.1, map free in between.
RES = 0.05
ORIGIN = (-10.0, -5.0)


def corridor():
    h, w = int(10 / RES), int(60 / RES)
    occ = np.ones((h, w), dtype=bool)
    y = ORIGIN[1] + (np.arange(h) + 0.5) * RES
    occ[np.abs(y) < 1.1] = False
    walls = np.array([[-10.0, 1.1, 50.0, 1.1], [-10.0, -1.1, 50.0, -1.1]])
    return walls, occ


def make(n=3, **cfg):
    walls, occ = corridor()
    return Simulator(walls, occ, RES, ORIGIN, n, config=SimConfig(**cfg), seed=7)


def poses(n, gap=3.0):
    p = np.zeros((n, 2, 3))
    p[:, 1, 0] = gap
    p[:, :, 1] = np.linspace(-0.3, 0.3, n)[:, None]
    return p


def test_scan_sees_walls_and_the_other_car():
    sim = make(1)
    res = sim.reset(poses(1))
    ego = res.scans[0, 0]
    # beam 720 looks forward: the opponent's rear face is 3 - 0.29 m ahead
    assert ego[720] == pytest.approx(3.0 - 0.29, abs=1e-5)
    # beam 1080 looks left (+90°): wall at y = 1.1, car at y = -0.3
    assert ego[1080] == pytest.approx(1.4, abs=1e-5)
    # the opponent sees the ego behind it (beam 0 looks backward)
    assert res.scans[0, 1, 0] == pytest.approx(3.0 - 0.29, abs=1e-5)


def test_beam_view_is_every_eighth_beam():
    full = make(2).reset(poses(2)).scans.copy()
    view = make(2, beam_stride=8).reset(poses(2)).scans
    assert view.shape == (2, 2, 180)
    np.testing.assert_array_equal(view, full[..., ::8])


def test_determinism_with_noise_and_dropout():
    lid = LidarConfig(noise_std=0.02, dropout=0.05)
    runs = []
    for _ in range(2):
        sim = make(3, lidar=lid)
        sim.reset(poses(3), seed=11)
        a = np.zeros((3, 2, 2))
        a[..., 1] = 2.0
        a[:, 0, 0] = 0.05
        states, scans = [], []
        for _ in range(30):
            r = sim.step(a)
            states.append(r.state.copy())
            scans.append(r.scans.copy())
        runs.append((np.array(states), np.array(scans)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    scans = runs[0][1]
    assert (scans == 10.0).mean() > 0.03  # dropout returns max range
    # noise differs between worlds (each has its own generator)
    assert not np.array_equal(scans[:, 0, 0] - scans[:, 0, 0].mean(), scans[:, 1, 0] - scans[:, 1, 0].mean())


def test_collisions_per_car_with_kind():
    sim = make(2)
    p = poses(2, gap=0.5)  # world 0: cars overlap (0.5 m apart < 0.58 m)
    p[1, 1] = [5.0, 1.0, 0.0]  # world 1: opponent pokes through the left wall (1.0 + 0.155 > 1.1)
    res = sim.reset(p)
    assert res.collision[0].tolist() == [CAR, CAR]
    assert res.collision[1].tolist() == [NO_COLLISION, WALL]


def test_reset_only_some_worlds():
    sim = make(3)
    sim.reset(poses(3))
    a = np.zeros((3, 2, 2))
    a[..., 1] = 3.0
    for _ in range(10):
        sim.step(a)
    before = sim.state.copy()
    sim.reset(poses(3)[[1]], worlds=[1])
    np.testing.assert_array_equal(sim.state[[0, 2]], before[[0, 2]])
    assert sim.state[1, 0, 3] == 0.0 and sim.time[1] == 0.0 and sim.time[0] > 0


def test_diverged_state_is_recovered_and_reported():
    sim = make(1)
    sim.reset(poses(1))
    sim.state[0, 0, 5] = np.inf  # as if the tyre model had blown up
    res = sim.step(np.zeros((1, 2, 2)))
    assert np.isfinite(res.state).all()
    assert res.collision[0, 0] == DIVERGED


@pytest.mark.parametrize(
    "actions, message",
    [
        (np.zeros((3, 2)), "actions must be an array of shape (2, 2, 2)"),
        (np.array([[[0.0, np.nan], [0.0, 0.0]]] * 2), "non-finite action: world 0, car 0, speed = nan"),
    ],
)
def test_bad_actions(actions, message):
    import re

    sim = make(2)
    sim.reset(poses(2))
    with pytest.raises(SimulationError, match=re.escape(message)):
        sim.step(actions)


def test_bad_config():
    with pytest.raises(SimulationError, match="whole multiple"):
        SimConfig(control_dt=0.025, physics_dt=0.01)
    with pytest.raises(SimulationError, match="beam_stride must divide"):
        SimConfig(beam_stride=7)
    with pytest.raises(SimulationError, match="poses must be finite"):
        make(2).reset(np.zeros((3, 2, 3)))


def test_gym_rates_run():
    sim = make(1, control_dt=0.01, physics_dt=0.01)
    sim.reset(poses(1))
    a = np.zeros((1, 2, 2))
    a[..., 1] = 1.0
    for _ in range(100):
        r = sim.step(a)
    # 1 s at a = a_max would be 9.5 m/s; the target caps the speed at 1 m/s
    assert r.state[0, 0, 3] == pytest.approx(1.0, abs=0.02)
    assert sim.time[0] == pytest.approx(1.0)


# --------------------------------------------------------------------------- steering delay
@pytest.mark.parametrize("physics_dt", [0.005, 0.0025, 0.025])
def test_steer_delay_is_in_seconds(physics_dt):
    """The gym's 20 ms whatever the physics step: a step command of 0.3 rad at rest
    leaves δ at 0 for 0.02 s, then δ moves at sv_max = 3.2 rad/s, so after one
    0.025 s control step δ = 3.2 · 0.005 = 0.016 (before: 2 physics steps, 0.048 at
    0.005 s). A physics step that does not divide 0.02 s is refused."""
    if physics_dt == 0.025:
        with pytest.raises(SimulationError, match=re.escape(
                "steer_delay (0.02 s) must be a whole multiple of physics_dt (0.025 s), got 0.8 physics steps")):
            SimConfig(physics_dt=physics_dt)
        return
    cfg = SimConfig(physics_dt=physics_dt)
    assert cfg.steer_delay_steps == round(0.02 / physics_dt)
    sim = make(1, physics_dt=physics_dt)
    sim.reset(poses(1))
    a = np.zeros((1, 2, 2))
    a[0, 0, 0] = 0.3
    res = sim.step(a)
    assert res.state[0, 0, 2] == pytest.approx(3.2 * 0.005, abs=1e-9)


def test_steer_delay_gym_rates_and_bad_values():
    assert SimConfig(control_dt=0.01, physics_dt=0.01).steer_delay_steps == 2  # the gym's buffer
    assert SimConfig(steer_delay=0.0).steer_delay_steps == 0
    with pytest.raises(SimulationError, match=re.escape(
            "steer_delay must be a number of seconds in [0, 1.0] (the gym's is 0.02), got 2")):
        SimConfig(steer_delay=2)  # a count of steps, not seconds
    with pytest.raises(SimulationError, match="whole multiple of physics_dt"):
        SimConfig(steer_delay=0.013)


# --------------------------------------------------------------------------- divergence
def open_field(n, **cfg):
    """A wall-free 200 m square: nothing but the dynamics can end a run."""
    return Simulator(np.zeros((0, 4)), np.zeros((400, 400), bool), 0.5, (-100.0, -100.0), n,
                     config=SimConfig(collisions=False, beam_stride=8, threads=1, **cfg), seed=3)


def _sound(state):
    return (np.isfinite(state).all()
            and np.abs(state[..., 5]).max() <= YAW_RATE_LIMIT
            and np.abs(state[..., 6]).max() <= SLIP_LIMIT
            and np.abs(state[..., 3]).max() <= 20.0 + SPEED_MARGIN)


def test_reversing_with_steer_diverges_at_once():
    """Reversing turns the linear-tyre slip dynamics unstable (yaw rate 3e198 before);
    the first step past the bounds is reported as diverged and the car is stopped."""
    sim = open_field(1)  # a raw simulator reverses down to the gym's -5 m/s
    assert sim.config.speed_limits == (-5.0, 17.9)
    sim.reset(np.zeros((1, 2, 3)))
    a = np.zeros((1, 2, 2))
    a[0, :, 1] = -5.0
    a[0, 0, 0] = 0.3
    codes = []
    for _ in range(100):
        res = sim.step(a)
        assert _sound(res.state) and np.isfinite(res.scans).all() and np.isfinite(res.lat_acc).all()
        codes.append(res.collision[0].copy())
    codes = np.array(codes)
    first = np.flatnonzero(codes[:, 0] == DIVERGED)
    assert first.size and first[0] < 10
    assert (codes[:, 1] == NO_COLLISION).all()  # reversing straight is sound


@pytest.mark.parametrize("limited", [False, True])
def test_random_actions_never_give_absurd_states(limited):
    """Random commands, each held 0.2 s (before: 1e170 states in most worlds)."""
    rng = np.random.default_rng(0)
    sim = open_field(8, friction_limited=limited)
    sim.reset(np.zeros((8, 2, 3)) + [[[0.0, -2.0, 0.0], [0.0, 2.0, 0.0]]])
    diverged = 0
    for k in range(120):
        if k % 8 == 0:
            a = np.stack([rng.uniform(-0.42, 0.42, (8, 2)), rng.uniform(-5.0, 17.9, (8, 2))], axis=-1)
        res = sim.step(a)
        assert _sound(res.state) and np.isfinite(res.scans).all()
        diverged += int((res.collision == DIVERGED).sum())
    assert diverged > 0


def test_min_speed_option():
    sim = open_field(1, min_speed=0.0)
    sim.reset(np.zeros((1, 2, 3)))
    a = np.zeros((1, 2, 2))
    a[..., 1] = -5.0
    for _ in range(40):
        res = sim.step(a)
    assert res.state[0, :, 3].min() >= 0.0 and (res.collision == NO_COLLISION).all()
    assert SimConfig(min_speed=-2.0).speed_limits == (-2.0, 17.9)
    with pytest.raises(SimulationError, match=re.escape("min_speed must be None or a speed in [-5.0, 17.9) m/s, got -6")):
        SimConfig(min_speed=-6)
