"""Reference lines and Frenet projection on the four paper tracks.

Usage: python benchmarks/reference_lines.py   (tracks from $F1TENTH_H2H_TRACKS,
default /work/shared/tracks). Prints lap length, spacing between adjacent lines,
each line's lap time and mean speed, line build time, and projection throughput.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from f1tenth_h2h.track.geometry import ClosedCurve
from f1tenth_h2h.track.reference import make_reference_lines
from f1tenth_h2h.track.track import Track

TRACKS = ("Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring")


def load(root: Path, name: str) -> Track:
    """Centerline CSV (x, y, w_right, w_left) -> Track with widths on the dense samples."""
    a = np.loadtxt(root / name / f"{name}_centerline.csv", delimiter=",")
    c = ClosedCurve(a[:, :2])
    n = len(c.input_s)
    wr = np.interp(c.s, c.input_s, a[:n, 2], period=c.length)
    wl = np.interp(c.s, c.input_s, a[:n, 3], period=c.length)
    return Track(name=name, centerline=c, width_left=wl, width_right=wr, occupancy=None)


def throughput(curve: ClosedCurve, n: int = 200_000, hint: bool = False) -> float:
    rng = np.random.default_rng(0)
    s = rng.uniform(0, curve.length, n)
    xy = curve.to_cartesian(s, rng.uniform(-1.1, 1.1, n))
    s_hint = s + rng.normal(0, 0.3, n) if hint else None
    curve.project(xy[:100], s_hint=None if s_hint is None else s_hint[:100])  # numba warm-up
    t0 = time.perf_counter()
    curve.project(xy, s_hint=s_hint, window=2.0 if hint else None)
    return n / (time.perf_counter() - t0)


def main() -> None:
    root = Path(os.environ.get("F1TENTH_H2H_TRACKS", "/work/shared/tracks"))
    for name in TRACKS:
        track = load(root, name)
        t0 = time.perf_counter()
        lines = make_reference_lines(track)
        build = time.perf_counter() - t0
        print(f"{name}: centerline {track.length:.1f} m, lines built in {build:.2f} s")
        for a, b in (("left", "center"), ("center", "right")):
            _, d = lines[a].curve.project(lines[b].curve.xy)
            gap = np.abs(d)
            print(f"  spacing {a}-{b}: mean {gap.mean():.3f}  min {gap.min():.3f}  max {gap.max():.3f} m")
        for line in lines.values():
            k = np.abs(line.curve.curvature)
            print(f"  {line.name:6s} length {line.curve.length:6.1f} m  lap {line.lap_time:5.2f} s  "
                  f"mean {line.mean_speed:4.2f} m/s  min {line.speed.min():4.2f} m/s  max|k| {k.max():.2f} 1/m")
        c = track.centerline
        print(f"  projection: global {throughput(c):.3g} pts/s, windowed {throughput(c, hint=True):.3g} pts/s")


if __name__ == "__main__":
    main()
