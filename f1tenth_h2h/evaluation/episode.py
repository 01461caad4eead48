"""Run one scenario and keep what a figure or a video needs: trajectories and frames."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from f1tenth_h2h.agents import make_agent
from f1tenth_h2h.agents.context import agent_context
from f1tenth_h2h.envs.single import H2HEnv
from f1tenth_h2h.sim.simulator import SimConfig


def run_episode(ego: Any, scenario, *, render: bool = False, frame_every: int = 2, sim_config=None,
                ego_kwargs: dict | None = None, render_options: dict | None = None) -> dict[str, Any]:
    """Drive ``ego`` against the scenario's opponent once.

    With ``render=True`` every ``frame_every``-th step is drawn (`Renderer` options in
    ``render_options``; default the chase camera with the HUD and a map inset).

    Returns:
        ``outcome`` (the final info dict), ``ego`` and ``opponent`` ``(T, 7)``
        trajectories, and with ``render=True`` a list of ``frames``.
    """
    env = H2HEnv(track=scenario.track, view="full", sim_config=sim_config or SimConfig(),
                 render_mode="rgb_array" if render else None, render_options=render_options)
    agent = make_agent(ego, **agent_context(env.track, env.parallel.worlds.config, line="center", **(ego_kwargs or {})))
    agent.reset(seed=scenario.seed)
    obs, _ = env.reset(seed=scenario.seed, options={"scenario": scenario})
    sim = env.parallel.worlds.sim
    states = [sim.state[0].copy()]
    frames = [env.render()] if render else []
    info: dict = {}
    step, over = 0, False
    while not over:
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        over = terminated or truncated
        states.append(sim.state[0].copy())
        step += 1
        if render and (step % frame_every == 0 or over):
            frames.append(env.render())
    traj = np.array(states)
    return {"outcome": info, "ego": traj[:, 0], "opponent": traj[:, 1], "frames": frames, "track": env.track}


def trajectory_figure(track, ego: np.ndarray, opponent: np.ndarray, path: str | Path | None = None,
                      title: str = ""):
    """A figure like the paper's Fig. 3: the track, the ego (blue) and opponent (red) paths.

    Returns the matplotlib figure; with ``path`` it is also saved (PNG/PDF by suffix).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    occ = track.occupancy
    h, w = occ.occupied.shape
    extent = (occ.origin[0], occ.origin[0] + w * occ.resolution, occ.origin[1], occ.origin[1] + h * occ.resolution)
    pad = 3.0
    xy = np.concatenate([ego[:, :2], opponent[:, :2]])
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.imshow(~occ.occupied, cmap="gray", origin="lower", extent=extent, vmin=-0.3, vmax=1.0)
    ax.plot(ego[:, 0], ego[:, 1], color="tab:blue", lw=2, label="ego")
    ax.plot(opponent[:, 0], opponent[:, 1], color="tab:red", lw=2, label="opponent")
    for traj, color in ((ego, "tab:blue"), (opponent, "tab:red")):
        ax.plot(traj[-1, 0], traj[-1, 1], "o", color=color, ms=6)
    ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
    ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best")
    if title:
        ax.set_title(title)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=150, bbox_inches="tight")
    return fig
