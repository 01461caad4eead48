"""The ``f1tenth-h2h`` command line: tracks, benchmarks, scenario sets, a demo race."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from f1tenth_h2h.errors import F1TenthH2HError


def _tracks_list(args: argparse.Namespace) -> int:
    from f1tenth_h2h.track.lookup import list_tracks, locate_track

    for name in list_tracks():
        where = locate_track(name)
        print(f"{name:<20} {where if where else '(downloadable: f1tenth-h2h tracks download)'}")
    print(f"{'procedural:<seed>':<20} (generated offline from any integer seed)")
    return 0


def _tracks_show(args: argparse.Namespace) -> int:
    from f1tenth_h2h.track.lookup import load_track

    track = load_track(args.name)
    occ = track.occupancy
    print(f"track       {track.name}")
    print(f"source      {track.source}")
    print(f"length      {track.length:.2f} m")
    wl, wr = track.width_left, track.width_right
    print(f"width       {float((wl + wr).min()):.2f} .. {float((wl + wr).max()):.2f} m")
    print(f"map         {occ.occupied.shape[1]} x {occ.occupied.shape[0]} cells at {occ.resolution} m")
    print(f"walls       {len(track.walls)} segments")
    for name, line in track.reference_lines().items():
        print(f"line {name:<7} lap {line.lap_time:6.2f} s, mean speed {line.curve.length / line.lap_time:4.2f} m/s")
    if args.png:
        from PIL import Image

        from f1tenth_h2h.envs.rendering import Renderer

        Image.fromarray(Renderer(track).draw(_start_state(track))).save(args.png)
        print(f"wrote {args.png}")
    return 0


def _start_state(track):
    """Two cars 3 m apart on the center line, as ``(2, 7)`` states for the renderer."""
    import numpy as np

    from f1tenth_h2h.envs.core import pose_on_line
    from f1tenth_h2h.sim import dynamics as d

    state = np.zeros((2, d.STATE_DIM))
    for car, s in enumerate((0.0, 3.0)):
        state[car, [d.X, d.Y, d.YAW]] = pose_on_line(track, s, "center")
    return state


def _tracks_download(args: argparse.Namespace) -> int:
    from f1tenth_h2h.errors import DownloadError, TrackNotFoundError
    from f1tenth_h2h.track.lookup import PAPER_TRACKS, download_tracks, locate_track, unavailable_message

    try:
        path = download_tracks(dest=Path(args.dest) if args.dest else None, url=args.url, sha256=args.sha256)
    except DownloadError as err:
        missing = [t for t in PAPER_TRACKS if locate_track(t) is None] or list(PAPER_TRACKS)
        raise TrackNotFoundError(unavailable_message(missing, f"the download failed: {err}")) from err
    print(f"tracks in {path}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from f1tenth_h2h.sim.benchmark import run_benchmark

    run_benchmark(track=args.track, worlds=args.worlds, seconds=args.seconds)
    return 0


def _demo(args: argparse.Namespace) -> int:
    from f1tenth_h2h.evaluation.demo import demo_race

    path = demo_race(track=args.track, out=args.out, seconds=args.seconds, seed=args.seed)
    print(f"wrote {path}")
    return 0


def _scenarios(args: argparse.Namespace) -> int:
    from f1tenth_h2h.scenarios.standard_sets import make_standard_sets

    for path in make_standard_sets(args.tracks, Path(args.out)):
        print(f"wrote {path}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    import time

    from f1tenth_h2h.evaluation import evaluate
    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.sim.simulator import SimConfig

    scenarios = load_scenario_set(args.scenarios)
    if args.limit:
        scenarios = scenarios.subset(args.limit, seed=0)
    start = time.perf_counter()
    result = evaluate(args.ego, scenarios, workers=args.workers, backend=args.backend,
                      sim_config=SimConfig(beam_stride=args.beam_stride))
    elapsed = time.perf_counter() - start
    print(f"{args.ego} on {args.scenarios}: {len(result.records)} scenarios in {elapsed:.1f} s "
          f"({args.workers} workers, {1440 // args.beam_stride} beams)")
    print(result.summary_markdown())
    if args.csv:
        print(f"wrote {result.to_csv(args.csv)}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from f1tenth_h2h.policies.export import export_policy

    for out in args.output:
        print(f"wrote {export_policy(args.checkpoint, out)} (checked against the checkpoint)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="f1tenth-h2h", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    tracks = sub.add_parser("tracks", help="list, inspect or download tracks")
    tsub = tracks.add_subparsers(dest="tracks_command", required=True)
    tsub.add_parser("list", help="tracks available without a download").set_defaults(func=_tracks_list)
    show = tsub.add_parser("show", help="facts about one track (length, width, lines, lap times)")
    show.add_argument("name", help='a track name, folder, or "procedural:<seed>"')
    show.add_argument("--png", help="also draw the track into this PNG file")
    show.set_defaults(func=_tracks_show)
    dl = tsub.add_parser("download", help="download the public f1tenth_racetracks archive into the cache")
    dl.add_argument("--dest", help="folder to unpack into (default: the per-user cache)")
    dl.add_argument("--url", help="archive URL (default: the pinned commit)")
    dl.add_argument("--sha256", help="expected sha256 of the archive")
    dl.set_defaults(func=_tracks_download)

    bench = sub.add_parser("bench", help="print simulator throughput (two-car steps/s)")
    bench.add_argument("--track", default="procedural:0")
    bench.add_argument("--worlds", type=int, nargs="+", default=[1, 16, 256])
    bench.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    bench.set_defaults(func=_bench)

    demo = sub.add_parser("demo", help="race two Pure Pursuit cars and write a GIF")
    demo.add_argument("--track", default="procedural:7")
    demo.add_argument("--out", default="demo.gif")
    demo.add_argument("--seconds", type=float, default=8.0)
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=_demo)

    ev = sub.add_parser("evaluate", help="head-to-head evaluation of an ego agent over a scenario set")
    ev.add_argument("ego", help='agent spec: "pure_pursuit", "follow_the_gap", "lattice", "pkg.mod:Class", ...')
    ev.add_argument("scenarios", help='scenario set name or file, e.g. "austin_grid_v1"')
    ev.add_argument("--workers", type=int, default=2)
    ev.add_argument("--backend", choices=["local", "process", "ray"], default=None,
                    help="where chunks run (default: local for 1 worker, else a process pool)")
    ev.add_argument("--beam-stride", type=int, default=1, help="simulate every k-th of the 1440 beams")
    ev.add_argument("--limit", type=int, default=0, help="evaluate a seeded subset of this many scenarios")
    ev.add_argument("--csv", help="write per-scenario records to this CSV file")
    ev.set_defaults(func=_evaluate)

    ex = sub.add_parser("export", help="export an End2Race .ckpt to TorchScript (.pt) and/or ONNX (.onnx)")
    ex.add_argument("checkpoint", help="End2Race checkpoint (policy.ckpt of BC or PPO)")
    ex.add_argument("output", nargs="+", help="output files: .onnx = ONNX, anything else = TorchScript")
    ex.set_defaults(func=_export)

    sc = sub.add_parser("scenarios", help="write the standard scenario sets for tracks")
    sc.add_argument("tracks", nargs="+", help="track names")
    sc.add_argument("--out", default="scenario_sets")
    sc.set_defaults(func=_scenarios)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except F1TenthH2HError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
