"""A learning rate of its own for the fresh critic of a PPO fine-tune.

Fine-tuning a BC actor needs a tiny actor learning rate (1e-5 in the paper), but the
value head starts from scratch: at the actor's rate it never fits within a short run
(explained variance -0.03 -> 0.23 over 16 iterations, issue 10), and the advantages
PPO then follows are mostly noise. SB3 keeps one optimizer whose every parameter group
gets the schedule's rate each update; here the optimizer gets two groups, actor and
critic, and the critic's rate is the actor's times ``critic_lr_scale``.
"""
from __future__ import annotations

import types
from typing import Any


def split_parameters(policy: Any) -> tuple[list, list]:
    """``(actor, critic)``: the actor's parameters (`actor_modules` and ``log_std``) and the
    rest, each in ``policy.parameters()`` order."""
    actor_ids = {id(p) for m in policy.actor_modules() for p in m.parameters()} | {id(policy.log_std)}
    params = list(policy.parameters())
    return [p for p in params if id(p) in actor_ids], [p for p in params if id(p) not in actor_ids]


def use_critic_learning_rate(model: Any, critic_lr_scale: float) -> None:
    """Give ``model`` (a RecurrentPPO on an `End2RacePolicy`) a critic rate of ``critic_lr_scale`` x the actor's.

    Rebuilds the policy's optimizer with an ``actor`` and a ``critic`` parameter group
    (call it before loading an optimizer state saved from such a model) and makes
    ``model._update_learning_rate`` set both groups. A scale of 1 is SB3's behaviour.
    """
    policy = model.policy
    actor, critic = split_parameters(policy)
    lr = model.lr_schedule(1.0)
    kwargs = dict(policy.optimizer_kwargs or {})
    policy.optimizer = policy.optimizer_class(
        [{"params": actor, "name": "actor", "lr_scale": 1.0},
         {"params": critic, "name": "critic", "lr_scale": float(critic_lr_scale)}], lr=lr, **kwargs)
    for group in policy.optimizer.param_groups:
        group["lr"] = lr * group["lr_scale"]

    def _update_learning_rate(self, optimizers) -> None:
        lr = self.lr_schedule(self._current_progress_remaining)
        self.logger.record("train/learning_rate", lr)
        for opt in optimizers if isinstance(optimizers, (list, tuple)) else [optimizers]:
            for group in opt.param_groups:
                group["lr"] = lr * group.get("lr_scale", 1.0)

    model._update_learning_rate = types.MethodType(_update_learning_rate, model)
