"""Simulator throughput: two-car control steps per second, timed after a numba warm-up.

Used by ``f1tenth-h2h bench`` and ``benchmarks/sim_throughput.py``.
"""
from __future__ import annotations

import time

import numpy as np

from f1tenth_h2h.sim.simulator import SimConfig, Simulator, numba_threads
from f1tenth_h2h.track.lookup import load_track


def _start_poses(track, n_worlds: int, rng: np.random.Generator) -> np.ndarray:
    """Both cars on the centerline, 3 m apart, at random places around the lap."""
    s0 = rng.uniform(0.0, track.length, n_worlds)
    poses = np.zeros((n_worlds, 2, 3))
    for car, gap in enumerate((0.0, 3.0)):
        s = track.centerline.wrap(s0 + gap)
        poses[:, car, :2] = track.centerline.position(s)
        poses[:, car, 2] = track.centerline.heading_at(s)
    return poses


def steps_per_second(track, n_worlds: int, config: SimConfig, seconds: float = 2.0, seed: int = 0) -> float:
    """Two-car control steps per second (world-steps/s) with gentle random commands."""
    rng = np.random.default_rng(seed)
    sim = Simulator.from_track(track, n_worlds, config=config, seed=seed)
    poses = _start_poses(track, n_worlds, rng)
    sim.reset(poses, speeds=2.0)
    actions = np.zeros((n_worlds, 2, 2))
    actions[..., 1] = 3.0
    actions[..., 0] = rng.uniform(-0.05, 0.05, (n_worlds, 2))
    sim.step(actions)  # warm-up (compiles numba kernels on first use)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(20):
            sim.step(actions)
        steps += 20
        if steps % 40 == 0:  # keep cars on the track: back to the start every second
            sim.reset(poses, speeds=2.0)
    return steps * n_worlds / (time.perf_counter() - start)


def scan_microseconds(track, n_beams_stride: int = 1, repeats: int = 2000, seed: int = 0) -> float:
    """Microseconds per single-car scan on one thread (one world, cars 3 m apart), amortised."""
    from f1tenth_h2h.sim import collisions, lidar

    rng = np.random.default_rng(seed)
    cfg = SimConfig(beam_stride=n_beams_stride)
    sim = Simulator.from_track(track, 1, config=cfg)
    poses = np.ascontiguousarray(_start_poses(track, 1, rng))
    sim.reset(poses)
    corners = sim._corners
    collisions.car_corners(poses, sim._dims, corners)
    out = np.zeros((1, 2, cfg.n_beams), np.float32)
    beams = cfg.lidar.beam_view(n_beams_stride)
    with numba_threads(1):
        lidar.scan_worlds(poses, corners, sim.grid, beams, cfg.lidar.range_max, out)
        start = time.perf_counter()
        for _ in range(repeats):
            lidar.scan_worlds(poses, corners, sim.grid, beams, cfg.lidar.range_max, out)
    return (time.perf_counter() - start) / repeats / 2 * 1e6


def run_benchmark(track="procedural:0", worlds=(1, 16, 256), seconds: float = 2.0) -> dict:
    """Print and return the throughput table (full 1440-beam and 180-beam scans)."""
    track = load_track(track) if isinstance(track, str) else track
    print(f"track {track.name}: {len(track.walls)} wall segments; 40 Hz control, 5 physics substeps, "
          f"collisions on, both cars scanning")
    results = {}
    for stride, label in ((1, "1440 beams"), (8, "180 beams")):
        for n in worlds:
            rate = steps_per_second(track, n, SimConfig(beam_stride=stride), seconds)
            results[(stride, n)] = rate
            print(f"  {label:>10}  {n:4d} worlds  {rate:12,.0f} two-car steps/s")
    for stride, label in ((1, "1440-beam"), (8, "180-beam")):
        us = scan_microseconds(track, stride)
        results[("scan_us", stride)] = us
        print(f"  single {label} scan: {us:6.2f} µs")
    return results
