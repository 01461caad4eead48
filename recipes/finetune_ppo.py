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

from f1tenth_h2h.training.ppo import PPOConfig, finetune_ppo


def main() -> None:
    d = PPOConfig()
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bc", required=True, help="BC checkpoint to start from (policy.ckpt of train_bc)")
    p.add_argument("--out", required=True, help="run folder (resumed if it holds the same run)")
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--n-envs", type=int, default=None, help="worlds per iteration (default: every scenario, 720)")
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--n-epochs", type=int, default=d.n_epochs, help="passes over each rollout")
    p.add_argument("--batch-size", type=int, default=None, help="minibatch in steps (default: the whole rollout)")
    p.add_argument("--critic", choices=["shared", "separate"], default=d.critic)
    p.add_argument("--scenarios", default=d.scenarios, help="scenario-set name or JSON path")
    p.add_argument("--track", default=d.track)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--device", default=d.device, help="auto, cpu, cuda")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    a = p.parse_args()
    config = PPOConfig(track=a.track, scenarios=a.scenarios, n_envs=a.n_envs, iterations=a.iterations, lr=a.lr,
                       n_epochs=a.n_epochs, batch_size=a.batch_size, critic=a.critic, seed=a.seed, device=a.device,
                       torch_threads=a.threads)
    result = finetune_ppo(a.bc, a.out, config)
    last = result.last
    print(f"{result.iterations} iterations: safety {last.get('safety_pct', float('nan')):.1f} %, "
          f"overtake {last.get('overtake_pct', float('nan')):.1f} % -> {result.policy_path}")


if __name__ == "__main__":
    main()
