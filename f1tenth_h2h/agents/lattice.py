"""The map-based lattice-planner expert that records the demonstrations (paper §III-B).

Every control step the planner samples candidate local trajectories around the
*center* reference line, one per (lateral offset, speed scale) pair, drops the
dynamically infeasible ones, and drives the cheapest with Pure Pursuit.

**The paper's part** (SPEC §5 "Lattice expert"): the cost, minimised over candidates,

``J = (1/N)·Σ_i (1 − v_i/v_max) + λ_c · max_i [max(0, 1 − d_i/d_c)]²``

with ``N = 6`` points 0.1 s apart, ``v_max = 7.5`` m/s, ``d_c = 0.5`` m, ``λ_c = 5``,
``d_i`` the distance from point ``i`` to the nearest LiDAR return (every beam whose
range is below ``range_max``; walls count, as they do in the scan), speed scales
0.1…1.0 in 19 steps of the line's speed profile, Pure Pursuit tracking.

**Design choices** (the paper leaves them open; the measurements behind them are in
``docs/results.md``, "Lattice planner tuning history"):

* Offsets: 11 over ±0.75 m (the authors' release uses ±1.25 m on wider tracks).
  Our tracks are 2.2 m wide: a car (half width 0.155 m) at 0.75 m keeps ~0.2 m to
  the wall, and the wall term of ``J`` already makes offsets past ~0.6 m costly.
* Lateral motion is a quintic ``d(Δs)`` in *arc length* to ``(offset, 0, 0)`` over
  ``L = clip(T_lat·v, L_min, L_max)`` metres (Frenet-optimal-trajectory style, the
  "low speed" form): unlike ``d(t)`` its geometry stays finite at a standing start,
  so the curvature check means something at every speed. ``T_lat = 1.5`` s,
  ``L ∈ [3, 10]`` m: a quintic over ``L`` peaks at ``1.875·Δd/L`` heading, so a
  0.6 m move asks ≤ 0.38 rad of heading, which Pure Pursuit can unwind before the car
  overshoots the offset. It starts from the previous plan's ``(d, d', d'')`` at the
  car's ``s`` (Werling-style continuity); from the measured ``d`` with zero slope after
  a reset or when the car is > 0.8 m off its plan. Starting from the measured state
  instead makes Pure Pursuit chase its own tracking error (the car drifts wide in corners).
* Tracking: Pure Pursuit on the chosen path with lookahead ``0.5 + 0.1·v`` m capped
  at 1.5 m (shorter than the opponent's, which cuts corners by up to 0.66 m), divided
  by ``1 + c·max|κ_path|`` (``c = 3`` m, never below 0.5 m) with ``κ_path`` the plan's
  curvature at 5 points within the lookahead: a long lookahead on a bend or a lateral
  move cuts inside the plan and leaves heading error that overshoots the offset at
  6–7 m/s.
* Longitudinal: from the current speed, each 0.1 s step moves toward
  ``scale × profile(s)`` by at most the profile's own acceleration/braking limits
  (5 / 7 m/s²); the car advances ``v·dt`` along the candidate path.
* Feasibility: path curvature (Werling's Frenet formula) ≤ ``tan(0.4189)/0.33``
  ≈ 1.35 1/m along the transition; ``v_i²·|κ_i| ≤ a_lat`` at the cost points
  (default μg, the limit the speed profile is built with, plus 10 %); the car's
  edge (half width + 0.05 m) stays inside the nominal track corridor. If nothing is
  feasible (a state already outside the limits) the cheapest candidate overall is
  taken and counted in ``infeasible_steps``.
* Ties: ``J`` is compared after adding ``2e-3·|offset| + 1e-3·|offset − last|``
  (m⁻¹), far below one speed step of the cost. It breaks exact ties only: back to
  the reference line when the way is clear (as the paper's expert does), and no
  left/right flip-flop around a centred obstacle.
* The commanded speed is ``scale × profile(s)`` at the car, so with a clear track the
  expert is exactly Pure Pursuit on the center line at the full profile.

As in the paper the planner treats the scan as static ("forward-only"): a car
alongside is not predicted, so the expert may cut back in early and sideswipe. No
opponent model or extra rule is added.

**Our teacher** (options, off by default so ``make_agent("lattice")`` stays the paper's):

* ``keep_pace = ρ``: each cost point's clearance is also taken as if what the car sees
  kept ``ρ`` of its speed, and the worse of the two counts. A car alongside then blocks a
  lateral move toward it until it is behind, which removes the early cut-back.
* ``side_bias``: a cost per metre of offset to the right, far below a speed step, so
  near-ties (a centred car ahead on a straight) are passed on the left every time. The
  paper's expert breaks them by rounding noise, a coin flip a student cannot learn and
  averages into a timid middle.
* ``car_clearance``: the clearance for returns off the map's walls (another car), with
  the walls kept at the paper's ``d_c``. The student copies the pass with some lateral
  error; a teacher with more room from the car leaves room for it.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numba import njit

from f1tenth_h2h.agents.base import HALF_WIDTH, SPEED_MAX, STEER_LIMIT, WHEELBASE, resolve_reference
from f1tenth_h2h.observations import scan_angles
from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.limits import G, MU, PAPER_V_MAX

if TYPE_CHECKING:
    from f1tenth_h2h.track.reference import ReferenceLine
    from f1tenth_h2h.track.track import Track

N_POINTS = 6
"""Cost points per candidate (paper)."""
POINT_DT = 0.1
"""Seconds between cost points (paper)."""
D_C = 0.5
"""Clearance below which a point is penalised, m (paper)."""
LAMBDA_C = 5.0
"""Weight of the clearance term (paper)."""
DEFAULT_OFFSETS = tuple(np.round(np.linspace(-0.75, 0.75, 11), 6))
"""Target lateral offsets from the center line, m (left positive)."""
DEFAULT_SPEED_SCALES = tuple(np.round(np.linspace(0.1, 1.0, 19), 6))
"""Terminal speed as a fraction of the line's profile (authors' release)."""

_HINT_WINDOW = 2.0  # m searched around last step's s (a car moves < 0.5 m per step)
_LOST = 1.5  # m off the line after a windowed search → global search (e.g. a world reset)
_GEOM_SAMPLES = 10  # curvature/corridor samples along the lateral transition
# table columns
_X, _Y, _NX, _NY, _KAPPA, _SPEED, _ROOM_L, _ROOM_R = range(8)


class PlannerParams(NamedTuple):
    """The scalars of one planner, as the numba kernels read them (all floats: numba takes
    a NamedTuple of one type as a plain value)."""

    v_max: float
    """Speed normalising the progress term, m/s (paper: 7.5)."""
    d_c: float
    """Clearance below which a cost point is penalised, m."""
    lambda_c: float
    """Weight of the clearance term."""
    dt: float
    """Seconds between cost points."""
    lateral_time: float
    """``T_lat``, s: the lateral transition is ``clip(T_lat·v, lateral_min, lateral_max)`` long."""
    lateral_min: float
    """Shortest lateral transition, m."""
    lateral_max: float
    """Longest lateral transition, m."""
    accel: float
    """Acceleration limit of the speed projection, m/s²."""
    brake: float
    """Braking limit of the speed projection, m/s²."""
    kappa_max: float
    """Largest feasible path curvature, 1/m (``tan(steer limit) / wheelbase``)."""
    a_lat: float
    """Lateral acceleration limit at the cost points, m/s²."""
    edge: float
    """Car half width plus edge margin, m: kept inside the track corridor."""
    range_max: float
    """LiDAR range; returns at or beyond it are no obstacle, m."""
    lookahead_min: float
    """Pure Pursuit lookahead at rest (and its floor), m."""
    lookahead_gain: float
    """Lookahead growth with speed, s."""
    lookahead_max: float
    """Lookahead cap, m."""
    wheelbase: float
    """Wheelbase Pure Pursuit steers with, m."""
    steer_limit: float
    """Steering command limit, rad."""
    tie_centre: float
    """Tie-break cost per metre of offset, 1/m."""
    tie_switch: float
    """Tie-break cost per metre of offset change from the last choice, 1/m."""
    speed_cap: float
    """Top speed command, m/s."""
    reinit: float
    """Distance off the previous plan beyond which planning restarts from the measured offset, m."""
    lookahead_curvature: float
    """``c`` in ``ld / (1 + c·max|κ_path|)``, m."""
    side_bias: float
    """Cost per metre of offset to the right of the line."""
    keep_pace: float
    """``ρ``: clearance also taken as if what the car sees kept this share of its speed."""
    car_clearance: float
    """Clearance for returns off the map's walls (another car), m; 0 = ``d_c`` for every return."""
    wall_tolerance: float
    """A return within this distance of the map's walls is a wall, m."""


def lattice_cost(speeds: np.ndarray, clearances: np.ndarray, *, v_max: float = PAPER_V_MAX,
                 d_c: float = D_C, lambda_c: float = LAMBDA_C) -> np.ndarray:
    """The paper's cost ``J`` of candidates, numpy reference of what the planner computes.

    Args:
        speeds: ``(..., N)`` projected speeds ``v_i`` at the cost points, m/s.
        clearances: ``(..., N)`` distance ``d_i`` from each point to the nearest obstacle, m.

    Returns:
        ``(...)`` ``mean(1 − v_i/v_max) + λ_c·max_i max(0, 1 − d_i/d_c)²``.
    """
    v = np.asarray(speeds, dtype=float)
    d = np.asarray(clearances, dtype=float)
    progress = np.mean(1.0 - v / v_max, axis=-1)
    return progress + lambda_c * np.max(np.maximum(0.0, 1.0 - d / d_c) ** 2, axis=-1)


# --- numba kernels -----------------------------------------------------------------------
@njit(cache=True)
def _row(table, ds, s):
    """Row ``x, y, nx, ny, κ, v, room_l, room_r`` of the periodic ``table`` at arc length ``s`` (linear)."""
    n = table.shape[0]
    u = s / ds
    fi = math.floor(u)
    t = u - fi
    i0 = int(fi) % n
    i1 = (i0 + 1) % n
    r = 1.0 - t
    return (table[i0, 0] * r + table[i1, 0] * t, table[i0, 1] * r + table[i1, 1] * t,
            table[i0, 2] * r + table[i1, 2] * t, table[i0, 3] * r + table[i1, 3] * t,
            table[i0, 4] * r + table[i1, 4] * t, table[i0, 5] * r + table[i1, 5] * t,
            table[i0, 6] * r + table[i1, 6] * t, table[i0, 7] * r + table[i1, 7] * t)


@njit(cache=True)
def _lateral(x, d0, big_d1, big_d2, d_target):
    """Quintic ``d(x)``, ``x ∈ [0, 1]``, from ``(d0, D1, D2)`` to ``(d_target, 0, 0)``, with its x-derivatives.

    ``D1``, ``D2`` are the start derivatives with respect to ``x`` (``L·d'``, ``L²·d''``);
    past ``x = 1`` the path stays at ``d_target``.
    """
    if x >= 1.0:
        return d_target, 0.0, 0.0
    b = d_target - d0 - big_d1 - 0.5 * big_d2
    c1 = -big_d1 - big_d2
    c2 = -big_d2
    a3 = 10.0 * b - 4.0 * c1 + 0.5 * c2
    a4 = -15.0 * b + 7.0 * c1 - c2
    a5 = 6.0 * b - 3.0 * c1 + 0.5 * c2
    a2 = 0.5 * big_d2
    x2 = x * x
    d = d0 + x * (big_d1 + x * (a2 + x * (a3 + x * (a4 + x * a5))))
    d1 = big_d1 + x * (2.0 * a2 + x * (3.0 * a3 + x * (4.0 * a4 + 5.0 * x * a5)))
    d2 = 2.0 * a2 + x * (6.0 * a3 + x * (12.0 * a4 + 20.0 * x * a5))
    return d, d1, d2


@njit(cache=True)
def _path_curvature(kr, d, dp, dpp):
    """Curvature of a path ``d(s)`` beside a line of curvature ``kr`` (Werling, κ_r' ≈ 0)."""
    q = 1.0 - kr * d
    if q < 1e-3:
        return 1e6
    tan_t = dp / q
    cos_t = q / math.sqrt(q * q + dp * dp)
    return ((dpp + kr * dp * tan_t) * cos_t * cos_t / q + kr) * cos_t / q


@njit(cache=True)
def _bin_obstacles(scan, cos_a, sin_a, x, y, yaw, rmax, reach, cell, g, want, walls, res, mx, my, tol):
    """World points of the returns within ``reach``, counting-sorted into a ``g × g`` grid around the car.

    ``want`` 0 keeps every return; 1 only those within ``tol`` of the map's walls (``walls``:
    distance to the nearest wall per map cell, ``res`` m a cell, bottom-left corner at
    ``(mx, my)``); 2 only those farther off the walls, i.e. another car.
    """
    n = scan.shape[0]
    cy_ = math.cos(yaw)
    sy_ = math.sin(yaw)
    px = np.empty(n)
    py = np.empty(n)
    pc = np.empty(n, np.int64)
    m = 0
    half = 0.5 * g * cell
    rows, cols = walls.shape
    for b in range(n):
        r = scan[b]
        if not (r < rmax) or r > reach:
            continue
        ca = cos_a[b] * cy_ - sin_a[b] * sy_
        sa = sin_a[b] * cy_ + cos_a[b] * sy_
        lx = r * ca
        ly = r * sa
        ix = int(math.floor((lx + half) / cell))
        iy = int(math.floor((ly + half) / cell))
        if ix < 0 or iy < 0 or ix >= g or iy >= g:
            continue
        if want > 0:
            fc = math.floor((x + lx - mx) / res)
            fr = math.floor((y + ly - my) / res)
            off_wall = 0.0 <= fr < rows and 0.0 <= fc < cols and walls[int(fr), int(fc)] > tol
            if off_wall != (want == 2):
                continue
        px[m] = x + lx
        py[m] = y + ly
        pc[m] = iy * g + ix
        m += 1
    start = np.zeros(g * g + 1, np.int64)
    for k in range(m):
        start[pc[k] + 1] += 1
    for c in range(g * g):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    ox = np.empty(m)
    oy = np.empty(m)
    for k in range(m):
        j = fill[pc[k]]
        ox[j] = px[k]
        oy[j] = py[k]
        fill[pc[k]] += 1
    return ox, oy, start


@njit(cache=True)
def _clearance2(qx, qy, x, y, ox, oy, start, cell, g, best):
    """Squared distance from world point ``q`` to the nearest binned obstacle, or ``best`` if none is closer.

    With ``best ≤ cell²`` the 3 × 3 cells around ``q`` hold every candidate.
    """
    half = 0.5 * g * cell
    ix = int(math.floor((qx - x + half) / cell))
    iy = int(math.floor((qy - y + half) / cell))
    for jy in range(max(iy - 1, 0), min(iy + 2, g)):
        for jx in range(max(ix - 1, 0), min(ix + 2, g)):
            c = jy * g + jx
            for k in range(start[c], start[c + 1]):
                dx = ox[k] - qx
                dy = oy[k] - qy
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best = d2
    return best


@njit(cache=True)
def _plan(table, ds, length, offsets, scales, p, x, y, yaw, v0, s0, d0, last, prev, scan, cos_a, sin_a,
          walls, wall_res, wall_x, wall_y, n_points, speed_term, clear_term, feasible):
    """Plan one car: fill the ``(O, S)`` cost terms and feasibility; return the action and choice."""
    n_off = offsets.shape[0]
    n_sc = scales.shape[0]
    v0 = max(v0, 0.0)
    dt = p.dt
    d_c = p.d_c
    pace = p.keep_pace
    vmax = p.v_max
    row0 = _row(table, ds, s0)
    # start from the previous plan at this s (Werling-style continuity: Pure Pursuit, not the
    # plan, absorbs the tracking error); from the measured d with zero slope after a reset,
    # past the old plan's end, or when the car is more than `p.reinit` off it
    dp0 = 0.0
    dpp0 = 0.0
    if prev[1] > 0.0:
        u = ((s0 - prev[0]) % length) / prev[1]
        dq, dq1, dq2 = _lateral(min(u, 1.0), prev[2], prev[3], prev[4], prev[5])
        if u < 2.0 and abs(dq - d0) < p.reinit:
            d0 = dq
            dp0 = dq1 / prev[1]
            dpp0 = dq2 / (prev[1] * prev[1])
    lat_len = min(max(p.lateral_time * v0, p.lateral_min), p.lateral_max)
    big_d1 = dp0 * lat_len
    big_d2 = dpp0 * lat_len * lat_len
    # obstacles: every point any candidate reaches lies within `reach - clearance` of the car;
    # with a car clearance the returns off the map's walls are binned apart, on cells of their own
    car_c = p.car_clearance
    split = car_c > 0.0
    vtop = max(v0, p.speed_cap)
    reach = vtop * dt * n_points + 2.0 + max(d_c, car_c)
    g = int(math.ceil(2.0 * reach / d_c)) + 2
    ox, oy, start = _bin_obstacles(scan, cos_a, sin_a, x, y, yaw, p.range_max, reach, d_c, g, 1 if split else 0,
                                   walls, wall_res, wall_x, wall_y, p.wall_tolerance)
    if split:
        gc = int(math.ceil(2.0 * reach / car_c)) + 2
        cx, cy, cstart = _bin_obstacles(scan, cos_a, sin_a, x, y, yaw, p.range_max, reach, car_c, gc, 2,
                                        walls, wall_res, wall_x, wall_y, p.wall_tolerance)
    else:
        gc = 1
        cx = np.empty(0)
        cy = np.empty(0)
        cstart = np.zeros(2, np.int64)
    # geometric checks per offset along the transition
    geo_ok = np.ones(n_off, np.bool_)
    for j in range(n_off):
        goal = offsets[j]
        for m in range(1, _GEOM_SAMPLES + 1):
            xs = m / _GEOM_SAMPLES
            d, d1, d2 = _lateral(xs, d0, big_d1, big_d2, goal)
            row = _row(table, ds, s0 + xs * lat_len)
            kap = _path_curvature(row[_KAPPA], d, d1 / lat_len, d2 / (lat_len * lat_len))
            if abs(kap) > p.kappa_max or d + p.edge > row[_ROOM_L] or -d + p.edge > row[_ROOM_R]:
                geo_ok[j] = False
                break
    best = 1e300
    best_any = 1e300
    bj, bk, aj, ak = -1, -1, 0, 0
    for k in range(n_sc):
        for j in range(n_off):
            goal = offsets[j]
            v = v0
            sd = 0.0
            acc = 0.0
            dmin2 = d_c * d_c
            cmin2 = car_c * car_c
            ok = geo_ok[j]
            row = row0
            d = d0
            d1 = big_d1
            for i in range(n_points):
                target = scales[k] * row[_SPEED]
                v = v + min(max(target - v, -p.brake * dt), p.accel * dt)
                q = 1.0 - row[_KAPPA] * d
                dp = d1 / lat_len
                sd += v * dt / math.sqrt(max(q * q + dp * dp, 1e-6))  # path length → reference arc length
                acc += 1.0 - v / vmax
                row = _row(table, ds, s0 + sd)
                d, d1, d2 = _lateral(sd / lat_len, d0, big_d1, big_d2, goal)
                qx = row[_X] + row[_NX] * d
                qy = row[_Y] + row[_NY] * d
                dmin2 = min(dmin2, _clearance2(qx, qy, x, y, ox, oy, start, d_c, g, dmin2))
                if split:
                    cmin2 = min(cmin2, _clearance2(qx, qy, x, y, cx, cy, cstart, car_c, gc, cmin2))
                if pace > 0.0:  # the same lateral move if what is beside the car kept `pace` of its speed
                    rp = _row(table, ds, s0 + (1.0 - pace) * sd)
                    px_ = rp[_X] + rp[_NX] * d
                    py_ = rp[_Y] + rp[_NY] * d
                    dmin2 = min(dmin2, _clearance2(px_, py_, x, y, ox, oy, start, d_c, g, dmin2))
                    if split:
                        cmin2 = min(cmin2, _clearance2(px_, py_, x, y, cx, cy, cstart, car_c, gc, cmin2))
                if ok:
                    kap = _path_curvature(row[_KAPPA], d, d1 / lat_len, d2 / (lat_len * lat_len))
                    if (v * v * abs(kap) > p.a_lat or abs(kap) > p.kappa_max
                            or d + p.edge > row[_ROOM_L] or -d + p.edge > row[_ROOM_R]):
                        ok = False
            pen = max(0.0, 1.0 - math.sqrt(dmin2) / d_c)
            if split:
                pen = max(pen, 1.0 - math.sqrt(cmin2) / car_c)
            speed_term[j, k] = acc / n_points
            clear_term[j, k] = p.lambda_c * pen * pen
            feasible[j, k] = ok
            key = (speed_term[j, k] + clear_term[j, k] + p.tie_centre * abs(offsets[j])
                   + p.tie_switch * abs(offsets[j] - last) + p.side_bias * max(0.0, -offsets[j]))
            if ok and key < best:
                best, bj, bk = key, j, k
            if key < best_any:
                best_any, aj, ak = key, j, k
    fallback = bj < 0
    if fallback:
        bj, bk = aj, ak
    # Pure Pursuit on the chosen path; the lookahead shrinks with the path's peak |κ| within it
    ld = min(max(p.lookahead_min + p.lookahead_gain * v0, p.lookahead_min), p.lookahead_max)
    kmax = 0.0
    for m in range(1, 6):
        xs = m * ld / 5.0
        dq, dq1, dq2 = _lateral(xs / lat_len, d0, big_d1, big_d2, offsets[bj])
        rq = _row(table, ds, s0 + xs)
        kmax = max(kmax, abs(_path_curvature(rq[_KAPPA], dq, dq1 / lat_len, dq2 / (lat_len * lat_len))))
    ld = max(p.lookahead_min, ld / (1.0 + p.lookahead_curvature * kmax))
    d, _, _ = _lateral(ld / lat_len, d0, big_d1, big_d2, offsets[bj])
    row = _row(table, ds, s0 + ld)
    gx = row[_X] + row[_NX] * d - x
    gy = row[_Y] + row[_NY] * d - y
    alpha = math.atan2(gy, gx) - yaw
    dist = max(math.hypot(gx, gy), 1e-6)
    steer = math.atan(2.0 * p.wheelbase * math.sin(alpha) / dist)
    steer = min(max(steer, -p.steer_limit), p.steer_limit)
    speed = min(scales[bk] * row0[_SPEED], p.speed_cap)
    prev[0] = s0
    prev[1] = lat_len
    prev[2] = d0
    prev[3] = big_d1
    prev[4] = big_d2
    prev[5] = offsets[bj]
    return steer, speed, bj, bk, fallback


@njit(cache=True)
def _plan_batch(table, ds, length, offsets, scales, p, pose, v0, s0, d0, last, prev, scans, cos_a, sin_a,
                walls, wall_res, wall_x, wall_y, n_points, speed_term, clear_term, feasible, out, choice, fallback):
    for w in range(pose.shape[0]):
        steer, speed, bj, bk, fb = _plan(table, ds, length, offsets, scales, p, pose[w, 0], pose[w, 1],
                                         pose[w, 2], v0[w], s0[w], d0[w], last[w], prev[w], scans[w], cos_a, sin_a,
                                         walls, wall_res, wall_x, wall_y, n_points, speed_term[w], clear_term[w],
                                         feasible[w])
        out[w, 0] = steer
        out[w, 1] = speed
        choice[w, 0] = bj
        choice[w, 1] = bk
        fallback[w] = fb


# --- the agent ---------------------------------------------------------------------------
def _reprofiled(reference: Any, v_max: float, brake: float) -> Any:
    """``reference`` with its speed profile recomputed under the cap ``v_max`` and braking limit ``brake``."""
    from f1tenth_h2h.track.reference import ReferenceLine, lap_time, speed_profile

    curve = reference.curve
    speed = speed_profile(curve.curvature, curve.ds, v_max=v_max, a_brake=brake)
    return ReferenceLine(getattr(reference, "name", "line"), float(getattr(reference, "fraction", 0.5)), curve,
                         speed, lap_time(speed, curve.ds))


def _reference_table(reference: Any, track: "Track | None", corridor: float) -> np.ndarray:
    """``(K, 8)`` per-sample ``x, y, nx, ny, κ, v_profile, room_left, room_right`` of the line."""
    curve = reference.curve
    speed = np.asarray(reference.speed_at(curve.s), dtype=float)
    if track is not None:
        s_c, d_c = track.centerline.project(curve.xy)
        wl, wr = track.widths_at(s_c)
        room_l, room_r = wl - d_c, wr + d_c
    else:
        room_l = room_r = np.full(len(curve.s), float(corridor))
    table = np.column_stack([curve.xy, curve.normal, curve.curvature, speed, room_l, room_r])
    return np.ascontiguousarray(table, dtype=np.float64)


class LatticePlanner:
    """The paper's lattice-planner expert; see the module docstring for the method.

    Args:
        track: a :class:`~f1tenth_h2h.track.track.Track`; its ``line`` reference line
            is followed and its widths bound the corridor.
        line: reference line name (the paper uses ``"center"``).
        lidar: the ``LidarConfig`` (beam layout and ``range_max``); a scan with fewer
            beams than ``lidar.n_beams`` is read as its beam view (every k-th beam).
        offsets: target lateral offsets, m (left positive).
        speed_scales: terminal speed as fractions of the profile (≤ 1 follows the paper).
        lateral_time: ``T_lat``, s; the transition length is ``clip(T_lat·v, L_min, L_max)``.
        lateral_length: ``(L_min, L_max)`` of the transition, m.
        a_lat: lateral acceleration limit, m/s² (default 1.1·μg).
        accel, brake: longitudinal limits of the speed projection, m/s².
        wheelbase: m; with ``STEER_LIMIT`` it sets the curvature limit.
        edge_margin: kept between the car's side and the nominal track edge, m.
        half_width: car half width, m.
        lookahead: Pure Pursuit ``(min m, gain s, max m)`` on the chosen path.
        lookahead_curvature: ``c`` (m) in ``ld / (1 + c·max|κ_path|)``, the lookahead's
            shrink on curved stretches of the plan (0 keeps the constant lookahead).
        speed_cap: top speed command, m/s.
        reference: a ready reference line instead of ``track`` + ``line``; the
            corridor is then ``±corridor`` metres.
        corridor: half width of the corridor without a track, m.
        side_bias: cost per metre of offset to the right of the line (0 = the paper's
            symmetric cost). A small bias turns near-ties between passing left and right
            into "pass left", so the choice is a function of what the car sees and a
            student can learn it (MSE regression averages a coin flip into the middle).
        keep_pace: ``ρ`` in [0, 1]. Besides the paper's static scan, each cost point's
            clearance is also measured as if what the car sees kept ``ρ`` of the car's own
            speed (the point is queried ``(1 − ρ)·Δs`` ahead instead of ``Δs``); the worse of
            the two counts. With ``ρ > 0`` a car alongside blocks a lateral move toward it,
            so the planner does not cut back before it is clear (0 = the paper's expert).
        clearance: ``d_c``, m: a cost point nearer than this to a return is penalised (0.5 =
            the paper's).
        car_clearance: m, or None. The clearance ``d_c`` for the returns that lie off the
            map's walls (another car, as the track's occupancy map tells them apart); the
            walls keep ``clearance``. A student copies its teacher's pass with some
            lateral error, so a teacher that keeps more room from the car leaves that error
            room; one clearance for both would also hold it off the walls of a 2.2 m track,
            where it stops passing. Needs ``track`` (None = ``clearance`` for every return).
        profile_v_max, profile_brake: m/s and m/s². The cap and the braking limit of the
            reference line's speed profile, which the planner's speeds scale (7.5 and None,
            i.e. 7 m/s², are the paper's: the line's own profile). A higher cap makes a
            faster teacher on the straights while corners keep their friction limit; from
            above 7.5 m/s, braking at 7 m/s² into a bend unsettles the car (the laps spin
            out), so a faster profile needs a gentler one. The cost's ``v_max`` stays the
            paper's, so speed and clearance trade as in the paper.
        wall_tolerance: m. A return within this distance of the map's walls is a wall.
        replan_gap: m. A new plan continues the previous one unless the car is more than
            this far off it; then it starts from the car's measured offset. A teacher that
            labels (or takes over from) a student's driving is far off its own plan, and at
            racing speed Pure Pursuit's turn back onto a plan 0.5 m away is a slide into the
            wall; a smaller gap re-plans from where the car is (0.8 = the paper's expert).

    Attributes:
        last_plan: details of the latest call (offsets, speed scales, ``speed_term``,
            ``clear_term``, ``feasible`` of shape ``(K, O, S)``, ``choice (K, 2)``).
        infeasible_steps: car-steps where no candidate was feasible.
    """

    batched = True
    name = "lattice"

    def __init__(
        self,
        track: "Track | None" = None,
        *,
        line: str = "center",
        lidar: Any = None,
        offsets: tuple[float, ...] = DEFAULT_OFFSETS,
        speed_scales: tuple[float, ...] = DEFAULT_SPEED_SCALES,
        lateral_time: float = 1.5,
        lateral_length: tuple[float, float] = (3.0, 10.0),
        a_lat: float | None = None,
        accel: float | None = None,
        brake: float | None = None,
        wheelbase: float = WHEELBASE,
        edge_margin: float = 0.05,
        half_width: float = HALF_WIDTH,
        lookahead: tuple[float, float, float] = (0.5, 0.1, 1.5),
        speed_cap: float | None = None,
        reference: "ReferenceLine | Any | None" = None,
        corridor: float = 1.1,
        lookahead_curvature: float = 3.0,
        side_bias: float = 0.0,
        keep_pace: float = 0.0,
        clearance: float = D_C,
        car_clearance: float | None = None,
        wall_tolerance: float = 0.15,
        replan_gap: float = 0.8,
        profile_v_max: float = PAPER_V_MAX,
        profile_brake: float | None = None,
    ) -> None:
        from f1tenth_h2h.track.reference import A_ACCEL, A_BRAKE

        reference = resolve_reference(track, line, reference, "LatticePlanner")
        if not (math.isfinite(profile_v_max) and 0 < profile_v_max <= SPEED_MAX):
            raise AgentError(f"LatticePlanner profile_v_max must lie in (0, {SPEED_MAX}] m/s, "
                             f"got {profile_v_max!r}")
        if profile_brake is not None and not (math.isfinite(profile_brake) and profile_brake > 0):
            raise AgentError(f"LatticePlanner profile_brake must be a positive number or None, got {profile_brake!r}")
        if profile_v_max != PAPER_V_MAX or profile_brake is not None:
            reference = _reprofiled(reference, profile_v_max, A_BRAKE if profile_brake is None else profile_brake)
        self.offsets = np.ascontiguousarray(offsets, dtype=np.float64).reshape(-1)
        self.speed_scales = np.ascontiguousarray(speed_scales, dtype=np.float64).reshape(-1)
        if self.offsets.size == 0 or not np.isfinite(self.offsets).all():
            raise AgentError(f"LatticePlanner offsets must be a non-empty list of finite metres, got {offsets!r}")
        if self.speed_scales.size == 0 or not ((self.speed_scales > 0) & (self.speed_scales <= 1.5)).all():
            raise AgentError(f"LatticePlanner speed_scales must lie in (0, 1.5], got {speed_scales!r}")
        a_lat = 1.1 * MU * G if a_lat is None else a_lat
        accel = A_ACCEL if accel is None else accel
        brake = A_BRAKE if brake is None else brake
        lo_len, hi_len = lateral_length
        positive = dict(clearance=clearance, lateral_time=lateral_time, a_lat=a_lat, accel=accel, brake=brake,
                        wheelbase=wheelbase,
                        corridor=corridor, lateral_length_min=lo_len, replan_gap=replan_gap)
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise AgentError(f"LatticePlanner {key} must be a positive number, got {value!r}")
        if not (math.isfinite(side_bias) and side_bias >= 0):
            raise AgentError(f"LatticePlanner side_bias must be a number >= 0, got {side_bias!r}")
        if not (math.isfinite(keep_pace) and 0.0 <= keep_pace <= 1.0):
            raise AgentError(f"LatticePlanner keep_pace must lie in [0, 1], got {keep_pace!r}")
        if car_clearance is not None:
            if not (math.isfinite(car_clearance) and car_clearance > 0):
                raise AgentError("LatticePlanner car_clearance must be a positive number or None, "
                                 f"got {car_clearance!r}")
            if track is None:
                raise AgentError("LatticePlanner car_clearance needs a track: its occupancy map tells a car's "
                                 "returns from the walls'")
        if not (math.isfinite(wall_tolerance) and wall_tolerance > 0):
            raise AgentError(f"LatticePlanner wall_tolerance must be a positive number, got {wall_tolerance!r}")
        if not lo_len <= hi_len:
            raise AgentError(f"LatticePlanner lateral_length must be (min, max) with min <= max, got {lateral_length!r}")
        if len(lookahead) != 3 or not 0 < lookahead[0] <= lookahead[2] or lookahead[1] < 0:
            raise AgentError(f"LatticePlanner lookahead must be (min > 0, gain >= 0, max >= min), got {lookahead!r}")
        self.reference = reference
        self.line = getattr(reference, "name", line)
        self._curve = reference.curve
        self._table = _reference_table(reference, track, corridor)
        self._lidar = lidar
        range_max = float(getattr(lidar, "range_max", 10.0))
        cap = SPEED_MAX if speed_cap is None else min(float(speed_cap), SPEED_MAX)
        lo_ahead, gain_ahead, hi_ahead = lookahead
        numbers = dict(
            v_max=PAPER_V_MAX, d_c=clearance, lambda_c=LAMBDA_C, dt=POINT_DT, lateral_time=lateral_time,
            lateral_min=lo_len, lateral_max=hi_len, accel=accel, brake=brake,
            kappa_max=math.tan(STEER_LIMIT) / wheelbase, a_lat=a_lat, edge=half_width + edge_margin,
            range_max=range_max, lookahead_min=lo_ahead, lookahead_gain=gain_ahead, lookahead_max=hi_ahead,
            wheelbase=wheelbase, steer_limit=STEER_LIMIT, tie_centre=2e-3, tie_switch=1e-3, speed_cap=cap,
            reinit=replan_gap, lookahead_curvature=lookahead_curvature, side_bias=side_bias, keep_pace=keep_pace,
            car_clearance=car_clearance or 0.0, wall_tolerance=wall_tolerance)
        self.params = PlannerParams(**{key: float(value) for key, value in numbers.items()})
        if car_clearance is None:  # the kernels take a map either way; this one is never read
            self._walls, self._walls_at = np.zeros((1, 1), np.float32), (1.0, 0.0, 0.0)
        else:
            occupancy = track.occupancy
            self._walls = np.ascontiguousarray(occupancy.distance, dtype=np.float32)
            self._walls_at = (float(occupancy.resolution), *map(float, occupancy.origin))
        self._angles: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._hint: np.ndarray | None = None
        self._last: np.ndarray | None = None
        self._prev: np.ndarray | None = None  # (K, 6) chosen path: s_start, L, d0, D1, D2, target
        self.last_plan: dict[str, np.ndarray] = {}
        self.infeasible_steps = 0

    def reset(self, seed: int | None = None) -> None:
        """Forget the arc-length hints and the previous choice (deterministic; ``seed`` unused)."""
        self._hint = None
        self._last = None
        self._prev = None
        self.infeasible_steps = 0

    def _beams(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        if n not in self._angles:
            lid = self._lidar
            fov = float(getattr(lid, "fov", 2.0 * math.pi))
            layout = str(getattr(lid, "layout", "circle"))
            ang = scan_angles(n, fov, layout, getattr(lid, "n_beams", None))
            self._angles[n] = (np.ascontiguousarray(np.cos(ang)), np.ascontiguousarray(np.sin(ang)))
        return self._angles[n]

    def _frenet(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        curve = self._curve
        if self._hint is None or len(self._hint) != len(xy):
            s, d = curve.project(xy)
            return np.asarray(s, dtype=float), np.asarray(d, dtype=float)
        s, d = curve.project(xy, s_hint=self._hint, window=_HINT_WINDOW)
        s, d = np.array(s, dtype=float), np.array(d, dtype=float)
        lost = np.abs(d) > _LOST
        if lost.any():
            s[lost], d[lost] = curve.project(xy[lost])
        return s, d

    def act_batch(self, obs: dict) -> np.ndarray:
        """``(K, 2)`` actions from ``obs["pose"] (K, 3)``, ``obs["speed"] (K, 1)``, ``obs["scan"] (K, B)``."""
        pose = np.ascontiguousarray(obs["pose"], dtype=np.float64).reshape(-1, 3)
        k = len(pose)
        speed = np.ascontiguousarray(obs["speed"], dtype=np.float64).reshape(k)
        scans = np.ascontiguousarray(obs["scan"], dtype=np.float64)
        if scans.ndim != 2 or len(scans) != k:
            raise AgentError(f"LatticePlanner.act_batch expects scans of shape ({k}, B), got {scans.shape}")
        s, d = self._frenet(pose[:, :2])
        self._hint = s
        last = np.zeros(k) if self._last is None or len(self._last) != k else self._last
        cos_a, sin_a = self._beams(scans.shape[1])
        n_o, n_s = len(self.offsets), len(self.speed_scales)
        speed_term = np.empty((k, n_o, n_s))
        clear_term = np.empty((k, n_o, n_s))
        feasible = np.empty((k, n_o, n_s), np.bool_)
        out = np.empty((k, 2))
        choice = np.empty((k, 2), np.int64)
        fallback = np.empty(k, np.bool_)
        if self._prev is None or len(self._prev) != k:
            self._prev = np.zeros((k, 6))
        _plan_batch(self._table, self._curve.ds, self._curve.length, self.offsets, self.speed_scales,
                    self.params, pose, speed, s, d, last, self._prev, scans, cos_a, sin_a, self._walls,
                    *self._walls_at, N_POINTS,
                    speed_term, clear_term, feasible, out, choice, fallback)
        self._last = self.offsets[choice[:, 0]]
        self.infeasible_steps += int(fallback.sum())
        self.last_plan = {"s": s, "d": d, "speed_term": speed_term, "clear_term": clear_term,
                          "feasible": feasible, "choice": choice, "fallback": fallback,
                          "offset": self.offsets[choice[:, 0]], "speed_scale": self.speed_scales[choice[:, 1]]}
        return out

    def act(self, obs: dict) -> np.ndarray:
        """``(steer, speed)`` for one car."""
        return self.act_batch({"pose": np.asarray(obs["pose"])[None], "speed": np.asarray(obs["speed"])[None],
                               "scan": np.asarray(obs["scan"])[None]})[0]
