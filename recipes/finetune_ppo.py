"""Fine-tune a BC End2Race policy with RecurrentPPO on the Austin grid (End2Race stage 3).

    F1TENTH_H2H_TRACKS=../shared/tracks python recipes/finetune_ppo.py --bc runs/bc/gru/policy.ckpt --out runs/ppo/gru
    python recipes/finetune_ppo.py --bc runs/bc/gru/policy.ckpt --out runs/ppo/quick --n-envs 64 --iterations 10 --lr 1e-4

Defaults are the paper's: one 8 s trajectory per scenario of the 720 Austin scenarios
per iteration, lr 1e-5, clip 0.2, GAE 0.99/0.95, reward 0.01·progress − 3·collision.
Rerun the same command to resume after the last finished iteration. Writes policy.ckpt
(an End2Race checkpoint, like BC's), curve.csv (safety/overtake per iteration), last.pt
(the resume state, loaded without unpickling) and TensorBoard events into --out.
"""
from __future__ import annotations

import argparse

from f1tenth_h2h.config_args import parse_config
from f1tenth_h2h.training.ppo import PPOConfig, finetune_ppo


def parse_args(argv: list[str] | None = None) -> tuple[argparse.Namespace, PPOConfig]:
    """The BC checkpoint and run folder, and the `PPOConfig` of the flags given (every field has one)."""
    required = {"bc": "BC checkpoint to start from (policy.ckpt of train_bc)",
                "out": "run folder (resumed if it holds the same run)"}
    return parse_config(PPOConfig, __doc__.split("\n")[0], argv, required=required,
                        aliases={"torch_threads": ["--threads"]})


def main() -> None:
    a, config = parse_args()
    result = finetune_ppo(a.bc, a.out, config)
    last = result.last
    print(f"{result.iterations} iterations: safety {last.get('safety_pct', float('nan')):.1f} %, "
          f"overtake {last.get('overtake_pct', float('nan')):.1f} % -> {result.policy_path}")


if __name__ == "__main__":
    main()
