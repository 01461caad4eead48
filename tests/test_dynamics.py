"""Known-answer tests of the batched vehicle dynamics and the F1TENTH-gym comparison.

Default parameters (SPEC §1): a_max = 9.51, v_max = 20, v_min = -5, v_switch = 7.319,
sv_max = 3.2, s_max = 0.4189, L = lf + lr = 0.3302. Unless said otherwise
physics_dt = 0.01 s. Controller gains: kp = 10·a_max/v_max = 4.755 (v > 0, speeding
up), 10·a_max/(-v_min) = 19.02 (v > 0, slowing), 2·a_max/v_max = 0.951 and
2·a_max/(-v_min) = 3.804 (v <= 0).
"""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.sim import dynamics as d
from f1tenth_h2h.sim.params import (
    A_MAX, N_PARAMS, PARAM_NAMES, VehicleParams, randomize_params, stack_params,
)

sys.path.insert(0, str(Path(__file__).parent))
from reference_f1tenth_gym import RaceCar  # noqa: E402

P = VehicleParams()
DT = 0.01
L = P.lf + P.lr


class Batch:
    """State, params, buffer and output arrays for N worlds, stepped by `step`."""

    def __init__(self, n=1, params=P, delay=2):
        self.state = np.zeros((n, 2, d.STATE_DIM))
        self.params = stack_params(params, n)
        self.delay = delay
        self.buf = d.make_steer_buffer(n, delay)
        self.targets = np.zeros((n, 2, 2))
        self.lat = np.zeros((n, 2))

    def step(self, steer=None, speed=None, n_substeps=1, dt=DT, friction_limited=False):
        if steer is not None:
            self.targets[..., 0] = steer
        if speed is not None:
            self.targets[..., 1] = speed
        d.step_worlds(self.state, self.targets, self.params, self.buf, self.delay, dt,
                      n_substeps, friction_limited, self.lat)
        return self.state


def fit_circle(xy):
    """Least-squares (Kåsa) circle fit -> (cx, cy, R)."""
    A = np.column_stack([2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))])
    b = (xy ** 2).sum(axis=1)
    cx, cy, c = np.linalg.lstsq(A, b, rcond=None)[0]
    return cx, cy, math.sqrt(c + cx ** 2 + cy ** 2)


# --------------------------------------------------------------------------- gym reference
GYM_COMMANDS = [  # (steer, speed, physics steps): 14 s of driving
    (0.0, 8.0, 150),     # from rest: kinematic below 0.5 m/s, then ST
    (0.3, 8.0, 100),     # hard left at 8 m/s (~4 g in the linear-tyre model)
    (-0.35, 10.0, 100),  # hard right
    (0.0, 12.0, 100),    # straighten, speed up past v_switch
    (0.1, 12.0, 100),    # fast sweeper
    (0.0, 12.0, 150),
    (0.0, 0.3, 200),     # brake at -a_max into the kinematic regime
    (0.4, 0.3, 100),     # full lock at crawling speed
    (-0.2, -0.4, 150),   # reverse
    (-0.2, 3.0, 150),    # pull away turning right: kinematic -> ST switch
    (0.25, 0.0, 100),    # stop
]


def _gym_run(commands, pose, sign):
    car = RaceCar()
    car.reset(np.array(pose))
    out = []
    for steer, speed, n in commands:
        for _ in range(n):
            car.update_pose(sign * steer, speed)
            out.append(car.state.copy())
    return np.array(out)


def test_matches_f1tenth_gym_reference():
    """physics_dt = control_dt = 0.01, one substep: same trajectory as the gym's RaceCar.

    The opponent drives the mirrored commands from another pose, so both cars of the
    batch are checked. Yaw is compared as an angle (gym: [0, 2π), ours: [-π, π)).
    """
    poses = [(1.0, -2.0, 0.3), (-3.0, 4.0, 2.5)]
    refs = [_gym_run(GYM_COMMANDS, poses[c], (1, -1)[c]) for c in range(2)]
    b = Batch()
    for c in range(2):
        b.state[0, c, [d.X, d.Y, d.YAW]] = poses[c]
    ours = []
    for steer, speed, n in GYM_COMMANDS:
        for _ in range(n):
            b.targets[0, :, 0] = (steer, -steer)
            b.targets[0, :, 1] = speed
            ours.append(b.step().copy())
    ours = np.array(ours)[:, 0]  # (T, 2, 7)
    worst = 0.0
    for c in range(2):
        diff = refs[c] - ours[:, c]
        diff[:, d.YAW] = (diff[:, d.YAW] + np.pi) % (2 * np.pi) - np.pi
        worst = max(worst, np.abs(diff).max())
        assert np.abs(diff[:, [d.X, d.Y]]).max() < 1e-6  # metres
    assert worst < 1e-6
    # the run covers what it claims: > v_switch, kinematic crawling, reverse
    v = ours[:, 0, d.V]
    assert v.max() > 11.9 and v.min() < -0.39 and np.any(np.abs(v[800:]) < 0.5)


COMMONROAD_CAR = VehicleParams(
    mu=1.0489, C_Sf=21.92 / 1.0489, C_Sr=21.92 / 1.0489,
    lf=0.3048 * 3.793293, lr=0.3048 * 4.667707, h=0.3048 * 2.01355,
    m=4.4482216152605 / 0.3048 * 74.91452, I=4.4482216152605 * 0.3048 * 1321.416,
    s_min=-1.066, s_max=1.066, sv_min=-0.4, sv_max=0.4, v_min=-13.6,
    v_max=50.8, v_switch=7.319, a_max=11.5)
"""The full-size car (CommonRoad's vehicle 1, Ford Escort) of CommonRoad's and the gym's
``test_derivatives``."""


def test_commonroad_derivatives_known_values():
    """The CommonRoad/gym unit test's ground-truth ST derivatives (dynamic_models.py,
    ``DynamicsTest.test_derivatives``: a full-size car, v = 15.72 m/s > v_switch so the
    commanded 0.63·g is cut to a_max·v_switch/v = 5.3537)."""
    cr = COMMONROAD_CAR
    x_st = [2.0233348142065677, 0.0041907137716636, 0.0197545248559617, 15.7216236334290116,
            0.0025857914776859, 0.0529001056654038, 0.0033012170610298]
    f_st_gt = [15.7213512030862397, 0.0925527979719355, 0.1500000000000000, 5.3536773276413925,
               0.0529001056654038, 0.6435589397748606, 0.0313297971641291]
    f = d.derivatives(np.array(x_st), 0.15, 0.63 * 9.81, cr.to_array())
    np.testing.assert_allclose(f, f_st_gt, rtol=0, atol=1e-12)


def test_commonroad_ks_derivatives_known_values():
    """CommonRoad's published KS vectors (``test_derivatives``: ``x_ks``, ``u = [0.15,
    0.63·g]``, ``f_ks_gt``), as in the gym's copy of that test: v = 16.35 m/s > v_switch
    cuts the acceleration to a_max·v_switch/v = 5.1464."""
    x_ks = [3.9579422297936526, 0.0391650102771405, 0.0378491427211811, 16.3546957860883566,
            0.0294717351052816]
    f_ks_gt = [16.3475935934250209, 0.4819314886013121, 0.1500000000000000, 5.1464424102339752,
               0.2401426578627629]
    f = d.ks_derivatives(np.array(x_ks), 0.15, 0.63 * 9.81, COMMONROAD_CAR.to_array())
    assert f.shape == (d.KS_STATE_DIM,)
    np.testing.assert_allclose(f, f_ks_gt, rtol=0, atol=1e-12)
    # the ST model's kinematic regime (|v| < 0.5) has the same first five terms
    x = np.array([1.0, 2.0, 0.2, 0.3, 0.7, 0.0, 0.0])
    np.testing.assert_array_equal(d.derivatives(x, 0.5, 1.0, P.to_array())[:5],
                                  d.ks_derivatives(x[:5], 0.5, 1.0, P.to_array()))
    with pytest.raises(SimulationError, match=re.escape("state must have shape (5,), got (7,)")):
        d.ks_derivatives(x, 0.0, 0.0, P.to_array())


# --------------------------------------------------------------------------- longitudinal
def test_straight_line_acceleration_from_rest():
    """Target 20 m/s from rest. At v = 0 the v <= 0 gain gives 0.951·20 = 19.02 > a_max;
    for v > 0 the command 4.755·(20 - v) >= a_max while v <= 18, so the acceleration is
    the limit: a_max below v_switch (RK4 is exact for constant acceleration:
    v = a_max·t, x = a_max·t²/2) and a_max·v_switch/v above it, i.e.
    v·dv/dt = a_max·v_switch  =>  v² = v_switch² + 2·a_max·v_switch·(t - t_s),
    t_s = v_switch/a_max = 0.7696 s."""
    b = Batch()
    s = b.step(0.0, 20.0, n_substeps=50)  # t = 0.5 s
    assert s[0, 0, d.V] == pytest.approx(P.a_max * 0.5, abs=1e-12)
    assert s[0, 0, d.X] == pytest.approx(0.5 * P.a_max * 0.25, abs=1e-12)
    assert s[0, 0, d.Y] == 0.0 and s[0, 0, d.YAW] == 0.0
    s = b.step(n_substeps=100)  # t = 1.5 s
    t_s = P.v_switch / P.a_max
    v_expected = math.sqrt(P.v_switch ** 2 + 2 * P.a_max * P.v_switch * (1.5 - t_s))
    assert s[0, 0, d.V] == pytest.approx(v_expected, rel=1e-5)
    assert v_expected > P.v_switch + 4  # really in the power-limited regime


def test_braking_at_a_max_then_p_control():
    """From 10 m/s to target 0: the gain 19.02 gives -19.02·v <= -a_max while v >= 0.5,
    so v = 10 - a_max·t (exact). Below 0.5 m/s the command is held over the step,
    v_{n+1} = v_n·(1 - 19.02·dt), so v decays geometrically and never goes negative."""
    b = Batch()
    b.state[..., d.V] = 10.0
    s = b.step(0.0, 0.0, n_substeps=50)
    assert s[0, 0, d.V] == pytest.approx(10.0 - P.a_max * 0.5, abs=1e-12)
    speeds = []
    for _ in range(150):
        speeds.append(b.step()[0, 0, d.V])
    speeds = np.array(speeds)
    assert np.all(np.diff(speeds) < 0) and speeds[-1] > 0
    assert speeds[-1] < 1e-6
    k = np.flatnonzero(speeds < 0.4)[0]  # well inside the P regime
    assert speeds[k + 1] / speeds[k] == pytest.approx(1 - 19.02 * DT, rel=1e-9)


def test_reaches_and_holds_target_speed():
    """Target 3 m/s: once 3 - v < a_max/4.755 = 2 the P law is unsaturated and the error
    shrinks by (1 - 4.755·dt) per step; after 5 s it is < 2·0.952^400 ≈ 5e-9."""
    b = Batch()
    s = b.step(0.0, 3.0, n_substeps=500)
    assert s[0, 0, d.V] == pytest.approx(3.0, abs=1e-6)
    s = b.step(n_substeps=100)
    assert s[0, 0, d.V] == pytest.approx(3.0, abs=1e-6)


def test_speed_clipped_at_v_max_and_v_min():
    """v_max = 5, target 10: a = a_max until v crosses 5 inside a step (the last stage
    sees v >= v_max and gets 0), so v ends in [v_max, v_max + a_max·dt] and stays.
    Reverse target -10 with v_min = -5 (gain 3.804 saturates at -a_max): symmetric."""
    b = Batch(params=P.replace(v_max=5.0))
    s = b.step(0.0, 10.0, n_substeps=100)
    v_end = s[0, 0, d.V]
    assert P.replace(v_max=5.0).v_max <= v_end <= 5.0 + P.a_max * DT
    assert b.step(n_substeps=100)[0, 0, d.V] == v_end
    b = Batch()
    s = b.step(0.0, -10.0, n_substeps=100)
    v_end = s[0, 0, d.V]
    assert -5.0 - P.a_max * DT <= v_end <= -5.0
    assert b.step(n_substeps=100)[0, 0, d.V] == v_end
    assert s[0, 0, d.X] < 0 and s[0, 0, d.Y] == 0.0


def test_per_car_params_are_honoured():
    """Opponent with a_max halved: both saturate (kp·20 > a_max), so at t = 0.5 s
    v_ego = 9.51·0.5 and v_opp = 4.755·0.5."""
    b = Batch(params=(P, P.replace(a_max=P.a_max / 2)))
    s = b.step(0.0, 20.0, n_substeps=50)
    assert s[0, 0, d.V] == pytest.approx(4.755, abs=1e-12)
    assert s[0, 1, d.V] == pytest.approx(4.755 / 2, abs=1e-12)


# --------------------------------------------------------------------------- steering
def test_steering_rate_limit_and_angle_limit():
    """Standing car (v = 0, nothing else moves), target +1 rad, delay 2: δ = 0 for two
    steps (zero-filled buffer), then ramps by sv_max·dt = 0.032 per step. In the step
    that crosses s_max = 0.4189 (from 0.416), stages 2 and 4 sit past the limit and get
    zero rate, so δ = 0.416 + dt/6·(3.2 + 0 + 2·3.2 + 0) = 0.432 <= s_max + sv_max·dt/2,
    where it stays (every stage at the limit). -1 rad is the mirror image."""
    for sign in (1, -1):
        b = Batch()
        deltas = [b.step(sign * 1.0, 0.0)[0, 0, d.DELTA] for _ in range(25)]
        deltas = sign * np.array(deltas)
        np.testing.assert_array_equal(deltas[:2], 0.0)
        np.testing.assert_allclose(deltas[2:15], 0.032 * np.arange(1, 14), atol=1e-12)
        assert deltas[15] == pytest.approx(0.432, abs=1e-12)
        assert P.s_max <= deltas[15] <= P.s_max + P.sv_max * DT / 2
        np.testing.assert_array_equal(deltas[16:], deltas[15])


def test_steering_stops_at_reachable_target():
    """Target 0.32 = 10 ramp steps of 0.032: after them |target - δ| < 1e-4 (dead band),
    the steering rate is 0 and δ holds."""
    b = Batch(delay=0)
    deltas = np.array([b.step(0.32, 0.0)[0, 0, d.DELTA] for _ in range(20)])
    np.testing.assert_allclose(deltas[:10], 0.032 * np.arange(1, 11), atol=1e-12)
    np.testing.assert_array_equal(deltas[10:], deltas[9])


@pytest.mark.parametrize("delay", [0, 1, 2, 5])
def test_steering_delay(delay):
    """The buffer holds the commands of the last `delay` physics steps: with it
    pre-filled with -0.2 (the "old" steer) the first `delay` steps steer toward -0.2
    (δ falls by 0.032 each), then the new target 0.3 takes over (δ rises)."""
    b = Batch(delay=delay)
    b.buf[:] = -0.2
    deltas = np.array([b.step(0.3, 0.0)[0, 0, d.DELTA] for _ in range(delay + 2)])
    np.testing.assert_allclose(deltas[:delay], -0.032 * np.arange(1, delay + 1), atol=1e-12)
    assert deltas[delay] == pytest.approx(-0.032 * delay + 0.032, abs=1e-12)
    assert deltas[delay + 1] > deltas[delay]


def test_kinematic_turning_radius():
    """At 0.3 m/s (< 0.5: kinematic model) with δ = 0.25 held (buffer and state preset,
    so the controller outputs zero rate and zero acceleration), the centre of gravity
    moves along ψ with ψ̇ = v·tan δ / L: a circle of radius R = L / tan δ = 1.2926 m,
    and a_lat = v²·tan δ / L."""
    delta, v = 0.25, 0.3
    b = Batch()
    b.state[..., d.V] = v
    b.state[..., d.DELTA] = delta
    b.buf[:] = delta
    xy, yaws = [], []
    for _ in range(100):  # 10 s, ~3 m of arc
        s = b.step(delta, v, n_substeps=10)
        xy.append(s[0, 0, :2].copy())
        yaws.append(s[0, 0, d.YAW])
    _, _, radius = fit_circle(np.array(xy))
    assert radius == pytest.approx(L / math.tan(delta), rel=1e-8)
    assert b.lat[0, 0] == pytest.approx(v ** 2 * math.tan(delta) / L, rel=1e-12)
    assert s[0, 0, d.V] == v and s[0, 0, d.BETA] == 0.0
    assert all(-math.pi <= y < math.pi for y in yaws)


def test_lateral_acceleration_is_v_squared_over_radius():
    """Linear-tyre ST model at 8 m/s, δ = 0.1 held: after the transient the path of
    the centre of gravity is a circle and the reported a_lat equals v²/R."""
    b = Batch()
    b.state[..., d.V] = 8.0
    b.state[..., d.DELTA] = 0.1
    b.buf[:] = 0.1
    b.step(0.1, 8.0, n_substeps=200)
    xy = [b.step(n_substeps=2)[0, 0, :2].copy() for _ in range(50)]
    _, _, radius = fit_circle(np.array(xy))
    assert b.lat[0, 0] == pytest.approx(8.0 ** 2 / radius, rel=1e-6)


def test_friction_limited_caps_lateral_acceleration():
    """8 m/s on full lock: the gym's linear tyres give ~5 g; the friction-limited
    option caps |a_lat| = |F_yf + F_yr|/m at mu·g and reaches it."""
    mu_g = P.mu * d.G
    peaks = {}
    for limited in (False, True):
        b = Batch()
        b.state[..., d.V] = 8.0
        b.state[..., d.DELTA] = P.s_max
        b.buf[:] = P.s_max
        peak = 0.0
        for _ in range(100):
            b.step(P.s_max, 8.0, n_substeps=2, friction_limited=limited)
            peak = max(peak, b.lat.max())
        peaks[limited] = peak
    assert peaks[False] > 4.5 * mu_g
    assert 0.999 * mu_g <= peaks[True] <= mu_g * (1 + 1e-12)


def test_friction_limited_equals_gym_model_below_the_limit():
    """Gentle steering (a_lat ≈ 2.5 m/s² < mu·g): both options give the same trajectory."""
    runs = []
    for limited in (False, True):
        b = Batch()
        b.state[..., d.V] = 8.0
        for _ in range(50):
            b.step(0.02, 8.0, n_substeps=2, friction_limited=limited)
        runs.append(b.state.copy())
        assert b.lat.max() < 0.5 * P.mu * d.G
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- batching
def _random_batch(n, seed):
    rng = np.random.default_rng(seed)
    b = Batch(n, params=randomize_params(rng, n, scale=0.2))
    b.state[..., d.X] = rng.uniform(-5, 5, (n, 2))
    b.state[..., d.YAW] = rng.uniform(-3, 3, (n, 2))
    b.state[..., d.V] = rng.uniform(0, 8, (n, 2))
    commands = np.stack([rng.uniform(-0.4, 0.4, (40, n, 2)), rng.uniform(0, 10, (40, n, 2))], -1)
    return b, commands


def _run(b, commands, limited=False):
    for tg in commands:
        b.targets[:] = tg
        b.step(n_substeps=5, dt=0.005, friction_limited=limited)
    return b


@pytest.mark.parametrize("limited", [False, True])
def test_determinism_bit_identical(limited):
    runs = [_run(*_random_batch(64, seed=3), limited=limited) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].state, runs[1].state)
    np.testing.assert_array_equal(runs[0].buf, runs[1].buf)
    np.testing.assert_array_equal(runs[0].lat, runs[1].lat)


def test_worlds_are_independent():
    """World k of a 40-world batch (threaded kernel) equals world k run alone (serial)."""
    batch, commands = _random_batch(40, seed=5)
    ref_state, ref_params = batch.state.copy(), batch.params.copy()
    _run(batch, commands)
    assert np.ptp(batch.state[:, 0, d.V]) > 1.0  # the worlds really differ
    for k in (0, 17, 39):
        alone = Batch(1)
        alone.state[:] = ref_state[k:k + 1]
        alone.params[:] = ref_params[k:k + 1]
        _run(alone, commands[:, k:k + 1])
        np.testing.assert_array_equal(alone.state[0], batch.state[k])
        np.testing.assert_array_equal(alone.lat[0], batch.lat[k])


def test_step_car_matches_batch():
    batch, commands = _random_batch(1, seed=9)
    state, buf = batch.state[0, 0].copy(), batch.buf[0, 0].copy()
    params = batch.params[0, 0].copy()
    for tg in commands[:, 0, 0]:
        lat = d.step_car(state, tg[0], tg[1], params, buf, 2, 0.005, 5)
    _run(batch, commands[:, :, :1].repeat(2, axis=2))
    np.testing.assert_array_equal(state, batch.state[0, 0])
    assert lat == batch.lat[0, 0]


# --------------------------------------------------------------------------- input checks
def test_step_worlds_rejects_bad_inputs():
    b = Batch(2)
    with pytest.raises(SimulationError, match=re.escape("targets must be")):
        d.step_worlds(b.state, np.zeros((2, 2)), b.params, b.buf, 2, DT, 1, False, b.lat)
    with pytest.raises(SimulationError, match="steer_buffer"):
        d.step_worlds(b.state, b.targets, b.params, np.zeros((2, 2, 1)), 2, DT, 1, False, b.lat)
    with pytest.raises(SimulationError, match="params"):
        d.step_worlds(b.state, b.targets, b.params[..., :5], b.buf, 2, DT, 1, False, b.lat)
    with pytest.raises(SimulationError, match="float64"):
        d.step_worlds(b.state.astype(np.float32), b.targets, b.params, b.buf, 2, DT, 1, False,
                      b.lat)
    with pytest.raises(SimulationError, match="physics_dt"):
        d.step_worlds(b.state, b.targets, b.params, b.buf, 2, 0.0, 1, False, b.lat)
    with pytest.raises(SimulationError, match="n_substeps"):
        d.step_worlds(b.state, b.targets, b.params, b.buf, 2, DT, 0, False, b.lat)


# --------------------------------------------------------------------------- params
def test_vehicle_params_defaults_and_array():
    arr = P.to_array()
    assert arr.shape == (N_PARAMS,) and arr.dtype == np.float64
    assert arr[PARAM_NAMES.index("a_max")] == 9.51 and arr[A_MAX] == 9.51
    assert PARAM_NAMES[-2:] == ("width", "length")
    assert VehicleParams.from_array(arr) == P


@pytest.mark.parametrize("field,value,rule", [("mu", -1.0, "> 0"), ("v_min", 1.0, "< 0"),
                                              ("I", 0.0, "> 0"), ("h", -0.1, ">= 0")])
def test_vehicle_params_validation_names_the_field(field, value, rule):
    with pytest.raises(ValueError, match=re.escape(f"{field} must be {rule}")):
        VehicleParams(**{field: value})
    with pytest.raises(ValueError, match="a_max must be finite"):
        VehicleParams(a_max=float("nan"))


def test_stack_params_forms():
    one = stack_params(P, 3)
    assert one.shape == (3, 2, N_PARAMS) and np.all(one == P.to_array())
    pair = stack_params((P, P.replace(m=4.0)), 2)
    assert pair[1, 1, PARAM_NAMES.index("m")] == 4.0 and pair[1, 0, PARAM_NAMES.index("m")] == 3.74
    arr = stack_params(one, 3)
    assert arr is not one and np.array_equal(arr, one)
    bad = one.copy()
    bad[2, 1, PARAM_NAMES.index("m")] = -1.0
    with pytest.raises(ValueError, match=re.escape("params[2, 1]: m must be > 0")):
        stack_params(bad, 3)
    with pytest.raises(ValueError, match="n_worlds=4"):
        stack_params(one, 4)
    with pytest.raises(ValueError, match="shape"):
        stack_params(np.zeros((3, 2, 5)), 3)


def test_randomize_params():
    a = randomize_params(np.random.default_rng(1), 8, scale=0.1)
    b = randomize_params(np.random.default_rng(1), 8, scale=0.1)
    np.testing.assert_array_equal(a, b)
    ratio = a / P.to_array()
    mu = PARAM_NAMES.index("mu")
    assert np.all(np.abs(ratio[..., mu] - 1) <= 0.1) and np.ptp(ratio[..., mu]) > 0.05
    np.testing.assert_array_equal(ratio[..., PARAM_NAMES.index("lf")], 1.0)
    only = randomize_params(np.random.default_rng(1), 4, scale={"lf": 0.05})
    np.testing.assert_array_equal(only[..., mu], P.mu)
    with pytest.raises(ValueError, match="unknown field 'muu'"):
        randomize_params(np.random.default_rng(1), 4, scale={"muu": 0.1})
