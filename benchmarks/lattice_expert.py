"""Lattice-planner expert: planning cost per call, timed laps, and head-to-head on Austin.

Prints CPU microseconds per car-step of ``LatticePlanner.act`` (one car) and
``act_batch`` (40 worlds, the evaluation's chunk size) on full 1440-beam scans;
with ``F1TENTH_H2H_TRACKS`` set, the timed-trial lap time and mean speed on the four
paper tracks, then safety / overtake % over a subset of the Austin grid (paper's
expert: Austin 63.2 s at 6.7 m/s; head-to-head 89.3 % safety / 86.1 % overtake)::

    F1TENTH_H2H_TRACKS=/work/shared/tracks .venv/bin/python benchmarks/lattice_expert.py --scenarios 72
    .venv/bin/python benchmarks/lattice_expert.py --skip-tracks        # timing only (procedural track)
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

PAPER_TRACKS = ("Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring")


def time_act(track_name: str = "procedural:3", worlds: int = 40, repeats: int = 50) -> tuple[float, float]:
    """CPU µs per car-step for single ``act`` and for ``act_batch`` over ``worlds`` cars on the line."""
    from f1tenth_h2h.agents.lattice import LatticePlanner
    from f1tenth_h2h.observations import full_observations
    from f1tenth_h2h.evaluation.timed_trial import PARKED
    from f1tenth_h2h.sim.simulator import SimConfig, Simulator
    from f1tenth_h2h.track import load_track

    track, cfg = load_track(track_name), SimConfig()
    ref = track.reference_line("center").curve
    sim = Simulator.from_track(track, worlds, config=cfg)
    s = np.linspace(0.0, ref.length, worlds, endpoint=False)
    start = np.zeros((worlds, 2, 3))
    start[:, 0, :2], start[:, 0, 2], start[:, 1] = ref.position(s), ref.heading_at(s), PARKED
    res = sim.reset(start)
    obs = {k: v[:, 0] for k, v in full_observations(res.state, res.scans, np.zeros((worlds, 2, 2))).items()}
    obs["speed"][:] = 7.0
    agent = LatticePlanner(track, lidar=cfg.lidar)
    agent.act_batch(obs)  # compile
    t0 = time.process_time()
    for _ in range(repeats):
        agent.act_batch(obs)
    batched = (time.process_time() - t0) / repeats / worlds * 1e6
    one = {k: v[0] for k, v in obs.items()}
    agent.reset()
    t0 = time.process_time()
    for _ in range(repeats * 4):
        agent.act(one)
    single = (time.process_time() - t0) / (repeats * 4) * 1e6
    return single, batched


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=72, help="Austin grid scenarios for head-to-head")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--skip-tracks", action="store_true", help="timing only")
    args = parser.parse_args()

    single, batched = time_act()
    print(f"act (1 car): {single:.0f} us/call   act_batch (40 worlds): {batched:.0f} us/car-step  [CPU time]")
    if args.skip_tracks or not os.environ.get("F1TENTH_H2H_TRACKS"):
        print("set F1TENTH_H2H_TRACKS for the paper tracks")
        return

    from f1tenth_h2h.evaluation import evaluate, timed_trial
    from f1tenth_h2h.scenarios import load_scenario_set

    print(f"{'track':<14} {'lap s':>7} {'mean m/s':>9} {'crashed':>8} {'wall s':>7}")
    for name in PAPER_TRACKS:
        t0 = time.perf_counter()
        r = timed_trial("lattice", name)
        print(f"{name:<14} {r['lap_time']:7.1f} {r['mean_speed']:9.2f} {str(r['crashed']):>8} "
              f"{time.perf_counter() - t0:7.1f}")
    scenarios = load_scenario_set("austin_grid_v1")
    if args.scenarios < len(scenarios):
        scenarios = scenarios.subset(args.scenarios, seed=0)
    t0 = time.perf_counter()
    res = evaluate("lattice", scenarios, workers=args.workers, progress=False)
    s = res.summary
    print(f"head-to-head Austin, {s['episodes']} scenarios ({time.perf_counter() - t0:.0f} s wall): "
          f"safety {s['safety_pct']:.1f} %, overtake {s['overtake_pct']:.1f} %, follow {s['follow_pct']:.1f} %, "
          f"car collisions {s['car_collisions']}, wall collisions {s['wall_collisions']}")


if __name__ == "__main__":
    main()
