"""Follow-the-Gap timed laps: can the reactive opponent lap each track, and how fast?

One car per world drives with `FollowTheGap` from a standing start at evenly spaced
places around the lap (the second car of each world is parked far off the map, where
neither LiDAR nor collisions reach it). Prints, per track, laps completed, collisions,
mean lap time and speed, and peak lateral acceleration. Use it to tune FTG::

    F1TENTH_H2H_TRACKS=/work/shared/tracks .venv/bin/python benchmarks/ftg_laps.py
    .venv/bin/python benchmarks/ftg_laps.py --tracks procedural:0 --param max_speed=9 --param a_lat=10
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field

import numpy as np

from f1tenth_h2h.agents.follow_the_gap import FollowTheGap
from f1tenth_h2h.sim.lidar import LidarConfig
from f1tenth_h2h.sim.simulator import SimConfig, Simulator
from f1tenth_h2h.track import load_track

PAPER_TRACKS = ("Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring")
PARKED = (1.0e4, 1.0e4)  # far outside any map: the second car is out of range


@dataclass
class Args:
    """Command-line arguments."""

    tracks: list[str] = field(default_factory=list)
    """track names (default: the four paper tracks if F1TENTH_H2H_TRACKS is set, else procedural:0)"""
    starts: int = 4
    """standing starts per track, evenly spaced in s"""
    max_time: float = 150.0
    """seconds before a lap counts as not completed"""
    beam_stride: int = 1
    """1 → 1440 beams, 8 → the 180-beam view"""
    params: dict = field(default_factory=dict)
    """FollowTheGap keyword overrides"""


def run_track(name: str, args: Args) -> dict:
    """Lap results of FTG from ``args.starts`` starts on one track."""
    track = load_track(name)
    curve = track.centerline
    n = args.starts
    config = SimConfig(lidar=LidarConfig(), beam_stride=args.beam_stride)
    sim = Simulator.from_track(track, n, config=config, seed=0)
    s0 = np.arange(n) * curve.length / n
    poses = np.zeros((n, 2, 3))
    poses[:, 0, :2] = curve.position(s0)
    poses[:, 0, 2] = curve.heading_at(s0)
    poses[:, 1, :2] = PARKED
    res = sim.reset(poses)
    agent = FollowTheGap(lidar=config.lidar, **args.params)
    s_prev, progress = s0.copy(), np.zeros(n)
    done = np.zeros(n, bool)
    lap_time, crashed = np.full(n, np.nan), np.zeros(n, bool)
    actions = np.zeros((n, 2, 2))
    steps, t_agent = int(args.max_time / config.control_dt), 0.0
    for step in range(steps):
        obs = {"scan": res.scans[:, 0], "speed": res.state[:, 0, 3:4]}
        start = time.perf_counter()
        actions[:, 0] = agent.act_batch(obs)
        t_agent += time.perf_counter() - start
        res = sim.step(actions)
        xy = res.state[:, 0, :2]
        s, _ = curve.project(xy, s_hint=s_prev, window=3.0)
        progress += np.where(done, 0.0, curve.progress(s_prev, s))
        s_prev = s
        hit = (res.collision[:, 0] != 0) & ~done
        crashed |= hit
        finished = (progress >= curve.length) & ~done & ~hit
        lap_time[finished] = (step + 1) * config.control_dt
        done |= hit | finished
        if done.all():
            break
    ok = ~np.isnan(lap_time)
    return {
        "track": name,
        "laps": f"{ok.sum()}/{n}",
        "crashes": int(crashed.sum()),
        "lap_time": float(np.nanmean(lap_time)) if ok.any() else float("nan"),
        "mean_speed": float(curve.length / np.nanmean(lap_time)) if ok.any() else float("nan"),
        "progress_m": np.round(progress, 1).tolist(),
        "peak_lat_acc": float(sim.peak_lat_acc[:, 0].max()),
        "agent_us_per_world_step": 1e6 * t_agent / max(1, (step + 1) * n),
    }


def _parse() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", nargs="*", default=[])
    parser.add_argument("--starts", type=int, default=Args.starts)
    parser.add_argument("--max-time", type=float, default=Args.max_time)
    parser.add_argument("--beam-stride", type=int, default=Args.beam_stride)
    parser.add_argument("--param", action="append", default=[], help="FollowTheGap override, key=value")
    ns = parser.parse_args()
    params = {k: float(v) for k, v in (p.split("=", 1) for p in ns.param)}
    tracks = ns.tracks or (list(PAPER_TRACKS) if os.environ.get("F1TENTH_H2H_TRACKS") else ["procedural:0"])
    return Args(tracks, ns.starts, ns.max_time, ns.beam_stride, params)


def main() -> None:
    args = _parse()
    print(f"FollowTheGap laps: starts={args.starts} beam_stride={args.beam_stride} params={args.params}")
    print(f"{'track':<16}{'laps':>6}{'crashes':>8}{'lap s':>8}{'m/s':>6}{'peak a_lat':>11}{'us/step':>9}  progress m")
    for name in args.tracks:
        r = run_track(name, args)
        print(f"{r['track']:<16}{r['laps']:>6}{r['crashes']:>8}{r['lap_time']:>8.1f}{r['mean_speed']:>6.2f}"
              f"{r['peak_lat_acc']:>11.1f}{r['agent_us_per_world_step']:>9.1f}  {r['progress_m']}")


if __name__ == "__main__":
    main()
