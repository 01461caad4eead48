"""Behaviour cloning of an End2Race network on expert demonstrations (End2Race stage 2).

    python recipes/train_bc.py --data runs/demos/austin_lattice --out runs/bc/gru             # paper settings
    python recipes/train_bc.py --data runs/demos/austin_lattice --out runs/bc/mlp --variant mlp --epochs 20 --lr 1e-3

Rerun the same command after an interruption: training resumes after the last saved
epoch (``--epochs`` may be raised to train longer). Writes policy.ckpt (best validation
loss), curve.csv, last.pt and TensorBoard events into --out.
"""
from __future__ import annotations

import argparse

from f1tenth_h2h.policies.network import VARIANTS
from f1tenth_h2h.training.bc import BCConfig, train_bc


def main() -> None:
    d = BCConfig()
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="demonstration dataset folder (recipes/collect_demos.py)")
    p.add_argument("--out", required=True, help="run folder (resumed if it holds the same run)")
    p.add_argument("--variant", choices=list(VARIANTS), default=d.variant)
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--batch-size", type=int, default=d.batch_size, help="whole episodes per step")
    p.add_argument("--val-fraction", type=float, default=d.val_fraction)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--device", default=d.device, help="auto, cpu, cuda")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    a = p.parse_args()
    config = BCConfig(variant=a.variant, epochs=a.epochs, lr=a.lr, batch_size=a.batch_size,
                      val_fraction=a.val_fraction, seed=a.seed, device=a.device, num_threads=a.threads)
    result = train_bc(a.data, a.out, config)
    print(f"best epoch {result.best_epoch}: validation loss {result.best_val_loss:.5f} -> {result.policy_path}")


if __name__ == "__main__":
    main()
