"""A short, offline head-to-head race written as a GIF: the package's smoke demo."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from f1tenth_h2h.agents import make_agent
from f1tenth_h2h.envs.parallel import H2HParallelEnv
from f1tenth_h2h.envs.rendering import save_animation
from f1tenth_h2h.scenarios import Scenario


def demo_race(track: str = "procedural:7", out: str | Path = "demo.gif", seconds: float = 8.0, seed: int = 0) -> Path:
    """Race a full-speed Pure Pursuit ego against a 60 % Pure Pursuit opponent and save a GIF."""
    from tqdm import tqdm

    env = H2HParallelEnv(track=track, render_mode="rgb_array")
    scenario = Scenario(track=env.track.name, s0=0.0, delta_s0=3.0, r_opp="left", alpha_opp=0.6,
                        duration=seconds, seed=seed)
    obs, _ = env.reset(seed=seed, options={"scenario": scenario})
    ego = make_agent("pure_pursuit", track=env.track, line="right")
    opp = make_agent("pure_pursuit", track=env.track, line="left", speed_scale=0.6)
    frames, info = [env.render()], {}
    steps = int(round(seconds / env.worlds.config.control_dt))
    for step in tqdm(range(steps), desc="demo race", unit="step"):
        actions = {"ego": np.asarray(ego.act(obs["ego"])), "opponent": np.asarray(opp.act(obs["opponent"]))}
        obs, _, _, _, infos = env.step(actions)
        if step % 2 == 0:
            frames.append(env.render())
        if not env.agents:
            info = infos["ego"]
            break
    path = save_animation(frames, out, fps=20)
    if info:
        print(f"outcome: {info['outcome']} (gap {info['gap']:+.2f} m, ego mean speed {info['mean_speed']:.2f} m/s)")
    return path
