"""An SB3 `VecEnv` over the batched simulator: N ego cars, N batched opponents, one process.

Unlike `DummyVecEnv` over N `H2HEnv` copies, one simulator call advances every world
and worlds sharing an opponent configuration are driven by one batched agent call,
so there is no per-world Python in the physics, LiDAR or Pure Pursuit.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from f1tenth_h2h.envs.core import HeadToHeadWorlds
from f1tenth_h2h.envs.observations import VIEWS, action_space, check_action, flat_observation, observation_space
from f1tenth_h2h.envs.opponents import OpponentPool
from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.envs.scenario_source import ScenarioSource
from f1tenth_h2h.errors import EnvError
from f1tenth_h2h.sim.simulator import SimConfig


class H2HVecEnv(VecEnv):
    """``n_envs`` head-to-head worlds as one SB3 VecEnv (ego actions in, ego views out).

    Args:
        track: track name, path or `Track`.
        n_envs: number of worlds.
        scenarios: a `ScenarioSet` / list, cycled in order across resets of all worlds
            (``shuffle=True`` draws at random); ``None`` samples paper-style scenarios.
        view: ``"end2race"`` (Box of 180 beams + speed with ``beam_stride=8``) or ``"full"``.
        beam_stride, sim_config, reward, params: as in `H2HParallelEnv`.
        seed: seeds scenario sampling and the scan noise.

    Episodes auto-reset: the final observation goes to ``infos[i]["terminal_observation"]``,
    the outcome to ``infos[i]["outcome"]`` etc., and ``TimeLimit.truncated`` is set on
    time-outs.
    """

    def __init__(
        self,
        track: Any = "procedural:0",
        n_envs: int = 16,
        scenarios: Any = None,
        *,
        view: str = "end2race",
        beam_stride: int = 8,
        shuffle: bool = False,
        sim_config: SimConfig | None = None,
        reward: RewardConfig | None = None,
        params=None,
        seed: int | None = None,
    ) -> None:
        from f1tenth_h2h.track.lookup import resolve_track

        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        self.track = resolve_track(track)
        cfg = sim_config or SimConfig(beam_stride=beam_stride)
        self.worlds = HeadToHeadWorlds(self.track, n_envs, sim_config=cfg, params=params, reward=reward)
        self.view = view
        self.render_mode = None
        self.source = ScenarioSource(self.track, scenarios, shuffle=shuffle)
        self.opponents = OpponentPool(self.track, cfg)
        self._np_random, _ = seeding.np_random(seed)
        self._actions = np.zeros((n_envs, 2, 2))
        self._obs: dict[str, np.ndarray] | None = None
        space = observation_space(cfg.n_beams, cfg.lidar.range_max, self.track.length, view)
        super().__init__(n_envs, space, action_space())

    # ------------------------------------------------------------------ API
    def reset(self):
        seed = next((s for s in self._seeds if s is not None), None)
        if seed is not None:  # a seeded reset replays the same scenarios, however used the env is
            self._np_random, _ = seeding.np_random(seed)
            self.source.restart()
        self._reset_worlds(np.arange(self.num_envs))
        self._reset_seeds()
        self._reset_options()
        return self._ego_view()

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise EnvError("step() called before reset(); call reset() first")
        self._actions[:, 0] = check_action(actions, (self.num_envs, 2), "actions (one row per env)")

    def step_wait(self):
        w = self.worlds
        opp_obs = {k: v[:, 1] for k, v in self._obs.items()}
        self._actions[:, 1], faults = self.opponents.act(w.scenarios, opp_obs)  # (0, 0) where faulty
        obs, rew, term, trunc, outcomes = w.step(self._actions, faults=faults)
        self._obs = obs
        dones = term | trunc
        ego_obs = self._ego_view()
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        done_idx = np.flatnonzero(dones)
        for i in done_idx:
            infos[i] = dict(outcomes[i])
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            infos[i]["terminal_observation"] = _index(ego_obs, i)
        if len(done_idx):
            self._reset_worlds(done_idx)
            ego_obs = self._ego_view()
        return ego_obs, rew[:, 0].astype(np.float32), dones, infos

    def _reset_worlds(self, idx: np.ndarray) -> None:
        scenarios = self.source.take(len(idx), self._np_random)
        for i, sc in zip(idx, scenarios):
            self.opponents.reset(sc, world=int(i), seed=sc.seed)
        noise_seed = int(self._np_random.integers(2**31))
        self._obs = self.worlds.reset_worlds(idx, scenarios, seed=noise_seed)
        for i, sc in zip(idx, scenarios):
            self.reset_infos[i] = {"scenario": sc.to_dict()}

    def _ego_view(self):
        ego = {k: v[:, 0] for k, v in self._obs.items()}
        return flat_observation(ego) if self.view == "end2race" else ego

    def close(self) -> None:
        pass

    # --------------------------------------------------- attribute plumbing
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [getattr(self, method_name)(*args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs


def _index(obs, i: int):
    """World ``i`` of a batched observation (array or dict of arrays), copied."""
    if isinstance(obs, dict):
        return {k: v[i].copy() for k, v in obs.items()}
    return obs[i].copy()
