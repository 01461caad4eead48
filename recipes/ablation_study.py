"""What each change of our End2Race recipe adds, one at a time: the building blocks of the ablation table.

Every row of the table in docs/results.md is one chain of these commands (Austin, quick scale):

    # 1. demonstrations: the paper's expert, our teacher, our teacher + one DART repeat
    python recipes/ablation_study.py collect runs/abl/demos_paper
    python recipes/ablation_study.py collect runs/abl/demos_T  --teacher '{"keep_pace": 0.7, "side_bias": 0.05}'
    python recipes/ablation_study.py collect runs/abl/demos_TD --teacher '{"keep_pace": 0.7, "side_bias": 0.05}' --dart 1
    # 2. behaviour cloning (the quick preset's BC: 20 epochs, lr 1e-3 -> 1e-4, 8 episodes a batch)
    python recipes/ablation_study.py bc runs/abl/bc_T runs/abl/demos_T
    # 3. a DAgger round: the BC policy drives, the teacher labels and takes over; BC goes on over both
    python recipes/ablation_study.py dagger runs/abl/dagger_T runs/abl/bc_T/policy.ckpt --teacher '{...}'
    #    (--driving '{"hold": 80, "blend": 10}': when and how the teacher takes over, see LearnerDriving)
    python recipes/ablation_study.py bc runs/abl/bc_T_dag1 runs/abl/demos_T runs/abl/dagger_T \\
        --bc '{"epochs": 6, "lr": 3e-4, "lr_final": 1e-4}' --init runs/abl/bc_T/policy.ckpt
    #    BC options measured as rows: keep collided episodes but their last second, weight the
    #    steps near the other car (see BCConfig.collided_tail, near_weight)
    python recipes/ablation_study.py bc runs/abl/bc_tail runs/abl/demos_T runs/abl/dagger_T \\
        --bc '{"epochs": 4, "lr": 3e-4, "lr_final": 1e-4, "collided_tail": 1.0}' --init runs/abl/bc_T/policy.ckpt
    # 4. PPO from a BC policy, with a preset's PPO settings (field overrides as JSON)
    python recipes/ablation_study.py ppo runs/abl/ppo_ours runs/abl/bc_T_dag1/policy.ckpt --preset quick
    python recipes/ablation_study.py ppo runs/abl/ppo_std runs/abl/bc_T_dag1/policy.ckpt --preset quick \\
        --ppo '{"action_std": [0.05, 0.5]}'
    #    half the worlds on the mirror image of Austin ("Austin:mirror": every left-hander a right-hander)
    python recipes/ablation_study.py ppo runs/abl/ppo_mirror runs/abl/bc_T_dag1/policy.ckpt --preset quick \\
        --ppo '{"mirror": 0.5}'
    # 4b. pick a PPO run's policy on held-out scenarios: its start and its snapshots
    #     (--ppo '{"snapshot_every": 4}'), each on 256 random Austin starts that are not the grid's
    python recipes/ablation_study.py select runs/abl/ppo_ours runs/abl/bc_T_dag1/policy.ckpt --out runs/abl/select.json
    # 4c. a PPO policy leaning back toward its start in weight space (what PPOConfig.start_weight saves)
    python recipes/ablation_study.py interpolate runs/abl/ppo_half.ckpt runs/abl/ppo_ours/policy.ckpt \\
        runs/abl/bc_T_dag1/policy.ckpt --start-weight 0.5
    # 4d. the mean of several PPO seeds in weight space (a model soup)
    python recipes/ablation_study.py soup runs/abl/ppo_soup.ckpt runs/abl/ppo_s0/policy.ckpt runs/abl/ppo_s1/policy.ckpt
    # 5. the row: all 720 Austin scenarios (breakdown by cell and collision phase) + one lap per paper track
    python recipes/ablation_study.py eval runs/abl/bc_T_dag1/policy.ckpt --out runs/abl/rows/dagger.json
    #    the docs' full rows: the novel tracks' grids, the unseen opponent, laps from four standing starts
    python recipes/ablation_study.py eval runs/abl/bc_T_dag1/policy.ckpt --out runs/abl/rows/dagger.json \\
        --tracks Hockenheim MoscowRaceway Nuerburgring --unseen Hockenheim MoscowRaceway Nuerburgring \\
        --starts 0 100 200 300

    #    a report's per-cell guard: where PPO is below its BC start (safety, then overtakes)
    python recipes/ablation_study.py cells runs/end2race_quick/report/records --agent PPO --baseline BC

    # 6. how the passes fail: lateral room when level with the other car, who closes it in a sideswipe
    python recipes/ablation_study.py passes runs/abl/bc_T_dag1/policy.ckpt --out runs/abl/passes.json

``eval`` and ``passes`` also take an agent name (``lattice``) with ``--kwargs`` for the teacher rows.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from f1tenth_h2h.evaluation.tables import NOVEL_TRACKS, PAPER_TRACKS


def collect(args: argparse.Namespace) -> None:
    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.training.dataset import DemonstrationDataset
    from f1tenth_h2h.training.demonstrations import ActionNoise, collect_demonstrations

    teacher = json.loads(args.teacher)
    collect_demonstrations(load_scenario_set(args.set), args.out, expert="lattice", workers=args.workers,
                           chunk_size=40, expert_kwargs=teacher or None,
                           noise=ActionNoise(**json.loads(args.noise)) if args.dart else None, noise_repeats=args.dart,
                           progress=True)
    print(DemonstrationDataset(args.out).summary())


def dagger(args: argparse.Namespace) -> None:
    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.training.dataset import DemonstrationDataset
    from f1tenth_h2h.training.demonstrations import LearnerDriving, collect_demonstrations

    collect_demonstrations(load_scenario_set(args.set), args.out, expert="lattice", workers=args.workers,
                           chunk_size=40, expert_kwargs=json.loads(args.teacher) or None,
                           noise=LearnerDriving(args.policy, **json.loads(args.driving)), noise_repeats=1, clean=False, progress=True)
    print(DemonstrationDataset(args.out).summary())


def bc(args: argparse.Namespace) -> None:
    from f1tenth_h2h.training.bc import BCConfig, train_bc
    from f1tenth_h2h.training.pipeline import PRESETS

    config = dataclasses.replace(PRESETS["quick"].bc, num_threads=args.threads, init_from=args.init,
                                 **json.loads(args.bc))
    print(train_bc(args.data if len(args.data) > 1 else args.data[0], args.out, config))


def ppo(args: argparse.Namespace) -> None:
    from f1tenth_h2h.training.pipeline import PRESETS
    from f1tenth_h2h.training.ppo import finetune_ppo

    config = dataclasses.replace(PRESETS[args.preset].ppo, variant="gru", **json.loads(args.ppo))
    print(finetune_ppo(args.policy, args.out, config))


def select(args: argparse.Namespace) -> None:
    """Score the start policy, every snapshot and the final policy of a PPO run on sampled validation
    scenarios (random starts on the training track, never the grid's), and name the best by
    safety + overtakes: a choice that looks at neither the grid nor the laps the rows report."""
    from f1tenth_h2h.atomic import write_json
    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.policies.checkpoint import load_policy
    from f1tenth_h2h.scenarios.sampler import ScenarioSampler
    from f1tenth_h2h.scenarios.standard_sets import track_length

    run = Path(args.run)
    candidates = {"start": Path(args.start)}
    candidates.update({p.stem: p for p in sorted((run / "snapshots").glob("iter_*.ckpt"))})
    final = run / "policy.ckpt"
    if final.is_file() and f"iter_{load_policy(final)[1].get('iterations', -1):04d}" not in candidates:
        candidates["final"] = final  # the last snapshot is the final policy when the count divides
    if not candidates["start"].is_file() or len(candidates) == 1:
        raise SystemExit(f"select: need the start policy {candidates['start']} and {run}/snapshots or {final}")
    scenarios = ScenarioSampler([args.track], seed=args.seed, track_lengths=track_length,
                                id_prefix="validation").sample(args.scenarios)
    scores = {}
    for name, path in candidates.items():
        summary = evaluate("learned", scenarios, workers=args.workers, progress=False,
                           ego_kwargs={"path": str(path)}).summary
        scores[name] = {"path": str(path), "safety_pct": summary["safety_pct"],
                        "overtake_pct": summary["overtake_pct"], "mean_speed": summary["mean_speed"]}
        print(f"{name}: safety {summary['safety_pct']:.1f} %, overtakes {summary['overtake_pct']:.1f} %")
    best = max(scores, key=lambda k: scores[k]["safety_pct"] + scores[k]["overtake_pct"])
    print(f"best on {args.scenarios} validation scenarios (seed {args.seed}): {best} ({scores[best]['path']})")
    write_json(args.out, {"run": str(run), "track": args.track, "scenarios": args.scenarios, "seed": args.seed,
                          "scores": scores, "best": best})


def _agent_spec(agent: str, kwargs_json: str):
    """The agent a row names: a ``.ckpt`` path (a learned policy) or an agent name, with ``--kwargs``."""
    from f1tenth_h2h.evaluation.report import AgentSpec

    kwargs = json.loads(kwargs_json)
    return AgentSpec.coerce(("learned", {"path": agent, **kwargs}) if Path(agent).suffix else (agent, kwargs))


def evaluate_row(args: argparse.Namespace) -> None:
    """A table row: the full Austin grid with its breakdown, laps, and optionally the novel tracks.

    Every scenario's record goes to ``<out stem>_records/`` beside the row (``Austin_records.csv``,
    ``<track>_records.csv``, ``<track>_ftg_records.csv``), so a row's failures can be looked at later;
    the unseen opponent's pool gets the same breakdown as Austin (``unseen_breakdown``)."""
    from f1tenth_h2h.atomic import write_json
    from f1tenth_h2h.evaluation.breakdown import breakdown, breakdown_markdown, read_records_csv
    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.evaluation.tables import head_to_head_table, track_scenarios, unseen_opponent_table
    from f1tenth_h2h.evaluation.timed_trial import timed_trial

    spec = _agent_spec(args.agent, args.kwargs)
    grid, _ = track_scenarios("Austin", "grid", limit=args.limit)
    t0 = time.time()
    res = evaluate(spec, grid, workers=args.workers, progress=True)
    records_dir = Path(args.out).with_name(Path(args.out).stem + "_records")
    res.to_csv(records_dir / "Austin_records.csv")
    print(f"Austin grid ({len(grid)}): safety {res.summary['safety_pct']:.1f} %, "
          f"overtakes {res.summary['overtake_pct']:.1f} %, mean speed {res.summary['mean_speed']:.2f} m/s "
          f"({time.time() - t0:.0f} s)")
    print(breakdown_markdown(res.records))
    row = {"agent": args.agent, "kwargs": json.loads(args.kwargs), "limit": args.limit, "summary": res.summary,
           "breakdown": breakdown(res.records)}
    if args.tracks:
        row["tracks"] = {r["track"]: r for r in head_to_head_table(spec, args.tracks, workers=args.workers,
                                                                       limit=args.limit, out_dir=records_dir)}
        for r in row["tracks"].values():
            print(f"{r['track']} grid: safety {r['safety_pct']:.1f} %, overtakes {r['overtake_pct']:.1f} %")
    if args.unseen:
        row["unseen"] = {r["track"]: r for r in unseen_opponent_table(spec, args.unseen, workers=args.workers,
                                                                          limit=args.limit, out_dir=records_dir)}
        pool = [rec for track in args.unseen for rec in read_records_csv(records_dir / f"{track}_ftg_records.csv")]
        row["unseen_breakdown"] = breakdown(pool)
        print("Follow-the-Gap, the novel tracks together:\n" + breakdown_markdown(pool))
        for r in row["unseen"].values():
            print(f"Follow-the-Gap, {r['track']}: safety {r['safety_pct']:.1f} %, overtakes {r['overtake_pct']:.1f} %")
    laps: dict[str, dict] = {}
    by_start: dict[str, dict[str, dict]] = {}
    for track in args.laps:
        for s0 in args.starts:
            r = timed_trial(spec, track, s0=s0)
            lap = {"completed": bool(r["completed"]), "lap_time": float(r["lap_time"]),
                   "mean_speed": float(r["mean_speed"])}
            by_start.setdefault(track, {})[f"{s0:g}"] = lap
            laps.setdefault(track, lap)  # the first start's lap: the row's lap column
            print(f"lap {track} from s0 = {s0:g} m: " + (f"{r['lap_time']:.1f} s" if r["completed"] else "crash")
                  + f", {r['mean_speed']:.2f} m/s")
    done = sum(lap["completed"] for starts in by_start.values() for lap in starts.values())
    if len(args.starts) > 1:
        print(f"laps completed: {done} of {len(args.laps) * len(args.starts)}")
    write_json(args.out, {**row, "laps": laps, "laps_by_start": by_start, "laps_completed": done})


def passes(args: argparse.Namespace) -> None:
    """How much lateral room the agent leaves in its passes, per grid cell, and who closes it in a sideswipe."""
    from tqdm.auto import tqdm

    from f1tenth_h2h.atomic import write_json
    from f1tenth_h2h.errors import ScenarioError
    from f1tenth_h2h.evaluation.episode import run_episode
    from f1tenth_h2h.evaluation.passes import pass_geometry, summarise_passes
    from f1tenth_h2h.evaluation.tables import track_scenarios
    from f1tenth_h2h.sim.simulator import SimConfig

    spec = _agent_spec(args.agent, args.kwargs)
    grid, _ = track_scenarios(args.track, "grid")
    dt = SimConfig().control_dt
    cells = {}
    for cell in args.cells:
        line, alpha = cell.split(":")
        try:
            scenarios = list(grid.filter(r_opp=line, alpha_opp=float(alpha)))[::args.every]
        except ScenarioError:  # the filter selects nothing
            raise SystemExit(f"passes: the {args.track} grid has no cell {cell!r} (LINE:ALPHA, e.g. center:0.8)")
        rows = []
        for sc in tqdm(scenarios, desc=cell, unit="episode"):
            ep = run_episode(spec.agent, sc, ego_kwargs=spec.kwargs)
            outcome = ep["outcome"].get("outcome")
            rows.append({**pass_geometry(ep["track"], ep["ego"], ep["opponent"], dt, outcome == "collision"),
                         "outcome": outcome, "scenario_id": sc.scenario_id})
        cells[cell] = {"summary": summarise_passes(rows), "episodes": rows}
        m = cells[cell]["summary"]
        print(f"{cell}: {m['episodes']} episodes, level in {m['level']}, alongside collisions "
              f"{m['alongside_collisions']}; separation when level {m['entry_separation']:.2f} m, least "
              f"{m['min_separation']:.2f} m; in a sideswipe the ego closes at {m['ego_closing']:.2f} m/s, the "
              f"opponent at {m['opponent_closing']:.2f} m/s; the ego already ahead in {m['ego_ahead']}")
    write_json(args.out, {"agent": args.agent, "kwargs": dict(spec.kwargs), "track": args.track,
                          "every": args.every, "cells": cells})


def cells(args: argparse.Namespace) -> None:
    """The cells where one agent of a report scores below another (PPO against its BC start),
    over every records file both have (``<records>/<agent>/<track>_<grid|ftg>.csv``)."""
    from f1tenth_h2h.evaluation.breakdown import breakdown, cells_below, read_records_csv

    records = Path(args.records)
    files = sorted((records / args.agent).glob("*.csv"))
    pairs = [(f, records / args.baseline / f.name) for f in files if (records / args.baseline / f.name).is_file()]
    if not pairs:
        raise SystemExit(f"cells: no records file that both {records / args.agent} and {records / args.baseline} have")
    for metric in ("safety_pct", "overtake_pct"):
        below, total = [], 0
        for mine, theirs in pairs:
            ours, base = read_records_csv(mine), read_records_csv(theirs)
            total += len(breakdown(ours)) - 1  # the cells, not the "all" row
            below += [(mine.stem, r) for r in cells_below(ours, base, metric)]
        print(f"{args.agent} below {args.baseline} in {metric}: {len(below)} of {total} cells")
        for name, r in below:
            print(f"  {name} {r['r_opp']} α {r['alpha_opp']:g}: {r[metric]:.1f} against {r['baseline_' + metric]:.1f}"
                  f" ({r['episodes']} scenarios)")


def interpolate(args: argparse.Namespace) -> None:
    """``(1 − w)·policy + w·start`` in weight space, saved as a checkpoint that records both."""
    from f1tenth_h2h.errors import PolicyError
    from f1tenth_h2h.fingerprints import sha256_file
    from f1tenth_h2h.policies.checkpoint import load_policy, save_policy
    from f1tenth_h2h.policies.network import interpolate_networks

    try:
        policy, info = load_policy(args.policy)
        start, _ = load_policy(args.start)
        net = interpolate_networks(policy, start, args.start_weight)
    except PolicyError as err:
        raise SystemExit(f"interpolate: {err}")
    save_policy(args.out, net, info={**info, "interpolated": {
        "policy": args.policy, "policy_sha256": sha256_file(args.policy), "start": args.start,
        "start_sha256": sha256_file(args.start), "start_weight": args.start_weight}})
    print(f"wrote {args.out}: {1 - args.start_weight:g} x {args.policy} + {args.start_weight:g} x {args.start}")


def soup(args: argparse.Namespace) -> None:
    """The uniform mean of several policies in weight space, saved as a checkpoint that records them."""
    from f1tenth_h2h.errors import PolicyError
    from f1tenth_h2h.policies.checkpoint import save_soup

    try:
        save_soup(args.out, args.policies)
    except PolicyError as err:
        raise SystemExit(f"soup: {err}")
    print(f"wrote {args.out}: the mean of {len(args.policies)} policies")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0], epilog=__doc__.split("\n", 2)[2],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    teacher = dict(default="{}", help="LatticePlanner options of the teacher, JSON ({} = the paper's expert)")

    c = sub.add_parser("collect", help="record demonstrations")
    c.add_argument("out")
    c.add_argument("--teacher", **teacher)
    c.add_argument("--dart", type=int, default=0, help="noise-injected repeats per scenario")
    c.add_argument("--noise", default="{}",
                   help="ActionNoise field overrides of the repeats, JSON (e.g. '{\"push\": 0.03}')")
    d = sub.add_parser("dagger", help="one DAgger round: the policy drives, the teacher labels and takes over")
    d.add_argument("out")
    d.add_argument("policy")
    d.add_argument("--teacher", **teacher)
    d.add_argument("--driving", default="{}", help="LearnerDriving options (steer_gap, speed_gap, hold, blend), JSON")
    for q in (c, d):
        q.add_argument("--set", default="austin_grid_v1")
        q.add_argument("--workers", type=int, default=2)
    b = sub.add_parser("bc", help="behaviour cloning (the quick preset's settings, overridable)")
    b.add_argument("out")
    b.add_argument("data", nargs="+", help="demonstration folders, trained on together")
    b.add_argument("--bc", default="{}", help="BCConfig field overrides, JSON")
    b.add_argument("--init", default=None, help="start from this .ckpt")
    b.add_argument("--threads", type=int, default=1)
    o = sub.add_parser("ppo", help="PPO fine-tuning with a preset's PPO settings")
    o.add_argument("out")
    o.add_argument("policy")
    o.add_argument("--preset", default="quick")
    o.add_argument("--ppo", default="{}", help="PPOConfig field overrides, JSON")
    v = sub.add_parser("select", help="score a PPO run's start, snapshots and final policy on validation scenarios")
    v.add_argument("run", help="the PPO run folder")
    v.add_argument("start", help="the .ckpt the run started from")
    v.add_argument("--out", required=True, help="scores JSON")
    v.add_argument("--track", default="Austin")
    v.add_argument("--scenarios", type=int, default=256, help="random scenarios (the grid's lines and α, any start)")
    v.add_argument("--seed", type=int, default=1, help="the sampler's seed")
    v.add_argument("--workers", type=int, default=2)
    i = sub.add_parser("interpolate", help="a policy leaning back toward its start in weight space (WiSE-FT)")
    i.add_argument("out", help="the .ckpt to write")
    i.add_argument("policy", help="the fine-tuned .ckpt")
    i.add_argument("start", help="the .ckpt it started from")
    i.add_argument("--start-weight", type=float, default=0.5, help="w in (1 - w)·policy + w·start")
    s = sub.add_parser("soup", help="the mean of several policies in weight space (a model soup of PPO seeds)")
    s.add_argument("out", help="the .ckpt to write")
    s.add_argument("policies", nargs="+", help="the .ckpt files to average (one architecture)")
    e = sub.add_parser("eval", help="a table row: the full Austin grid and one lap per track")
    e.add_argument("agent", help="a .ckpt or an agent name")
    e.add_argument("--kwargs", default="{}", help="agent options, JSON")
    e.add_argument("--out", required=True, help="row JSON")
    e.add_argument("--laps", nargs="*", default=list(PAPER_TRACKS))
    e.add_argument("--starts", nargs="+", type=float, default=[0.0],
                   help="standing starts (centre-line arc length, m) of each lap; the docs' rows use 0 100 200 300")
    e.add_argument("--tracks", nargs="*", default=[], choices=NOVEL_TRACKS,
                   help="also the full head-to-head grid (720) of these tracks")
    e.add_argument("--unseen", nargs="*", default=[], choices=NOVEL_TRACKS,
                   help="also the unseen Follow-the-Gap opponent's sets (240 each) of these tracks, and their pool")
    e.add_argument("--limit", type=int, default=0,
                   help="a seeded subset of this many scenarios of each set, for a quick look (0: all, as in the docs)")
    e.add_argument("--workers", type=int, default=2)
    g = sub.add_parser("passes", help="lateral room in the passes, per grid cell (f1tenth_h2h.evaluation.passes)")
    g.add_argument("--track", default="Austin")
    g.add_argument("agent", help="a .ckpt or an agent name")
    g.add_argument("--kwargs", default="{}", help="agent options, JSON")
    g.add_argument("--out", required=True, help="JSON of every episode's pass geometry")
    g.add_argument("--cells", nargs="+", default=["center:0.8", "left:0.8", "center:0.4"],
                   help="LINE:ALPHA cells of the grid")
    g.add_argument("--every", type=int, default=4, help="every Nth scenario of a cell (80 each)")
    k = sub.add_parser("cells", help="the cells where one agent of a report is below another (PPO against BC)")
    k.add_argument("records", help="a report's records/ folder (runs/<run>/report/records)")
    k.add_argument("--agent", default="PPO", help="the agent's folder in it")
    k.add_argument("--baseline", default="BC", help="the folder of the agent to compare with")
    args = p.parse_args()
    {"collect": collect, "dagger": dagger, "bc": bc, "ppo": ppo, "select": select,
     "interpolate": interpolate, "soup": soup, "eval": evaluate_row,
     "passes": passes, "cells": cells}[args.command](args)


if __name__ == "__main__":
    main()
