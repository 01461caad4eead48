"""Ship a run's final End2Race policy as the package's built-in ``make_agent("end2race")``.

    python recipes/ship_racer.py runs/end2race_quick --command "python recipes/end2race.py --preset quick"

Copies ``<run>/ppo/gru/policy.ckpt`` (or ``--policy``) to
``f1tenth_h2h/policies/weights/end2race_quick.ckpt`` and writes ``MODEL_CARD.md`` beside it:
the command and seed that made it, the versions, the run's tables (from ``<run>/report``),
and a check subset (seeded scenarios of the offline procedural grid) with the outcomes the
weights gave on it, which ``tests/test_end2race_agent.py`` replays.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import shutil
from pathlib import Path

CHECK_SET, CHECK_LIMIT, CHECK_SEED = "procedural_grid_v1", 24, 0
"""The subset the model card records and the test replays (offline: procedural tracks)."""


def _shown(path: Path) -> str:
    """``path`` as the card shows it: relative to the working directory when inside it."""
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def check_outcomes(policy: Path) -> list[dict]:
    """The policy's outcome on each scenario of the check subset (scenario id, outcome, gap)."""
    from f1tenth_h2h.evaluation.head_to_head import evaluate
    from f1tenth_h2h.scenarios import load_scenario_set

    scenarios = load_scenario_set(CHECK_SET).subset(CHECK_LIMIT, seed=CHECK_SEED)
    res = evaluate("learned", scenarios, workers=1, progress=False, ego_kwargs={"path": str(policy)})
    return [{"scenario_id": r["scenario_id"], "outcome": r["outcome"], "gap": round(float(r["gap"]), 3)}
            for r in res.records]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("run", help="pipeline run folder")
    p.add_argument("--policy", default=None, help="checkpoint to ship (default: <run>/ppo/gru/policy.ckpt)")
    p.add_argument("--command", required=True, help="the exact command that made the run (recorded in the card)")
    args = p.parse_args()

    from f1tenth_h2h.agents.end2race import MODEL_CARD, WEIGHTS
    from f1tenth_h2h.atomic import atomic_write
    from f1tenth_h2h.policies.checkpoint import load_policy

    run = Path(args.run)
    policy = Path(args.policy) if args.policy else run / "ppo" / "gru" / "policy.ckpt"
    _, info = load_policy(policy)
    record = json.loads((run / "pipeline.json").read_text())
    WEIGHTS.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(policy, WEIGHTS)
    digest = hashlib.sha256(WEIGHTS.read_bytes()).hexdigest()
    outcomes = check_outcomes(WEIGHTS)
    report = run / "report"
    tables = "\n".join(f"### {name}\n\n{(report / f'{name}.md').read_text().strip()}\n"
                       for name in ("head_to_head", "timed_trials", "unseen_opponent")
                       if (report / f"{name}.md").is_file())
    stages = ", ".join(f"{k} {v['seconds']:.0f} s" for k, v in record.get("stages", {}).items())
    ppo = info.get("ppo_config", {})
    expert = record.get("preset", {}).get("expert_kwargs") or {}
    teacher = ", ".join(f"`{k}={v}`" for k, v in expert.items()) or "the paper's settings"
    bc = record.get("preset", {}).get("bc") or {}
    mirrored = (f" (a share {bc['mirror']:g} of the windows beyond {bc.get('mirror_distance', 0):g} m of the other car "
                "trained as their mirror image, `mirror`)") if bc.get("mirror") else ""
    ppo_options = ([f"visiting the scenarios its start failed {ppo['focus']} times a pass (`focus`)"]
                   if ppo.get("focus", 1) > 1 else [])
    if ppo.get("mirror"):
        ppo_options.append(f"a share {ppo['mirror']:g} of its worlds on the mirror image of the track "
                           f"(`mirror`, `load_track(\"{ppo.get('track') or 'Austin'}:mirror\")`)")
    if ppo.get("noise_tau"):
        ppo_options.append(f"exploring with noise correlated over {ppo['noise_tau']:g} s (`noise_tau`)")
    ppo_clause = f" {', '.join(ppo_options)}" if ppo_options else ""
    lean = (f", its saved weights {1 - ppo['start_weight']:g} PPO's and {ppo['start_weight']:g} the BC start's "
            "(`start_weight`)") if ppo.get("start_weight") else ""
    card = f"""# Model card: `make_agent("end2race")`

The End2Race GRU policy (850,556 parameters; LiDAR 180 beams + own speed -> steer, speed)
that `{args.command}` produced, shipped so that third-party agents can race a strong learned
opponent with no training. Loaded with `torch.load(weights_only=True)`.

* weights: `end2race_quick.ckpt`, sha256 `{digest}`
* made by: `{args.command}` (preset `{record['preset']['name']}`, every seed {info.get('seed', 0)}),
  f1tenth_h2h {record.get('package')}, Python {record.get('python')}; stage times: {stages}
* from: `{_shown(policy)}` (stage `{info.get('stage')}`, {info.get('iterations', info.get('epoch'))}
  {'iterations' if info.get('stage') == 'ppo' else 'epochs'})
* training: demonstrations of our teacher (the lattice expert with {teacher}) and
  noise-injected repeats on Austin's 720 scenarios, behaviour cloning{mirrored}, RecurrentPPO{ppo_clause}{lean}; see
  `docs/results.md` for the ablation.

## Its tables (full scenario grids, from the run's report)

{tables}
## Check subset

`{CHECK_SET}`, `subset({CHECK_LIMIT}, seed={CHECK_SEED})`, replayed by `tests/test_end2race_agent.py`:

```json
{json.dumps(outcomes, indent=1)}
```
"""
    atomic_write(MODEL_CARD, lambda f: f.write(card), mode="w")
    print(f"shipped {policy} -> {WEIGHTS} ({WEIGHTS.stat().st_size / 1e6:.1f} MB); card {MODEL_CARD}")


if __name__ == "__main__":
    main()
