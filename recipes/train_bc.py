"""Behaviour cloning of an End2Race network on expert demonstrations (End2Race stage 2).

    python recipes/train_bc.py --data runs/demos/austin_lattice --out runs/bc/gru             # paper settings
    python recipes/train_bc.py --data runs/demos/austin_lattice --out runs/bc/mlp --variant mlp --epochs 20 --lr 1e-3

Rerun the same command after an interruption: training resumes after the last saved
epoch (``--epochs`` may be raised to train longer). Writes policy.ckpt (best validation
loss), curve.csv, last.pt and TensorBoard events into --out.
"""
from __future__ import annotations

import argparse

from f1tenth_h2h.config_args import parse_config
from f1tenth_h2h.training.bc import BCConfig, train_bc


def parse_args(argv: list[str] | None = None) -> tuple[argparse.Namespace, BCConfig]:
    """The data and run folders, and the `BCConfig` of the flags given (every field has one)."""
    required = {"data": "demonstration dataset folder (recipes/collect_demos.py)",
                "out": "run folder (resumed if it holds the same run)"}
    return parse_config(BCConfig, __doc__.split("\n")[0], argv, required=required,
                        aliases={"num_threads": ["--threads"]})


def main() -> None:
    a, config = parse_args()
    result = train_bc(a.data, a.out, config)
    print(f"best epoch {result.best_epoch}: validation loss {result.best_val_loss:.5f} -> {result.policy_path}")


if __name__ == "__main__":
    main()
