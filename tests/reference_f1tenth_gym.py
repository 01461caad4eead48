"""Plain-Python transcription of the F1TENTH gym's single-car physics step (test reference).

Transcribed, with the structure kept recognisable, from the F1TENTH gym
(https://github.com/f1tenth/f1tenth_gym, MIT licence, Copyright (c) 2020 Joseph
Auckley, Matthew O'Kelly, Aman Sinha, Hongrui Zheng; dynamic models after
CommonRoad's vehicle models, TU Munich):

* ``gym/f110_gym/envs/dynamic_models.py``: ``accl_constraints``,
  ``steering_constraint``, ``vehicle_dynamics_ks``, ``vehicle_dynamics_st`` are as at
  commit 42cd07a330126de748a2f4f2c5bd3feee9182a61; ``pid`` as in release v0.2.1,
  whose forward-driving gains are ``10.0 * max_a / max_v`` and
  ``10.0 * max_a / (-min_v)`` (the older commit above has 2.0 everywhere).
* ``gym/f110_gym/envs/base_classes.py``: ``RaceCar.update_pose`` of v0.2.1 with
  ``integrator=Integrator.RK4`` (steering delay buffer of size 2, ``pid`` once per
  step, RK4 with the constraints inside ``vehicle_dynamics_st``, yaw bounded to
  [0, 2π)). The RK4 stage order matches ``RK4Integrator.integrate`` in
  ``gym/f110_gym/envs/integrator.py`` (commit 19df1715702ad6cb5bd037bd92b00de3cbd75b59).

Numba decorators are dropped (plain Python floats/numpy), nothing else is changed
on purpose. The scan, collision and env code are not needed here.
"""
from __future__ import annotations

import numpy as np

GYM_PARAMS = {
    "mu": 1.0489, "C_Sf": 4.718, "C_Sr": 5.4562, "lf": 0.15875, "lr": 0.17145, "h": 0.074,
    "m": 3.74, "I": 0.04712, "s_min": -0.4189, "s_max": 0.4189, "sv_min": -3.2, "sv_max": 3.2,
    "v_switch": 7.319, "a_max": 9.51, "v_min": -5.0, "v_max": 20.0, "width": 0.31, "length": 0.58,
}
"""``F110Env``'s default ``params`` dict."""


def accl_constraints(vel, accl, v_switch, a_max, v_min, v_max):
    # positive accl limit
    if vel > v_switch:
        pos_limit = a_max * v_switch / vel
    else:
        pos_limit = a_max

    # accl limit reached?
    if (vel <= v_min and accl <= 0) or (vel >= v_max and accl >= 0):
        accl = 0.
    elif accl <= -a_max:
        accl = -a_max
    elif accl >= pos_limit:
        accl = pos_limit

    return accl


def steering_constraint(steering_angle, steering_velocity, s_min, s_max, sv_min, sv_max):
    # constraint steering velocity
    if (steering_angle <= s_min and steering_velocity <= 0) or (steering_angle >= s_max and steering_velocity >= 0):
        steering_velocity = 0.
    elif steering_velocity <= sv_min:
        steering_velocity = sv_min
    elif steering_velocity >= sv_max:
        steering_velocity = sv_max

    return steering_velocity


def vehicle_dynamics_ks(x, u_init, mu, C_Sf, C_Sr, lf, lr, h, m, I, s_min, s_max, sv_min, sv_max, v_switch, a_max, v_min, v_max):  # noqa: E741,E501
    # wheelbase
    lwb = lf + lr

    # constraints
    u = np.array([steering_constraint(x[2], u_init[0], s_min, s_max, sv_min, sv_max),
                  accl_constraints(x[3], u_init[1], v_switch, a_max, v_min, v_max)])

    # system dynamics
    f = np.array([x[3] * np.cos(x[4]),
                  x[3] * np.sin(x[4]),
                  u[0],
                  u[1],
                  x[3] / lwb * np.tan(x[2])])
    return f


def vehicle_dynamics_st(x, u_init, mu, C_Sf, C_Sr, lf, lr, h, m, I, s_min, s_max, sv_min, sv_max, v_switch, a_max, v_min, v_max):  # noqa: E741,E501
    # gravity constant m/s^2
    g = 9.81

    # constraints
    u = np.array([steering_constraint(x[2], u_init[0], s_min, s_max, sv_min, sv_max),
                  accl_constraints(x[3], u_init[1], v_switch, a_max, v_min, v_max)])

    # switch to kinematic model for small velocities
    if abs(x[3]) < 0.5:
        # wheelbase
        lwb = lf + lr

        # system dynamics
        x_ks = x[0:5]
        f_ks = vehicle_dynamics_ks(x_ks, u, mu, C_Sf, C_Sr, lf, lr, h, m, I, s_min, s_max, sv_min, sv_max, v_switch, a_max, v_min, v_max)  # noqa: E501
        f = np.hstack((f_ks, np.array([u[1] / lwb * np.tan(x[2]) + x[3] / (lwb * np.cos(x[2]) ** 2) * u[0],
                                       0])))

    else:
        # system dynamics
        f = np.array([x[3] * np.cos(x[6] + x[4]),
                      x[3] * np.sin(x[6] + x[4]),
                      u[0],
                      u[1],
                      x[5],
                      -mu * m / (x[3] * I * (lr + lf)) * (lf ** 2 * C_Sf * (g * lr - u[1] * h) + lr ** 2 * C_Sr * (g * lf + u[1] * h)) * x[5]  # noqa: E501
                      + mu * m / (I * (lr + lf)) * (lr * C_Sr * (g * lf + u[1] * h) - lf * C_Sf * (g * lr - u[1] * h)) * x[6]  # noqa: E501
                      + mu * m / (I * (lr + lf)) * lf * C_Sf * (g * lr - u[1] * h) * x[2],
                      (mu / (x[3] ** 2 * (lr + lf)) * (C_Sr * (g * lf + u[1] * h) * lr - C_Sf * (g * lr - u[1] * h) * lf) - 1) * x[5]  # noqa: E501
                      - mu / (x[3] * (lr + lf)) * (C_Sr * (g * lf + u[1] * h) + C_Sf * (g * lr - u[1] * h)) * x[6]
                      + mu / (x[3] * (lr + lf)) * (C_Sf * (g * lr - u[1] * h)) * x[2]])

    return f


def pid(speed, steer, current_speed, current_steer, max_sv, max_a, max_v, min_v):
    # steering
    steer_diff = steer - current_steer
    if np.fabs(steer_diff) > 1e-4:
        sv = (steer_diff / np.fabs(steer_diff)) * max_sv
    else:
        sv = 0.0

    # accl
    vel_diff = speed - current_speed
    # currently forward
    if current_speed > 0.:
        if (vel_diff > 0):
            # accelerate
            kp = 10.0 * max_a / max_v
            accl = kp * vel_diff
        else:
            # braking
            kp = 10.0 * max_a / (-min_v)
            accl = kp * vel_diff
    # currently backwards
    else:
        if (vel_diff > 0):
            # braking
            kp = 2.0 * max_a / max_v
            accl = kp * vel_diff
        else:
            # accelerating
            kp = 2.0 * max_a / (-min_v)
            accl = kp * vel_diff

    return accl, sv


class RaceCar:
    """The physics part of the gym's ``RaceCar`` (RK4 integrator)."""

    def __init__(self, params=None, time_step=0.01):
        self.params = dict(GYM_PARAMS if params is None else params)
        self.time_step = time_step
        # state is [x, y, steer_angle, vel, yaw_angle, yaw_rate, slip_angle]
        self.state = np.zeros((7, ))
        # steering delay buffer
        self.steer_buffer = np.empty((0, ))
        self.steer_buffer_size = 2

    def reset(self, pose):
        self.state = np.zeros((7, ))
        self.state[0:2] = pose[0:2]
        self.state[4] = pose[2]
        self.steer_buffer = np.empty((0, ))

    def _f(self, x, u):
        p = self.params
        return vehicle_dynamics_st(x, u, p['mu'], p['C_Sf'], p['C_Sr'], p['lf'], p['lr'], p['h'], p['m'], p['I'],
                                   p['s_min'], p['s_max'], p['sv_min'], p['sv_max'], p['v_switch'], p['a_max'],
                                   p['v_min'], p['v_max'])

    def update_pose(self, raw_steer, vel):
        # steering delay
        steer = 0.
        if self.steer_buffer.shape[0] < self.steer_buffer_size:
            steer = 0.
            self.steer_buffer = np.append(raw_steer, self.steer_buffer)
        else:
            steer = self.steer_buffer[-1]
            self.steer_buffer = self.steer_buffer[:-1]
            self.steer_buffer = np.append(raw_steer, self.steer_buffer)

        # steering angle velocity input to steering velocity acceleration input
        accl, sv = pid(vel, steer, self.state[3], self.state[2], self.params['sv_max'], self.params['a_max'],
                       self.params['v_max'], self.params['v_min'])

        # RK4 integration
        k1 = self._f(self.state, np.array([sv, accl]))
        k2_state = self.state + self.time_step * (k1 / 2)
        k2 = self._f(k2_state, np.array([sv, accl]))
        k3_state = self.state + self.time_step * (k2 / 2)
        k3 = self._f(k3_state, np.array([sv, accl]))
        k4_state = self.state + self.time_step * k3
        k4 = self._f(k4_state, np.array([sv, accl]))

        # dynamics integration
        self.state = self.state + self.time_step * (1 / 6) * (k1 + 2 * k2 + 2 * k3 + k4)

        # bound yaw angle
        if self.state[4] > 2 * np.pi:
            self.state[4] = self.state[4] - 2 * np.pi
        elif self.state[4] < 0:
            self.state[4] = self.state[4] + 2 * np.pi
