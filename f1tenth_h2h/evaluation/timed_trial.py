"""Single-vehicle timed trials: one lap from a standing start (paper Table I)."""
from __future__ import annotations

from typing import Any

import numpy as np

from f1tenth_h2h.agents import make_agent
from f1tenth_h2h.agents.context import agent_context
from f1tenth_h2h.envs.core import FRENET_WINDOW, pose_on_line
from f1tenth_h2h.observations import full_observations
from f1tenth_h2h.sim import dynamics
from f1tenth_h2h.sim.simulator import NO_COLLISION, SimConfig, Simulator
from f1tenth_h2h.track.lookup import load_track

PARKED = np.array([1.0e5, 1.0e5, 0.0])
"""Where the unused second car waits: far outside every map and every scan."""


def timed_trial(
    agent: Any,
    track: Any,
    *,
    s0: float = 0.0,
    line: str = "center",
    max_time: float = 200.0,
    sim_config=None,
    seed: int = 0,
    agent_kwargs: dict | None = None,
    record: bool = False,
) -> dict[str, Any]:
    """Drive one lap alone from rest at centerline arc length ``s0``.

    Returns:
        ``completed`` (bool), ``lap_time`` (s, NaN unless completed), ``mean_speed``
        (m/s), ``crashed`` (bool), ``progress`` (m), ``peak_lat_acc`` (m/s²), and with
        ``record=True`` the ego's ``(T, 7)`` ``trajectory``.
    """
    track = load_track(track) if isinstance(track, str) else track
    cfg = sim_config or SimConfig()
    ego = make_agent(agent, **agent_context(track, cfg, line=line, seed=seed, **(agent_kwargs or {})))
    ego.reset(seed=seed)
    sim = Simulator.from_track(track, 1, config=cfg, seed=seed)
    start = np.array([[pose_on_line(track, s0, line), PARKED]])
    res = sim.reset(start)
    center = track.centerline
    s_prev = np.array([center.project(res.state[0, 0, :2])[0]], dtype=float)
    progress, speed_sum, steps = 0.0, 0.0, 0
    traj = [res.state[0, 0].copy()] if record else None
    actions = np.zeros((1, 2, 2))
    crashed, lap_time = False, float("nan")
    n_max = int(max_time / cfg.control_dt)
    while steps < n_max:
        s, d = center.project(res.state[:, 0, :2], s_hint=s_prev, window=FRENET_WINDOW)
        frenet = np.zeros((1, 2, 2))
        frenet[0, 0] = [float(s[0]), float(d[0])]
        obs = full_observations(res.state, res.scans, frenet)
        actions[0, 0] = ego.act({k: v[0, 0] for k, v in obs.items()})
        res = sim.step(actions)
        steps += 1
        s_new, _ = center.project(res.state[:, 0, :2], s_hint=s_prev, window=FRENET_WINDOW)
        gained = float(center.progress(s_prev, s_new)[0])
        s_prev = np.asarray(s_new, dtype=float).reshape(1)
        progress += gained
        speed_sum += float(res.state[0, 0, dynamics.V])
        if record:
            traj.append(res.state[0, 0].copy())
        if res.collision[0, 0] != NO_COLLISION:
            crashed = True
            break
        if progress >= track.length:
            # interpolate the crossing inside the last step
            frac = (track.length - (progress - gained)) / max(gained, 1e-9)
            lap_time = (steps - 1 + frac) * cfg.control_dt
            break
    out = {
        "track": track.name,
        "completed": bool(np.isfinite(lap_time)),
        "lap_time": lap_time,
        "mean_speed": speed_sum / max(steps, 1),
        "crashed": crashed,
        "progress": progress,
        "time": steps * cfg.control_dt,
        "peak_lat_acc": float(sim.peak_lat_acc[0, 0]),
    }
    if record:
        out["trajectory"] = np.array(traj)
    return out
