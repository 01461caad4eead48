"""Several SB3 `VecEnv`s side by side as one: worlds ``0..n0-1`` are the first part's, and so on.

An `H2HVecEnv` simulates one track, so training on several tracks at once (a track and its
mirror image, `PPOConfig.mirror`) steps one part per track. Every part must have the same
observation and action spaces; seeds, options and `restart_state` are split by world.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from f1tenth_h2h.errors import EnvError


class ConcatVecEnv(VecEnv):
    """The worlds of ``parts`` (each a `VecEnv`) concatenated in order."""

    def __init__(self, parts: Sequence[VecEnv]) -> None:
        parts = list(parts)
        if not parts or not all(isinstance(p, VecEnv) for p in parts):
            raise EnvError(f"ConcatVecEnv needs one or more VecEnvs, got {parts!r}")
        for j, p in enumerate(parts[1:], start=1):
            if p.observation_space != parts[0].observation_space or p.action_space != parts[0].action_space:
                raise EnvError(f"ConcatVecEnv: part {j} has other spaces than part 0 "
                               f"({p.observation_space} / {p.action_space} against "
                               f"{parts[0].observation_space} / {parts[0].action_space})")
        self.parts = parts
        self.bounds = np.cumsum([0] + [p.num_envs for p in parts])
        super().__init__(int(self.bounds[-1]), parts[0].observation_space, parts[0].action_space)

    # ------------------------------------------------------------------ API
    def reset(self):
        for p, seeds, options in zip(self.parts, self._split(self._seeds), self._split(self._options)):
            if seeds[0] is not None:  # VecEnv.seed(s) gave world i the seed s + i: a part starts at its first world's
                p.seed(int(seeds[0]))
            p.set_options(list(options))
        obs = _concat([p.reset() for p in self.parts])
        self.reset_infos = [info for p in self.parts for info in p.reset_infos]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape[:1] != (self.num_envs,):
            raise EnvError(f"actions: expected one row per env ({self.num_envs}), got shape {actions.shape}")
        for p, chunk in zip(self.parts, self._split(actions)):
            p.step_async(chunk)

    def step_wait(self):
        results = [p.step_wait() for p in self.parts]
        obs = _concat([r[0] for r in results])
        rewards = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        return obs, rewards, dones, infos

    def restart_state(self) -> dict[str, Any]:
        """Each part's `restart_state` (parts without one cannot be restarted)."""
        missing = [i for i, p in enumerate(self.parts) if not callable(getattr(p, "restart_state", None))]
        if missing:
            raise EnvError(f"ConcatVecEnv.restart_state: parts {missing} "
                           f"({', '.join(type(self.parts[i]).__name__ for i in missing)}) have no restart_state; "
                           "only VecEnvs that can be restarted (H2HVecEnv) can")
        return {"parts": [p.restart_state() for p in self.parts]}

    def restart(self, state: dict[str, Any]):
        """Start every world of every part from a `restart_state`; returns the observations."""
        states = state.get("parts") if isinstance(state, dict) else None
        if not isinstance(states, list) or len(states) != len(self.parts):
            raise EnvError(f"ConcatVecEnv.restart: expected the state of {len(self.parts)} parts, got {state!r:.200}")
        return _concat([p.restart(s) for p, s in zip(self.parts, states)])

    def close(self) -> None:
        for p in self.parts:
            p.close()

    # --------------------------------------------------- attribute plumbing
    def _split(self, seq: Sequence | np.ndarray) -> list:
        return [seq[a:b] for a, b in zip(self.bounds[:-1], self.bounds[1:])]

    def _locate(self, indices) -> list[tuple[int, int]]:
        """(part, index in that part) of each world index."""
        out = []
        for i in self._get_indices(indices):
            j = int(np.searchsorted(self.bounds, i, side="right")) - 1
            out.append((j, int(i - self.bounds[j])))
        return out

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [self.parts[j].get_attr(attr_name, [k])[0] for j, k in self._locate(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for j, k in self._locate(indices):
            self.parts[j].set_attr(attr_name, value, [k])

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [self.parts[j].env_method(method_name, *args, indices=[k], **kwargs)[0]
                for j, k in self._locate(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [self.parts[j].env_is_wrapped(wrapper_class, [k])[0] for j, k in self._locate(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [image for p in self.parts for image in p.get_images()]


def _concat(batches: list):
    """One batch from per-part batches (arrays, or dicts of arrays)."""
    if isinstance(batches[0], dict):
        return {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}
    return np.concatenate(batches)
