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
from f1tenth_h2h.envs.observations import VIEWS, NormalizedActions, action_space, check_action, observation_space
from f1tenth_h2h.envs.opponents import OpponentPool
from f1tenth_h2h.envs.parallel import env_sim_config, final_info
from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.envs.scenario_source import ScenarioSource, resolve_track_and_scenarios
from f1tenth_h2h.errors import EnvError
from f1tenth_h2h.observations import flat_observation
from f1tenth_h2h.sim.simulator import SimConfig


class H2HVecEnv(VecEnv):
    """``n_envs`` head-to-head worlds as one SB3 VecEnv (ego actions in, ego views out).

    Args:
        track: track name, path or `Track`; ``None``: the scenarios' one track, else
            ``"procedural:0"``.
        n_envs: number of worlds.
        scenarios: a `ScenarioSet`, set name (``"austin_grid_v1"``), JSON path or list,
            cycled in order across resets of all worlds (``shuffle=True`` draws at
            random); ``None`` draws random scenarios (`ScenarioSource`).
        view: ``"end2race"`` (Box of 180 beams + speed with ``beam_stride=8``) or ``"full"``.
        beam_stride, sim_config, reward, params, duration, normalize_actions, v_max: as in
            `H2HParallelEnv` (``beam_stride`` defaults to 8 here).
        opponent, opponent_kwargs: as in `H2HEnv`: an agent driving every opponent
            instead of the scenario's.
        seed: seeds scenario sampling and the scan noise.

    Episodes auto-reset: the final observation goes to ``infos[i]["terminal_observation"]``,
    the outcome to ``infos[i]["outcome"]`` etc. with ``is_success`` (an overtake), and
    ``TimeLimit.truncated`` is set on time-outs. Other steps' infos hold ``progress``,
    ``opponent_progress``, ``gap`` and ``time``. ``set_options({"scenario": sc})`` (one
    dict, or one per world) makes the next `reset` start those scenarios.
    """

    def __init__(
        self,
        track: Any = None,
        n_envs: int = 16,
        scenarios: Any = None,
        *,
        view: str = "end2race",
        beam_stride: int | None = None,
        shuffle: bool = False,
        sim_config: SimConfig | None = None,
        reward: RewardConfig | None = None,
        params=None,
        seed: int | None = None,
        duration: float | None = None,
        opponent: Any = None,
        opponent_kwargs: dict | None = None,
        normalize_actions: bool = False,
        v_max: float | None = None,
    ) -> None:
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        self.track, scenarios = resolve_track_and_scenarios(track, scenarios)
        cfg = env_sim_config(sim_config, beam_stride, default_stride=8)
        self.opponents = OpponentPool(self.track, cfg, opponent, opponent_kwargs)
        self.worlds = HeadToHeadWorlds(self.track, n_envs, sim_config=cfg, params=params, reward=reward,
                                       duration=duration, opponents=self.opponents)
        self.view = view
        self.render_mode = None
        self.source = ScenarioSource(self.track, scenarios, shuffle=shuffle)
        self.action_map = NormalizedActions(v_max) if normalize_actions else None
        self._np_random, _ = seeding.np_random(seed)
        self._actions = self.worlds.actions  # the ego column is written here, the engine fills the opponent's
        self._obs: dict[str, np.ndarray] | None = None
        self._joint_start: dict[str, Any] | None = None  # what the latest start of all worlds began from
        space = observation_space(cfg.n_beams, cfg.lidar.range_max, self.track.length, view)
        super().__init__(n_envs, space, self.action_map.space if self.action_map else action_space())

    # ------------------------------------------------------------------ API
    def reset(self):
        seed = next((s for s in self._seeds if s is not None), None)
        if seed is not None:  # a seeded reset replays the same scenarios, however used the env is
            self._np_random, _ = seeding.np_random(seed)
            self.source.restart()
        self._reset_worlds(np.arange(self.num_envs), self._option_scenarios())
        self._reset_seeds()
        self._reset_options()
        return self._ego_view()

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise EnvError("step() called before reset(); call reset() first")
        actions = check_action(actions, (self.num_envs, 2), "actions (one row per env)")
        self._actions[:, 0] = self.action_map(actions) if self.action_map is not None else actions

    def step_wait(self):
        w = self.worlds
        obs, rew, term, trunc, outcomes = w.step_ego(self._actions[:, 0])  # a faulty opponent drives (0, 0)
        self._obs = obs
        self._joint_start = None  # the worlds have moved on from it
        dones = term | trunc
        ego_obs = self._ego_view()
        infos: list[dict] = w.step_infos()
        done_idx = np.flatnonzero(dones)
        for i in done_idx:
            infos[i] = final_info(outcomes[i])
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            infos[i]["terminal_observation"] = _index(ego_obs, i)
        if len(done_idx):
            self._reset_worlds(done_idx)
            ego_obs = self._ego_view()
        return ego_obs, rew[:, 0].astype(np.float32), dones, infos

    def restart_state(self) -> dict[str, Any]:
        """Where the scenario cycle and the reset RNG stand, for `restart` to start every world from.

        If every world has just started together (a `reset`, or all worlds auto-reset on the
        same step) it is the state that start began from, so `restart` replays it; otherwise
        the state the next `reset` begins from. Plain ints and dicts: a resume file holds it.
        """
        return dict(self._joint_start) if self._joint_start is not None else self._reset_point()

    def restart(self, state: dict[str, Any]) -> np.ndarray | dict[str, np.ndarray]:
        """Start every world from a `restart_state`; returns the observations, as `reset` does.

        The same scenarios, opponents and noise as in the env that state came from follow,
        so a resumed training run goes on exactly as an uninterrupted one.
        """
        self.source.position = state["cursor"]
        self._np_random.bit_generator.state = state["rng"]
        self._reset_worlds(np.arange(self.num_envs))
        self._reset_seeds()
        self._reset_options()
        return self._ego_view()

    def _reset_point(self) -> dict[str, Any]:
        return {"cursor": self.source.position, "rng": self._np_random.bit_generator.state}

    def _option_scenarios(self) -> dict[int, Any]:
        """World -> scenario asked for by `set_options` for the next reset (other keys are refused)."""
        chosen = {}
        for i, opts in enumerate(self._options):
            unknown = sorted(set(opts or {}) - {"scenario"})
            if unknown:
                raise ValueError(f"set_options: H2HVecEnv understands only {{'scenario': Scenario}}, got keys "
                                 f"{unknown} for env {i}")
            if (opts or {}).get("scenario") is not None:
                chosen[i] = opts["scenario"]
        return chosen

    def _reset_worlds(self, idx: np.ndarray, chosen: dict[int, Any] | None = None) -> None:
        start = self._reset_point() if len(idx) == self.num_envs else None
        chosen = chosen or {}
        drawn = iter(self.source.take(sum(int(i) not in chosen for i in idx), self._np_random))
        scenarios = [chosen[int(i)] if int(i) in chosen else next(drawn) for i in idx]
        noise_seed = int(self._np_random.integers(2**31))
        self._obs = self.worlds.reset_worlds(idx, scenarios, seed=noise_seed)
        for i, sc in zip(idx, scenarios):
            self.reset_infos[i] = {"scenario": sc.to_dict()}
        self._joint_start = start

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
