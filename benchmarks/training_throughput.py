"""PPO fine-tuning throughput: rollout and update samples per second, measured apart (issue 10).

    python benchmarks/training_throughput.py [--envs 64] [--steps 320] [--epochs 4] [--batch 2560]
                                             [--sequence-steps 80]
                                             [--threads 2] [--iterations 2]

One iteration = a rollout of ``envs × steps`` samples (the End2Race GRU policy driving the
batched VecEnv on Austin's grid, Pure Pursuit opponents) and a RecurrentPPO update of
``epochs`` passes in minibatches of ``batch`` samples, on the paper's 850,556-parameter
network (fresh weights: the cost does not depend on them). Prints samples/s of the
rollout, of the update, and end to end; the first iteration is a warm-up and not counted.
"""
from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--track", default="Austin" if os.environ.get("F1TENTH_H2H_TRACKS") else "procedural:0")
    p.add_argument("--envs", type=int, default=64, help="worlds per rollout")
    p.add_argument("--steps", type=int, default=320, help="steps per world per rollout")
    p.add_argument("--epochs", type=int, default=4, help="PPO epochs per update")
    p.add_argument("--batch", type=int, default=2560, help="minibatch size in samples")
    p.add_argument("--sequence-steps", type=int, default=None,
                   help="cut the update's sequences every this many steps (PPOConfig.sequence_steps)")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--iterations", type=int, default=2, help="timed iterations after one warm-up")
    args = p.parse_args()

    import numpy as np
    import torch

    from f1tenth_h2h.envs.vec_env import H2HVecEnv
    from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig
    from f1tenth_h2h.policies.sb3_policy import recurrent_ppo_from_network
    from f1tenth_h2h.scenarios import load_scenario_set
    from f1tenth_h2h.training.rollout_buffer import use_episode_spanning_buffer

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.track.startswith("procedural"):
        scenarios = None
    else:
        scenarios = list(load_scenario_set(f"{args.track.lower()}_grid_v1"))
    env = H2HVecEnv(args.track, args.envs, scenarios, seed=0)
    model = recurrent_ppo_from_network(End2RaceNet(NetworkConfig()), env, learning_rate=1e-5, n_steps=args.steps,
                                       batch_size=args.batch, n_epochs=args.epochs, seed=0, device="cpu", verbose=0)
    use_episode_spanning_buffer(model, args.sequence_steps)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    samples = args.envs * args.steps
    print(f"track {args.track}: {args.envs} worlds x {args.steps} steps = {samples} samples per iteration; "
          f"update {args.epochs} epochs x minibatch {args.batch}; torch threads {args.threads}")
    from stable_baselines3.common.callbacks import BaseCallback

    class _Nothing(BaseCallback):
        def _on_step(self) -> bool:
            return True

    callback = _Nothing()
    model._setup_learn(samples * (args.iterations + 1), callback=callback)
    callback.init_callback(model)
    rollout_s, update_s = [], []
    for it in range(args.iterations + 1):
        t0 = time.perf_counter()
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=args.steps)
        t1 = time.perf_counter()
        model.train()
        t2 = time.perf_counter()
        if it:  # the first is a warm-up (numba compile, allocator)
            rollout_s.append(t1 - t0)
            update_s.append(t2 - t1)
        print(f"  iteration {it}{' (warm-up)' if not it else ''}: rollout {t1 - t0:.2f} s, update {t2 - t1:.2f} s")
    r, u = float(np.mean(rollout_s)), float(np.mean(update_s))
    print(f"rollout  {samples / r:8.0f} samples/s ({r:.2f} s)")
    print(f"update   {samples / u:8.0f} samples/s ({u:.2f} s for {args.epochs} epochs)")
    print(f"overall  {samples / (r + u):8.0f} samples/s ({r + u:.2f} s per iteration)")


if __name__ == "__main__":
    main()
