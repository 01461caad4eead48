"""Batched vehicle dynamics: the F1TENTH gym's single-track model, controller and RK4.

One call advances N worlds x 2 cars by ``n_substeps`` physics steps, in place, with
no allocation; numba spreads the worlds over threads. Per physics step and car,
exactly as the gym's ``RaceCar.update_pose`` (f1tenth_gym v0.2.1, RK4 integrator):

1. **Steering delay**: the commanded steer goes into a FIFO of ``steer_delay``
   entries and the entry pushed ``steer_delay`` physics steps ago comes out
   (the gym's ``steer_buffer`` of size 2; a zero-filled buffer gives the gym's
   "steer 0 for the first two steps"). Here the delay is a count of physics steps;
   `f1tenth_h2h.sim.simulator.SimConfig` defines it in seconds (the gym's 0.02 s)
   and derives the count from its physics step.
2. **Controller** (gym ``pid``), evaluated once per physics step from the state at
   its start: bang-bang steering velocity ``±sv_max`` toward the delayed target
   (dead band 1e-4 rad); acceleration ``kp·(v_target − v)`` with
   ``kp = 10·a_max/v_max`` (speeding up) or ``10·a_max/(−v_min)`` (slowing down)
   when ``v > 0``, and ``2·a_max/v_max`` / ``2·a_max/(−v_min)`` when ``v ≤ 0``.
3. **RK4** over ``physics_dt`` (same stage order and arithmetic as the gym). The
   constraints are applied inside every stage, at that stage's state: steering
   velocity clipped to ``[sv_min, sv_max]`` and zeroed when pushing past
   ``s_min``/``s_max``; acceleration clipped to ``±a_max``, to
   ``a_max·v_switch/v`` above ``v_switch``, and zeroed when pushing past
   ``v_min``/``v_max``. (So the steering angle may overshoot its limit by up to
   ``sv_max·dt/2`` within one step, as in the gym.)
4. Yaw wrapped to ``[-π, π)`` (the gym wraps to ``[0, 2π)``; same angle).

**Model** (CommonRoad single-track, ``(x, y)`` the centre of gravity, g = 9.81):
for ``|v| ≥ 0.5`` m/s the linear-tyre ST equations of SPEC §1; below, the gym's
kinematic model ``ẋ = v cos ψ, ẏ = v sin ψ, ψ̇ = v tan δ / L,
ṙ = a tan δ / L + v v_δ / (L cos² δ), β̇ = 0``.

**Friction-limited tyres** (``friction_limited=True``). The linear model is
``F_y,i = μ·C_S,i·F_z,i·α_i`` per axle with load transfer
``F_zf = m(g·lr − a·h)/L``, ``F_zr = m(g·lf + a·h)/L`` and slip angles
``α_f = δ − β − lf·r/v``, ``α_r = lr·r/v − β``; the ST equations are exactly
``ṙ = (lf·F_yf − lr·F_yr)/I`` and ``β̇ = (F_yf + F_yr)/(m·v) − r``. When the total
``|F_yf + F_yr|`` would exceed the friction limit ``μ·m·g``, the option scales both
axle forces by the same factor so the total equals it. Since
``v·(ψ̇ + β̇) = (F_yf + F_yr)/m``, the lateral acceleration then never exceeds
``μ·g``; below the limit the model is exactly the gym's. Why one common factor
rather than clipping each axle at ``μ·F_z,i``: with both axles clipped the yaw
moment ``lf·F_yf − lr·F_yr`` no longer depends on the yaw rate (no yaw damping),
and at the gym's parameters a car on full lock at 8 m/s spins for ever (β past
−4 rad, constant yaw rate). Common scaling keeps the linear model's moment balance
and yaw damping: an overdriven car drifts onto the circle of radius ``v²/(μ·g)``
with a larger slip angle (8 m/s: δ = 0.1 → β ≈ −0.27 rad, r = μg/v). The gym's car
is close to neutral steer (``C_Sr·lr·F_zr ≈ C_Sf·lf·F_zf``), so at full lock the
balance needs β ≈ −2.3 rad: a spin-out, which is what overdriving looks like here.
Speed is not scrubbed by sliding (the model has no such term). Longitudinal acceleration is not
coupled (no friction ellipse): ``a_max`` stays the gym's limit.

**Lateral acceleration** (reported per car): the acceleration normal to the path
of the centre of gravity, ``a_lat = v·(ψ̇ + β̇)`` (course angle ψ+β, so this is
``v²/R``); for the ST model ``v·(r + β̇)``, for the kinematic model
``v·ψ̇ = v² tan δ / L``. It is evaluated at the first RK4 stage of every physics
step (the state at the start of the step) and ``lat_acc[w, c]`` receives the
peak ``|a_lat|`` over this call's steps.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from f1tenth_h2h.errors import SimulationError
from f1tenth_h2h.limits import G  # noqa: F401 (re-exported: the kernels' gravity)
from f1tenth_h2h.sim.params import (
    A_MAX, C_SF, C_SR, H, INERTIA, LF, LR, MASS, MU, N_PARAMS, S_MAX, S_MIN, SV_MAX, SV_MIN,
    V_MAX, V_MIN, V_SWITCH,
)

__all__ = [
    "X", "Y", "DELTA", "V", "YAW", "YAW_RATE", "BETA", "STATE_DIM", "KS_STATE_DIM",
    "G", "KINEMATIC_SPEED", "STEER_DEAD_BAND", "PARALLEL_DYNAMICS_MIN_WORLDS",
    "step_worlds", "step_worlds_kernel", "step_car", "derivatives", "ks_derivatives",
    "make_steer_buffer",
    "steering_constraint", "accl_constraints", "speed_steer_controller",
]

X, Y, DELTA, V, YAW, YAW_RATE, BETA = range(7)
"""Indices into the last axis of a state array."""
STATE_DIM = 7
KS_STATE_DIM = 5
"""Length of a kinematic single-track state ``[x, y, δ, v, ψ]`` (`ks_derivatives`)."""

KINEMATIC_SPEED = 0.5
"""Below this |v| [m/s] the kinematic model replaces the ST model."""
STEER_DEAD_BAND = 1e-4
"""|target − δ| [rad] under which the bang-bang steering controller rests."""

_TWO_PI = 2.0 * math.pi
PARALLEL_DYNAMICS_MIN_WORLDS = 32
"""Below this many worlds `step_worlds_kernel` runs its serial loop even where threads are
allowed: one world's RK4 step is cheap, so a parallel launch pays only from about 32 worlds
(``benchmarks/dynamics_throughput.py``). The scans and collision checks, far heavier per
world, use threads from `f1tenth_h2h.sim.simulator.THREADED_MIN_WORLDS` worlds up."""


# --------------------------------------------------------------------------- constraints
@njit(cache=True)
def accl_constraints(vel: float, accl: float, v_switch: float, a_max: float,
                     v_min: float, v_max: float) -> float:
    """Acceleration after the power limit above ``v_switch`` and the speed limits."""
    if vel > v_switch:
        pos_limit = a_max * v_switch / vel
    else:
        pos_limit = a_max
    if (vel <= v_min and accl <= 0.0) or (vel >= v_max and accl >= 0.0):
        return 0.0
    if accl <= -a_max:
        return -a_max
    if accl >= pos_limit:
        return pos_limit
    return accl


@njit(cache=True)
def steering_constraint(steering_angle: float, steering_velocity: float, s_min: float,
                        s_max: float, sv_min: float, sv_max: float) -> float:
    """Steering velocity clipped to its limits, zero when pushing past a steering limit."""
    if (steering_angle <= s_min and steering_velocity <= 0.0) or (
        steering_angle >= s_max and steering_velocity >= 0.0
    ):
        return 0.0
    if steering_velocity <= sv_min:
        return sv_min
    if steering_velocity >= sv_max:
        return sv_max
    return steering_velocity


@njit(cache=True)
def speed_steer_controller(speed: float, steer: float, current_speed: float,
                           current_steer: float, max_sv: float, max_a: float,
                           max_v: float, min_v: float) -> tuple[float, float]:
    """The gym's ``pid``: (target speed, target steer) -> (acceleration, steering velocity)."""
    steer_diff = steer - current_steer
    if abs(steer_diff) > STEER_DEAD_BAND:
        sv = (steer_diff / abs(steer_diff)) * max_sv
    else:
        sv = 0.0
    vel_diff = speed - current_speed
    if current_speed > 0.0:
        if vel_diff > 0:
            kp = 10.0 * max_a / max_v
        else:
            kp = 10.0 * max_a / (-min_v)
    else:
        if vel_diff > 0:
            kp = 2.0 * max_a / max_v
        else:
            kp = 2.0 * max_a / (-min_v)
    return kp * vel_diff, sv


# --------------------------------------------------------------------------- model
@njit(cache=True)
def _ks_terms(delta, v, yaw, sv, a, lwb):
    """Kinematic single-track right-hand side for constrained inputs (gym ``vehicle_dynamics_ks``)."""
    return (v * math.cos(yaw), v * math.sin(yaw), sv, a, v / lwb * math.tan(delta))


@njit(cache=True)
def _rhs_ks(s, sv_cmd, a_cmd, p):
    """KS right-hand side for a 5-state tuple ``s`` and unconstrained inputs."""
    sv = steering_constraint(s[2], sv_cmd, p[S_MIN], p[S_MAX], p[SV_MIN], p[SV_MAX])
    a = accl_constraints(s[3], a_cmd, p[V_SWITCH], p[A_MAX], p[V_MIN], p[V_MAX])
    return _ks_terms(s[2], s[3], s[4], sv, a, p[LF] + p[LR])


@njit(cache=True)
def _rhs(s, sv_cmd, a_cmd, p, friction_limited):
    """Right-hand side for a state tuple ``s`` (7 floats) and unconstrained inputs."""
    delta = s[2]
    v = s[3]
    yaw = s[4]
    r = s[5]
    beta = s[6]
    mu = p[MU]
    C_Sf = p[C_SF]
    C_Sr = p[C_SR]
    lf = p[LF]
    lr = p[LR]
    h = p[H]
    m = p[MASS]
    I = p[INERTIA]  # noqa: E741
    sv = steering_constraint(delta, sv_cmd, p[S_MIN], p[S_MAX], p[SV_MIN], p[SV_MAX])
    a = accl_constraints(v, a_cmd, p[V_SWITCH], p[A_MAX], p[V_MIN], p[V_MAX])
    g = G
    if abs(v) < KINEMATIC_SPEED:
        lwb = lf + lr
        k = _ks_terms(delta, v, yaw, sv, a, lwb)
        return (k[0], k[1], k[2], k[3], k[4],
                a / lwb * math.tan(delta) + v / (lwb * math.cos(delta) ** 2) * sv, 0.0)
    if friction_limited:
        L = lr + lf
        fyf = mu * (g * lr - a * h) / L * C_Sf * (delta - beta - lf * r / v)  # per unit mass
        fyr = mu * (g * lf + a * h) / L * C_Sr * (lr * r / v - beta)
        total = abs(fyf + fyr)
        if total > mu * g:
            scale = mu * g / total
            fyf *= scale
            fyr *= scale
        d_r = m * (lf * fyf - lr * fyr) / I
        d_beta = (fyf + fyr) / v - r
    else:  # the gym's expressions, term by term
        d_r = (-mu * m / (v * I * (lr + lf)) * (lf ** 2 * C_Sf * (g * lr - a * h)
                                                + lr ** 2 * C_Sr * (g * lf + a * h)) * r
               + mu * m / (I * (lr + lf)) * (lr * C_Sr * (g * lf + a * h)
                                             - lf * C_Sf * (g * lr - a * h)) * beta
               + mu * m / (I * (lr + lf)) * lf * C_Sf * (g * lr - a * h) * delta)
        d_beta = ((mu / (v ** 2 * (lr + lf)) * (C_Sr * (g * lf + a * h) * lr
                                                - C_Sf * (g * lr - a * h) * lf) - 1) * r
                  - mu / (v * (lr + lf)) * (C_Sr * (g * lf + a * h)
                                            + C_Sf * (g * lr - a * h)) * beta
                  + mu / (v * (lr + lf)) * (C_Sf * (g * lr - a * h)) * delta)
    return (v * math.cos(beta + yaw), v * math.sin(beta + yaw), sv, a, r, d_r, d_beta)


@njit(cache=True)
def _half(s, k, dt):
    """``s + dt·(k/2)`` element-wise (the gym's RK4 stage arithmetic)."""
    return (s[0] + dt * (k[0] / 2), s[1] + dt * (k[1] / 2), s[2] + dt * (k[2] / 2),
            s[3] + dt * (k[3] / 2), s[4] + dt * (k[4] / 2), s[5] + dt * (k[5] / 2),
            s[6] + dt * (k[6] / 2))


@njit(cache=True)
def _full(s, k, dt):
    """``s + dt·k`` element-wise."""
    return (s[0] + dt * k[0], s[1] + dt * k[1], s[2] + dt * k[2], s[3] + dt * k[3],
            s[4] + dt * k[4], s[5] + dt * k[5], s[6] + dt * k[6])


@njit(cache=True)
def _advance_car(state, targets, params, steer_buffer, w, c, steer_delay, dt, n_substeps,
                 friction_limited, lat_acc):
    """Advance car ``c`` of world ``w`` by ``n_substeps`` physics steps, in place."""
    p = params[w, c]
    st = state[w, c]
    buf = steer_buffer[w, c]
    raw_steer = targets[w, c, 0]
    speed = targets[w, c, 1]
    sixth = dt * (1 / 6)
    peak = 0.0
    s = (st[0], st[1], st[2], st[3], st[4], st[5], st[6])
    for _ in range(n_substeps):
        if steer_delay > 0:
            steer = buf[steer_delay - 1]
            for k in range(steer_delay - 1, 0, -1):
                buf[k] = buf[k - 1]
            buf[0] = raw_steer
        else:
            steer = raw_steer
        a_cmd, sv_cmd = speed_steer_controller(speed, steer, s[3], s[2], p[SV_MAX], p[A_MAX],
                                               p[V_MAX], p[V_MIN])
        k1 = _rhs(s, sv_cmd, a_cmd, p, friction_limited)
        k2 = _rhs(_half(s, k1, dt), sv_cmd, a_cmd, p, friction_limited)
        k3 = _rhs(_half(s, k2, dt), sv_cmd, a_cmd, p, friction_limited)
        k4 = _rhs(_full(s, k3, dt), sv_cmd, a_cmd, p, friction_limited)
        a_lat = abs(s[3] * (k1[4] + k1[6]))
        if a_lat > peak:
            peak = a_lat
        yaw = s[4] + sixth * (k1[4] + 2 * k2[4] + 2 * k3[4] + k4[4])
        if yaw >= math.pi or yaw < -math.pi:
            yaw = yaw - _TWO_PI * math.floor((yaw + math.pi) / _TWO_PI)
        s = (s[0] + sixth * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
             s[1] + sixth * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]),
             s[2] + sixth * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2]),
             s[3] + sixth * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3]),
             yaw,
             s[5] + sixth * (k1[5] + 2 * k2[5] + 2 * k3[5] + k4[5]),
             s[6] + sixth * (k1[6] + 2 * k2[6] + 2 * k3[6] + k4[6]))
    for i in range(STATE_DIM):
        st[i] = s[i]
    lat_acc[w, c] = peak


@njit(cache=True, parallel=True)
def _step_parallel(state, targets, params, steer_buffer, steer_delay, dt, n_substeps,
                   friction_limited, lat_acc):
    n = state.shape[0]
    for j in prange(2 * n):  # worlds x cars flattened: balances even for small N
        _advance_car(state, targets, params, steer_buffer, j // 2, j % 2, steer_delay, dt,
                     n_substeps, friction_limited, lat_acc)


@njit(cache=True)
def _step_serial(state, targets, params, steer_buffer, steer_delay, dt, n_substeps,
                 friction_limited, lat_acc):
    for w in range(state.shape[0]):
        for c in range(2):
            _advance_car(state, targets, params, steer_buffer, w, c, steer_delay, dt,
                         n_substeps, friction_limited, lat_acc)


def step_worlds_kernel(state: np.ndarray, targets: np.ndarray, params: np.ndarray,
                       steer_buffer: np.ndarray, steer_delay: int, physics_dt: float,
                       n_substeps: int, friction_limited: bool, lat_acc: np.ndarray) -> None:
    """`step_worlds` without input checks (for callers that validated once)."""
    kernel = _step_parallel if state.shape[0] >= PARALLEL_DYNAMICS_MIN_WORLDS else _step_serial
    kernel(state, targets, params, steer_buffer, steer_delay, physics_dt, n_substeps,
           friction_limited, lat_acc)


def _check(name: str, arr: object, shape: tuple[int, ...]) -> None:
    if not isinstance(arr, np.ndarray):
        raise SimulationError(f"{name} must be a numpy array, got {type(arr).__name__}")
    if arr.dtype != np.float64 or arr.shape != shape or not arr.flags.c_contiguous \
            or not arr.flags.writeable:
        raise SimulationError(
            f"{name} must be a writeable C-contiguous float64 array of shape {shape}, "
            f"got {arr.dtype} {arr.shape}"
            + ("" if arr.flags.c_contiguous else " (not C-contiguous)"))


def step_worlds(state: np.ndarray, targets: np.ndarray, params: np.ndarray,
                steer_buffer: np.ndarray, steer_delay: int, physics_dt: float,
                n_substeps: int, friction_limited: bool, lat_acc: np.ndarray) -> None:
    """Advance every car of every world by ``n_substeps`` physics steps, in place.

    Args:
        state: ``(N, 2, 7)`` float64 ``[x, y, δ, v, ψ, r, β]`` (m, rad, m/s, rad/s);
            updated in place.
        targets: ``(N, 2, 2)`` float64 commands ``[steer (rad), speed (m/s)]``, held
            for all substeps.
        params: ``(N, 2, P)`` float64 per-car parameters (`f1tenth_h2h.sim.params`).
        steer_buffer: ``(N, 2, D)`` float64, ``D >= max(steer_delay, 1)``, the
            steering FIFO (entry 0 newest); updated in place. Reset a world by
            zero-filling its rows (the gym) or filling them with the current steer.
        steer_delay: delay of the steering command in physics steps (gym: 2).
        physics_dt: physics step in seconds.
        n_substeps: physics steps per call (control_dt / physics_dt).
        friction_limited: saturate the axle forces at ``μ·F_z`` (see module doc).
        lat_acc: ``(N, 2)`` float64 output: peak |lateral acceleration| [m/s²]
            over this call's physics steps.

    Raises:
        SimulationError: wrong shapes/dtypes or bad scalar arguments. NaN checks of
            the commands are the caller's job.
    """
    if not isinstance(state, np.ndarray) or state.ndim != 3:
        raise SimulationError(f"state must be an (N, 2, {STATE_DIM}) float64 array, got "
                              f"{getattr(state, 'shape', type(state).__name__)}")
    n = state.shape[0]
    _check("state", state, (n, 2, STATE_DIM))
    _check("targets", targets, (n, 2, 2))
    _check("params", params, (n, 2, N_PARAMS))
    _check("lat_acc", lat_acc, (n, 2))
    if not isinstance(steer_delay, (int, np.integer)) or steer_delay < 0:
        raise SimulationError(f"steer_delay must be an int >= 0, got {steer_delay!r}")
    if not isinstance(steer_buffer, np.ndarray) or steer_buffer.ndim != 3 \
            or steer_buffer.shape[2] < max(steer_delay, 1):
        raise SimulationError(
            f"steer_buffer must have shape (N, 2, D) with D >= max(steer_delay, 1) = "
            f"{max(steer_delay, 1)}, got {getattr(steer_buffer, 'shape', None)}")
    _check("steer_buffer", steer_buffer, (n, 2, steer_buffer.shape[2]))
    if not isinstance(n_substeps, (int, np.integer)) or n_substeps < 1:
        raise SimulationError(f"n_substeps must be an int >= 1, got {n_substeps!r}")
    if not (isinstance(physics_dt, (float, int)) and math.isfinite(physics_dt) and physics_dt > 0):
        raise SimulationError(f"physics_dt must be a finite number > 0 seconds, got {physics_dt!r}")
    step_worlds_kernel(state, targets, params, steer_buffer, int(steer_delay), float(physics_dt),
                       int(n_substeps), bool(friction_limited), lat_acc)


def make_steer_buffer(n_worlds: int, steer_delay: int) -> np.ndarray:
    """Zero-filled ``(n_worlds, 2, max(steer_delay, 1))`` steering FIFO (the gym's reset)."""
    return np.zeros((n_worlds, 2, max(int(steer_delay), 1)))


def step_car(state: np.ndarray, target_steer: float, target_speed: float, params: np.ndarray,
             steer_buffer: np.ndarray, steer_delay: int = 2, physics_dt: float = 0.01,
             n_substeps: int = 1, friction_limited: bool = False) -> float:
    """One car (state ``(7,)``, params ``(P,)``, buffer ``(D,)``), in place; returns peak |a_lat|.

    Runs the same code as `step_worlds` (a 1-world batch whose opponent is a copy).
    """
    st = np.ascontiguousarray(state, dtype=np.float64)
    states = np.stack([st, st])[None]
    tg = np.array([[[target_steer, target_speed]] * 2], dtype=np.float64)
    pr = np.stack([np.asarray(params, dtype=np.float64)] * 2)[None]
    bf = np.stack([np.asarray(steer_buffer, dtype=np.float64)] * 2)[None]
    lat = np.zeros((1, 2))
    step_worlds(states, tg, pr, bf, steer_delay, physics_dt, n_substeps, friction_limited, lat)
    state[...] = states[0, 0]
    steer_buffer[...] = bf[0, 0]
    return float(lat[0, 0])


def _one_car(state: np.ndarray, params: np.ndarray, dim: int) -> tuple[tuple, np.ndarray]:
    """A state as a tuple of ``dim`` floats and a params row, both checked."""
    s = np.asarray(state, dtype=np.float64)
    if s.shape != (dim,):
        raise SimulationError(f"state must have shape ({dim},), got {s.shape}")
    p = np.ascontiguousarray(params, dtype=np.float64)
    if p.shape != (N_PARAMS,):
        raise SimulationError(f"params must have shape ({N_PARAMS},), got {p.shape}")
    return tuple(float(v) for v in s), p


def derivatives(state: np.ndarray, steering_velocity: float, acceleration: float,
                params: np.ndarray, friction_limited: bool = False) -> np.ndarray:
    """``(7,)`` ST state derivative for one car, inputs constrained as in every RK4 stage."""
    t, p = _one_car(state, params, STATE_DIM)
    return np.array(_rhs(t, float(steering_velocity), float(acceleration), p, bool(friction_limited)))


def ks_derivatives(state: np.ndarray, steering_velocity: float, acceleration: float,
                   params: np.ndarray) -> np.ndarray:
    """``(5,)`` derivative of the kinematic single-track (KS) model for one car.

    CommonRoad's ``vehicleDynamics_KS`` as the gym has it: state ``[x, y, δ, v, ψ]``,
    ``ẋ = v cos ψ, ẏ = v sin ψ, δ̇ = v_δ, v̇ = a, ψ̇ = v tan δ / (lf + lr)``, with
    ``v_δ`` and ``a`` constrained as in `derivatives`. The ST model uses these
    terms below `KINEMATIC_SPEED`; on its own the KS model is the usual planning model.
    ``params`` is a ``(P,)`` row (`VehicleParams.to_array`); only the wheelbase and
    the actuator limits matter.
    """
    t, p = _one_car(state, params, KS_STATE_DIM)
    return np.array(_rhs_ks(t, float(steering_velocity), float(acceleration), p))
