"""``check_agent``: a conformance check opponent authors run on their own agent.

It drives the agent on synthetic observations (a car in a straight 2.2 m corridor,
drifting a little), for 1440- and 180-beam scans, and checks the protocol: ``reset``
and ``act`` run, actions are finite ``(2,)`` pairs within the limits, the same seed
gives the same actions, and a batched path (if any) matches the single one.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from f1tenth_h2h.agents.base import agent_name, validate_action
from f1tenth_h2h.observations import beam_angles
from f1tenth_h2h.errors import AgentError


def synthetic_scan(
    segments: np.ndarray,
    pose: np.ndarray,
    n_beams: int,
    *,
    fov: float = 2.0 * math.pi,
    layout: str = "circle",
    max_range: float = 10.0,
) -> np.ndarray:
    """Exact ``(n_beams,)`` float32 ranges from ``pose (x, y, yaw)`` against wall ``segments (M, 4)``.

    A plain numpy ray–segment intersection for tests and checks (the simulator has
    the fast one); beams that hit nothing read ``max_range``.
    """
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    theta = pose[2] + beam_angles(n_beams, fov, layout)
    d = np.stack([np.cos(theta), np.sin(theta)], axis=-1)[:, None, :]  # (B, 1, 2)
    a, e = seg[None, :, :2], (seg[:, 2:] - seg[:, :2])[None]  # (1, M, 2)
    ap = a - np.asarray(pose[:2], dtype=float)
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ap[..., 0] * e[..., 1] - ap[..., 1] * e[..., 0]) / denom
        u = (ap[..., 0] * d[..., 1] - ap[..., 1] * d[..., 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    t = np.where(hit, t, np.inf).min(axis=1, initial=np.inf)
    return np.minimum(t, max_range).astype(np.float32)


def corridor_segments(half_width: float = 1.1, length: float = 60.0) -> np.ndarray:
    """``(2, 4)`` walls of a straight corridor along +x from ``x = -10``, centred on ``y = 0``."""
    return np.array([[-10.0, half_width, length, half_width], [-10.0, -half_width, length, -half_width]])


def synthetic_observation(segments: np.ndarray, pose: np.ndarray, speed: float, n_beams: int,
                          *, fov: float = 2.0 * math.pi, layout: str = "circle",
                          frenet: tuple[float, float] | None = None) -> dict:
    """A full per-car observation dict (see :mod:`~f1tenth_h2h.observations`) at ``pose``.

    ``frenet`` defaults to ``(x, y)``, which is exact for :func:`corridor_segments`.
    """
    yaw = float(pose[2])
    return {
        "scan": synthetic_scan(segments, pose, n_beams, fov=fov, layout=layout),
        "speed": np.array([speed], dtype=np.float32),
        "pose": np.asarray(pose, dtype=np.float32),
        "velocity": np.array([speed * math.cos(yaw), speed * math.sin(yaw)], dtype=np.float32),
        "yaw_rate": np.zeros(1, dtype=np.float32),
        "steer": np.zeros(1, dtype=np.float32),
        "frenet": np.array(frenet if frenet is not None else pose[:2], dtype=np.float32),
    }


def _episode(n_steps: int, n_beams: int, rng: np.random.Generator, track: Any = None, **layout) -> list[dict]:
    """Observations of a car drifting along a corridor, or along ``track``'s centerline if given."""
    obs = []
    if track is not None:  # scans from the simulator's exact LiDAR (numpy ray casting is too slow here)
        from f1tenth_h2h.sim.lidar import LidarConfig
        from f1tenth_h2h.sim.simulator import SimConfig, Simulator

        full = 1440 if 1440 % n_beams == 0 else n_beams
        lidar = LidarConfig(n_beams=full, fov=layout.get("fov", 2.0 * math.pi), layout=layout.get("layout", "circle"))
        sim = Simulator.from_track(track, 1, config=SimConfig(lidar=lidar, beam_stride=full // n_beams))
        curve = track.centerline
        s0 = float(rng.uniform(0, curve.length))
        for i in range(n_steps):
            s = s0 + 0.1 * i
            xy = np.asarray(curve.position(s), dtype=float) + rng.normal(0, 0.05, 2)
            pose = np.array([xy[0], xy[1], float(curve.heading_at(s)) + rng.normal(0, 0.02)])
            scan = sim.reset(np.array([[pose, [1e4, 1e4, 0.0]]])).scans[0, 0].copy()
            o = synthetic_observation(np.zeros((0, 4)), pose, 3.0 + 0.05 * i, n_beams, frenet=curve.project(pose[:2]))
            o["scan"] = scan
            obs.append(o)
        return obs
    walls = corridor_segments()
    for i in range(n_steps):
        pose = np.array([0.1 * i, 0.3 * math.sin(0.2 * i) + rng.normal(0, 0.02), rng.normal(0, 0.05)])
        obs.append(synthetic_observation(walls, pose, 3.0 + 0.05 * i, n_beams, **layout))
    return obs


def _run(agent: Any, seed: int, episode: list[dict], source: str) -> np.ndarray:
    try:
        agent.reset(seed=seed)
    except Exception as err:
        raise AgentError(f"{source}: reset(seed={seed}) raised {type(err).__name__}: {err}") from err
    actions = []
    for step, obs in enumerate(episode):
        try:
            raw = agent.act(obs)
        except Exception as err:
            raise AgentError(f"{source}: act() raised {type(err).__name__} at step {step}: {err}") from err
        actions.append(validate_action(raw, source=f"{source} (step {step})"))
    return np.array(actions)


def check_agent(agent_or_spec: Any, n_steps: int = 50, *, seed: int = 0,
                beam_counts: tuple[int, ...] = (1440, 180), **context: Any) -> None:
    """Check that an agent follows the driving protocol; raise :class:`AgentError` on the first failure.

    Args:
        agent_or_spec: an agent instance, class, ``"module:Class"`` string or registered
            name (built with :func:`~f1tenth_h2h.agents.registry.make_agent` and ``context``).
        n_steps: steps per synthetic episode.
        seed: passed to ``reset``; a second run with it must repeat the actions exactly.
        beam_counts: scan sizes to try.
        context: the env's standard kwargs (``track``, ``lidar``, …). With a ``track``
            the car drives along its centerline instead of a synthetic corridor.
    """
    from f1tenth_h2h.agents.registry import make_agent

    agent = make_agent(agent_or_spec, **context)
    for name in ("reset", "act"):
        if not callable(getattr(agent, name, None)):
            raise AgentError(f"agent {agent_name(agent)} has no callable {name}()")
    lidar = context.get("lidar")
    layout = {"fov": float(getattr(lidar, "fov", 2.0 * math.pi)), "layout": str(getattr(lidar, "layout", "circle"))}
    rng = np.random.default_rng(seed)
    for n_beams in beam_counts:
        source = f"agent {agent_name(agent)} with {n_beams} beams"
        episode = _episode(n_steps, n_beams, rng, context.get("track"), **layout)
        first = _run(agent, seed, episode, source)
        again = _run(agent, seed, episode, source)
        if not np.array_equal(first, again):
            step = int(np.flatnonzero(np.any(first != again, axis=1))[0])
            raise AgentError(f"{source}: not deterministic under seed {seed}: step {step} gave "
                             f"{first[step].tolist()} then {again[step].tolist()}")
        if getattr(agent, "batched", False):
            _check_batched(agent, seed, episode, first, source)


def _check_batched(agent: Any, seed: int, episode: list[dict], single: np.ndarray, source: str) -> None:
    """Three identical worlds through ``act_batch`` must match the single-world actions."""
    if not callable(getattr(agent, "act_batch", None)):
        raise AgentError(f"{source}: batched = True but there is no act_batch()")
    agent.reset(seed=seed)
    for step, obs in enumerate(episode):
        batch = {key: np.stack([value] * 3) for key, value in obs.items()}
        try:
            out = np.asarray(agent.act_batch(batch), dtype=np.float64)
        except Exception as err:
            raise AgentError(f"{source}: act_batch() raised {type(err).__name__} at step {step}: {err}") from err
        if out.shape != (3, 2):
            raise AgentError(f"{source}: act_batch() on 3 worlds returned shape {out.shape}; expected (3, 2)")
        for row in out:
            validate_action(row, source=f"{source} act_batch (step {step})")
        if not np.allclose(out, single[step], atol=1e-4, rtol=1e-4):
            raise AgentError(f"{source}: act_batch() at step {step} gave {out.tolist()}, "
                             f"but act() gave {single[step].tolist()}")
