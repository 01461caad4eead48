"""The f1tenth-h2h command line: tracks, evaluation, the benchmark suite, scenario sets, a demo race."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from f1tenth_h2h.errors import AgentError, F1TenthH2HError

AGENT_FORMS = ("an agent name (pure_pursuit, follow_the_gap, lattice, learned or a plugin's), "
               "pkg.module:Class, or a policy file (.ckpt, .pt, .onnx, .zip)")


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

        Image.fromarray(Renderer(track, camera="full", hud=False).draw(_start_state(track))).save(args.png)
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


def parse_agent_args(items: list[str], flag: str) -> dict[str, Any]:
    """``["k=v", ...]`` from a repeatable flag -> kwargs; each value read as JSON (numbers,
    true/false, null, lists), else kept as text."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise AgentError(f"{flag}: expected KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except ValueError:
            out[key.strip()] = value
    return out


def agent_from_args(text: str, items: list[str], flag: str):
    """The `AgentSpec` for an agent word and its ``--*-arg KEY=VALUE`` items."""
    from f1tenth_h2h.evaluation.report import AgentSpec

    return AgentSpec.from_text(text, parse_agent_args(items, flag))


def _evaluate(args: argparse.Namespace) -> int:
    import time

    from f1tenth_h2h.evaluation import evaluate
    from f1tenth_h2h.evaluation.head_to_head import agent_label
    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.sim.simulator import SimConfig

    ego = agent_from_args(args.ego, args.ego_arg, "--ego-arg")
    if args.opponent is None and args.opponent_arg:
        raise AgentError("--opponent-arg: given without --opponent (the scenarios' own opponents take no arguments)")
    opponent = agent_from_args(args.opponent, args.opponent_arg, "--opponent-arg") if args.opponent else None
    scenarios = load_scenario_set(args.scenarios)
    if args.limit:
        scenarios = scenarios.subset(min(args.limit, len(scenarios)), seed=0)
    start = time.perf_counter()
    result = evaluate(ego, scenarios, workers=args.workers, backend=args.backend,
                      sim_config=SimConfig(beam_stride=args.beam_stride), opponent=opponent)
    elapsed = time.perf_counter() - start
    print(f"{agent_label(ego)} vs {', '.join(result.opponents)} on {args.scenarios}: {len(result.records)} "
          f"scenarios in {elapsed:.1f} s ({args.workers} worker{'s' if args.workers != 1 else ''}, {1440 // args.beam_stride} beams)")
    print(result.summary_markdown())
    if args.csv:
        print(f"wrote {result.to_csv(args.csv)}")
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    from f1tenth_h2h.evaluation.benchmark import BASELINES, benchmark, format_tables
    from f1tenth_h2h.sim.simulator import SimConfig

    agent = agent_from_args(args.agent, args.agent_arg, "--agent-arg")
    tables = benchmark(agent, args.out, label=args.label, paper=args.paper,
                       baselines={} if args.no_baselines else BASELINES, tracks=args.tracks,
                       unseen_tracks=args.unseen_tracks, limit=args.limit, seed=args.seed, workers=args.workers,
                       sim_config=SimConfig(beam_stride=args.beam_stride))
    print(format_tables(tables, args.out))
    return 0


def _export(args: argparse.Namespace) -> int:
    from f1tenth_h2h.policies.export import export_policy

    for out in args.output:
        print(f"wrote {export_policy(args.checkpoint, out)} (checked against the checkpoint)")
    return 0


def _int_at_least(low: int):
    """An argparse type: an integer >= ``low``, else a usage error naming the value."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, but not the "None" of options that have none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or action.default is False or action.default == []:
            return action.help or ""
        if isinstance(action.default, (list, tuple)):  # as typed on the command line
            return f"{action.help} (default: {' '.join(map(str, action.default))})"
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """A parser whose help shows defaults; its subcommand parsers are of this class too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    from f1tenth_h2h import __version__
    from f1tenth_h2h.evaluation.tables import NOVEL_TRACKS, PAPER_TRACKS

    p = _Parser(prog="f1tenth-h2h", description=__doc__)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    tracks = sub.add_parser("tracks", help="list, inspect or download tracks")
    tsub = tracks.add_subparsers(dest="tracks_command", required=True)
    tsub.add_parser("list", help="tracks available without a download").set_defaults(func=_tracks_list)
    show = tsub.add_parser("show", help="facts about one track (length, width, lines, lap times)")
    show.add_argument("name", help='a track name, folder, or "procedural:<seed>"')
    show.add_argument("--png", help="also draw the track into this PNG file")
    show.set_defaults(func=_tracks_show)
    dl = tsub.add_parser("download", help="download the public f1tenth_racetracks archive into the cache")
    dl.add_argument("--dest", help="folder to unpack into (unset: the per-user cache)")
    dl.add_argument("--url", help="archive URL (unset: the pinned commit)")
    dl.add_argument("--sha256", help="expected sha256 of the archive (unset: the pinned one)")
    dl.set_defaults(func=_tracks_download)

    bench = sub.add_parser("bench", help="print simulator throughput (two-car steps/s)")
    bench.add_argument("--track", default="procedural:0", help="track to simulate")
    bench.add_argument("--worlds", type=_int_at_least(1), nargs="+", default=[1, 16, 256],
                       help="batch sizes to measure")
    bench.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    bench.set_defaults(func=_bench)

    demo = sub.add_parser("demo", help="race two Pure Pursuit cars and write a GIF")
    demo.add_argument("--track", default="procedural:7", help="track to race on")
    demo.add_argument("--out", default="demo.gif", help="GIF file to write")
    demo.add_argument("--seconds", type=float, default=8.0, help="race duration")
    demo.add_argument("--seed", type=int, default=0, help="scenario seed")
    demo.set_defaults(func=_demo)

    ev = sub.add_parser("evaluate", help="head-to-head evaluation of an ego agent over a scenario set")
    ev.add_argument("ego", help=f"the evaluated agent: {AGENT_FORMS}")
    ev.add_argument("scenarios", help='scenario set name or file, e.g. "austin_grid_v1"')
    _agent_arg(ev, "--ego-arg", "the ego")
    ev.add_argument("--opponent", help=f"drive every scenario's opponent with this agent instead ({AGENT_FORMS}); "
                    "unset: each scenario's own opponent")
    _agent_arg(ev, "--opponent-arg", "the --opponent")
    ev.add_argument("--workers", type=_int_at_least(1), default=2, help="evaluation processes")
    ev.add_argument("--backend", choices=["local", "process", "ray"], default=None,
                    help="where chunks run (unset: local for 1 worker, else a process pool)")
    ev.add_argument("--beam-stride", type=_int_at_least(1), default=1, help="simulate every k-th of the 1440 beams")
    ev.add_argument("--limit", type=_int_at_least(0), default=0,
                    help="evaluate a seeded subset of this many scenarios (0 = all)")
    ev.add_argument("--csv", help="write per-scenario records to this CSV file")
    ev.set_defaults(func=_evaluate)

    bm = sub.add_parser("benchmark", help="score card: the standard suite for one agent beside the shipped baselines",
                        description="Timed laps on the paper tracks, head-to-head on their 720-scenario grids and "
                        "against the unseen Follow-the-Gap opponent on the novel tracks, for AGENT and the built-in "
                        "baselines with the same settings; prints the paper-style tables and writes them (Markdown, "
                        "CSV, JSON, results.md) to --out, where finished cells are cached.")
    bm.add_argument("agent", help=f"the benchmarked agent: {AGENT_FORMS}")
    _agent_arg(bm, "--agent-arg", "the agent")
    bm.add_argument("--label", help="the agent's row label (unset: its name or its policy file's name)")
    bm.add_argument("--paper", choices=["expert", "bc", "ppo"], help="show this method's published numbers beside "
                    "the agent's rows")
    bm.add_argument("--limit", type=_int_at_least(0), default=0,
                    help="scenarios per grid, a seeded subset (0 = all: 720 per grid, 240 per Follow-the-Gap set)")
    bm.add_argument("--seed", type=int, default=0, help="seed of the --limit subset")
    bm.add_argument("--tracks", nargs="+", default=list(PAPER_TRACKS), help="tracks of the timed laps and grids")
    bm.add_argument("--unseen-tracks", nargs="+", default=list(NOVEL_TRACKS),
                    help="tracks of the Follow-the-Gap sets")
    bm.add_argument("--no-baselines", action="store_true", help="evaluate the agent alone")
    bm.add_argument("--out", default="benchmark", help="output folder (tables, records, cell cache)")
    bm.add_argument("--workers", type=_int_at_least(1), default=2, help="evaluation processes")
    bm.add_argument("--beam-stride", type=_int_at_least(1), default=1, help="simulate every k-th of the 1440 beams")
    bm.set_defaults(func=_benchmark)

    ex = sub.add_parser("export", help="export an End2Race .ckpt to TorchScript (.pt) and/or ONNX (.onnx)")
    ex.add_argument("checkpoint", help="End2Race checkpoint (policy.ckpt of BC or PPO)")
    ex.add_argument("output", nargs="+", help="output files: .onnx = ONNX, anything else = TorchScript")
    ex.set_defaults(func=_export)

    sc = sub.add_parser("scenarios", help="write the standard scenario sets for tracks")
    sc.add_argument("tracks", nargs="+", help="track names")
    sc.add_argument("--out", default="scenario_sets", help="output folder")
    sc.set_defaults(func=_scenarios)
    return p


def _agent_arg(parser: argparse.ArgumentParser, flag: str, whom: str) -> None:
    parser.add_argument(flag, action="append", default=[], metavar="KEY=VALUE",
                        help=f"constructor argument for {whom}, repeatable; VALUE is read as JSON, else as text")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler, not at exit
        return code
    except BrokenPipeError:
        # the reader (head, less) has gone: stop quietly, as other Unix tools do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except F1TenthH2HError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
