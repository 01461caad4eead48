"""What each change of our End2Race recipe adds, one at a time, on the full Austin grid plus laps.

    python recipes/ablation_study.py [--out runs/ablation] [--rows paper teacher dart ppo_paper ppo_ours]
                                     [--lap-tracks Austin Hockenheim MoscowRaceway Nuerburgring]

Rows, each one change on top of the row before (the quick preset's scale throughout):

* ``paper``: the paper's method: the paper's lattice expert, BC (20 epochs);
* ``teacher``: our teacher (``keep_pace``, ``side_bias``; `QUICK_TEACHER`) records the demos;
* ``dart``: plus one noise-injected repeat of every demonstration (`ActionNoise`);
* ``ppo_paper``: RecurrentPPO on the ``dart`` BC with the paper method's quick PPO settings;
* ``ppo_ours``: the same with our PPO settings (the ``quick`` preset's: critic learning rate,
  value warm-up until the critic explains the returns).

Every row's policy is evaluated on all 720 Austin scenarios (safety, overtakes, collisions by
phase, `f1tenth_h2h.evaluation.breakdown`) and one timed lap per track. Each row trains in
``<out>/<row>/`` with the pipeline's own stages, so rows resume and share nothing by accident;
the table goes to ``<out>/ablation.md`` and ``.json``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

ROWS = ("paper", "teacher", "dart", "ppo_paper", "ppo_ours")


def row_preset(row: str):
    """The pipeline preset that trains ``row``, and which stage's policy it evaluates."""
    from f1tenth_h2h.training.pipeline import PRESETS

    quick, paper = PRESETS["quick"], PRESETS["quick_paper"]
    no_dart = dataclasses.replace(quick, demo_noise=None, demo_noise_repeats=0)
    presets = {
        "paper": (dataclasses.replace(paper, name="ablation_paper"), "bc"),
        "teacher": (dataclasses.replace(no_dart, name="ablation_teacher"), "bc"),
        "dart": (dataclasses.replace(quick, name="ablation_dart"), "bc"),
        "ppo_paper": (dataclasses.replace(quick, name="ablation_dart", ppo=paper.ppo), "ppo"),
        "ppo_ours": (dataclasses.replace(quick, name="ablation_dart"), "ppo"),
    }
    return presets[row]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="runs/ablation", help="folder of the rows' runs and the table")
    p.add_argument("--rows", nargs="+", choices=ROWS, default=list(ROWS))
    p.add_argument("--lap-tracks", nargs="+", default=["Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring"])
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()

    from f1tenth_h2h.atomic import write_json
    from f1tenth_h2h.evaluation.breakdown import PHASES, breakdown
    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.evaluation.tables import track_scenarios
    from f1tenth_h2h.evaluation.timed_trial import timed_trial
    from f1tenth_h2h.training.pipeline import RunPaths, stage_bc, stage_demos
    from f1tenth_h2h.training.ppo import finetune_ppo

    out = Path(args.out)
    grid, _ = track_scenarios("Austin", "grid")
    results_path = out / "ablation.json"
    results = json.loads(results_path.read_text()) if results_path.is_file() else {}
    for row in args.rows:
        preset, stage = row_preset(row)
        # BC rows train in their own folder; the PPO rows share the dart row's demos and BC
        paths = RunPaths(out / ("dart" if stage == "ppo" else row))
        t0 = time.time()
        stage_demos(preset, paths, workers=args.workers)
        stage_bc(preset, paths)
        policy = paths.bc("gru") / "policy.ckpt"
        if stage == "ppo":
            policy = finetune_ppo(policy, out / row / "ppo", dataclasses.replace(preset.ppo, variant="gru")).policy_path
        spec = ("learned", {"path": str(policy)})
        res = evaluate(spec, grid, workers=args.workers, progress=True)
        total = breakdown(res.records)[-1]
        laps = {t: timed_trial(spec, t) for t in args.lap_tracks}
        results[row] = {
            "policy": str(policy), "safety_pct": total["safety_pct"], "overtake_pct": total["overtake_pct"],
            **{p: total[p] for p in PHASES}, "mean_speed": res.summary["mean_speed"],
            "laps": {t: {"completed": bool(r["completed"]), "lap_time": float(r["lap_time"]),
                         "mean_speed": float(r["mean_speed"])} for t, r in laps.items()},
            "seconds": round(time.time() - t0, 1),
        }
        write_json(results_path, results)
        print(f"[ablation] {row}: safety {total['safety_pct']:.1f} %, overtakes {total['overtake_pct']:.1f} %", flush=True)
    lines = ["| row | safety % | overtake % | " + " | ".join(PHASES) + " | laps done | lap s / m/s per track |",
             "|---|---|---|" + "---|" * len(PHASES) + "---|---|"]
    for row in [r for r in ROWS if r in results]:
        r = results[row]
        laps = "; ".join(f"{t}: {v['lap_time']:.1f} / {v['mean_speed']:.1f}" if v["completed"] else f"{t}: crash"
                         for t, v in r["laps"].items())
        done = sum(v["completed"] for v in r["laps"].values())
        lines.append(f"| {row} | {r['safety_pct']:.1f} | {r['overtake_pct']:.1f} | "
                     + " | ".join(str(r[p]) for p in PHASES) + f" | {done}/{len(r['laps'])} | {laps} |")
    (out / "ablation.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
