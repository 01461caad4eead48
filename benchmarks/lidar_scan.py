"""LiDAR scan cost on Austin: µs per scan (one core) and batched scans/s.

Usage::

    F1TENTH_H2H_TRACKS=/work/shared/tracks .venv/bin/python benchmarks/lidar_scan.py [--threads 2]

Poses are drawn on the free space around the centerline (±0.6 m lateral, any yaw); in
the batched run the opponent sits 1–4 m ahead of the ego, so both cars are visible.
Compile time is excluded (one warm-up call first). Walls are one-sided (oriented from
the occupancy grid: back faces skipped) unless said otherwise. "brute force" visits, for each scan, every
beam × every segment listed in the sensor's grid cell: the cost of skipping the sweep.
"""
from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numba as nb
import numpy as np

from f1tenth_h2h.sim.collisions import car_corners
from f1tenth_h2h.sim.lidar import LidarConfig, scan_one, scan_worlds
from f1tenth_h2h.sim.segment_grid import SegmentGrid, cell_range
from f1tenth_h2h.track.files import read_centerline_csv
from f1tenth_h2h.track.occupancy import OccupancyMap


@nb.njit(cache=True)
def _scan_many(poses, grid, layout, range_max, out):
    """Sequential single scans (no other car): the one-core cost per scan."""
    other = np.full((4, 2), np.nan)
    for i in range(poses.shape[0]):
        scan_one(poses[i, 0], poses[i, 1], poses[i, 2], other, grid, layout, range_max, out[i])


@nb.njit(cache=True)
def _brute_many(poses, grid, angles, range_max, out):
    """Every beam against every listed segment (exact ray–segment), for the record."""
    seg = grid.segments
    for i in range(poses.shape[0]):
        px, py, yaw = poses[i, 0], poses[i, 1], poses[i, 2]
        start, end = cell_range(grid.sensor, px, py)
        for b in range(angles.shape[0]):
            dx, dy = math.cos(yaw + angles[b]), math.sin(yaw + angles[b])
            best = range_max
            for m in range(start, end):
                j = grid.sensor.items[m]
                ax, ay = seg[j, 0] - px, seg[j, 1] - py
                ex, ey = seg[j, 2] - seg[j, 0], seg[j, 3] - seg[j, 1]
                den = dx * ey - dy * ex
                if den == 0.0:
                    continue
                u = (ax * dy - ay * dx) / den
                t = (ax * ey - ay * ex) / den
                if 0.0 <= u <= 1.0 and 0.0 <= t < best:
                    best = t
            out[i, b] = best


def _poses_on_track(tracks: Path, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    xy, _, _ = read_centerline_csv(tracks / "Austin" / "Austin_centerline.csv")
    seg = np.roll(xy, -1, axis=0) - xy
    normal = np.stack([-seg[:, 1], seg[:, 0]], axis=1) / np.linalg.norm(seg, axis=1, keepdims=True)
    k = rng.integers(0, len(xy), n)
    p = xy[k] + normal[k] * rng.uniform(-0.6, 0.6, (n, 1))
    return np.column_stack([p, rng.uniform(-math.pi, math.pi, n)]), (k, xy, normal)


def _time(fn, repeats: int, clock=time.perf_counter) -> float:
    """Best of ``repeats`` after a warm-up call. ``time.process_time`` (CPU seconds) keeps
    single-thread numbers honest on a shared, oversubscribed machine."""
    fn()
    best = math.inf
    for _ in range(repeats):
        t = clock()
        fn()
        best = min(best, clock() - t)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2, help="numba threads for the batched run")
    ap.add_argument("--poses", type=int, default=4000, help="random poses for the single-scan timing")
    ap.add_argument("--worlds", type=int, default=256)
    args = ap.parse_args()
    tracks = Path(os.environ.get("F1TENTH_H2H_TRACKS", "/work/shared/tracks"))
    occ = OccupancyMap.from_yaml(tracks / "Austin" / "Austin_map.yaml")
    t = time.perf_counter()
    walls = occ.wall_segments()
    t_walls = time.perf_counter() - t
    t = time.perf_counter()
    grid = SegmentGrid.build(walls, occupancy=(occ.occupied, occ.resolution, occ.origin))
    t_grid = time.perf_counter() - t
    two_sided = SegmentGrid.build(walls)
    mib = (grid.sensor.items.nbytes + grid.sensor.start.nbytes + grid.contact.items.nbytes) / 2**20
    print(f"Austin: {len(walls)} wall segments (traced in {t_walls:.2f} s), grid built in {t_grid:.2f} s, "
          f"{mib:.1f} MiB, {grid.one_sided.mean():.1%} one-sided")
    rng = np.random.default_rng(0)
    poses, _ = _poses_on_track(tracks, args.poses, rng)
    cfg = LidarConfig()
    nb.set_num_threads(1)
    for stride in (1, 8):
        layout = cfg.beam_view(stride)
        b = len(layout.angles)
        out = np.empty((len(poses), b), np.float32)
        sweep = _time(lambda: _scan_many(poses, grid, layout, cfg.range_max, out), 3, time.process_time) / len(poses)
        sweep2 = _time(lambda: _scan_many(poses, two_sided, layout, cfg.range_max, out), 3, time.process_time) / len(poses)
        sub = poses[:200]
        brute = _time(lambda: _brute_many(sub, two_sided, layout.angles, cfg.range_max, out), 1, time.process_time) / len(sub)
        ref = np.empty((len(sub), b), np.float32)
        _brute_many(sub, two_sided, layout.angles, cfg.range_max, ref)
        _scan_many(sub, grid, layout, cfg.range_max, out[: len(sub)])
        err = np.abs(out[: len(sub)] - ref).max()
        print(f"{b:5d} beams, one core (CPU time): sweep {sweep * 1e6:6.2f} µs/scan (two-sided walls {sweep2 * 1e6:6.2f}), "
              f"brute force {brute * 1e6:8.1f} µs/scan (max |sweep - brute| = {err:.1e} m)")

    nb.set_num_threads(min(args.threads, nb.config.NUMBA_NUM_THREADS))
    n = args.worlds
    ego, (k, xy, normal) = _poses_on_track(tracks, n, rng)
    ahead = (k + rng.integers(3, 13, n)) % len(xy)  # centerline points ~0.3 m apart
    opp = np.column_stack([xy[ahead] + normal[ahead] * rng.uniform(-0.4, 0.4, (n, 1)), rng.uniform(-3, 3, n)])
    wposes = np.ascontiguousarray(np.stack([ego, opp], axis=1))
    corners = np.empty((n, 2, 4, 2))
    car_corners(wposes, np.full((n, 2, 2), [0.58, 0.31]), corners)
    for stride in (1, 8):
        layout = cfg.beam_view(stride)
        out = np.empty((n, 2, len(layout.angles)), np.float32)
        dt = _time(lambda: scan_worlds(wposes, corners, grid, layout, cfg.range_max, out), 20)
        print(f"{len(layout.angles):5d} beams, {n} worlds × 2 cars, {nb.get_num_threads()} threads: "
              f"{2 * n / dt:,.0f} scans/s ({dt * 1e3:.2f} ms per call)")


if __name__ == "__main__":
    main()
