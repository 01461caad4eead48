"""The PettingZoo ParallelEnv: two cars, both controlled from outside."""
from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from f1tenth_h2h.envs.core import HeadToHeadWorlds
from f1tenth_h2h.envs.observations import VIEWS, NormalizedActions, action_space, check_action, observation_space
from f1tenth_h2h.envs.rendering import Renderer, hud_from_worlds
from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.envs.scenario_source import ScenarioSource, as_scenario, resolve_track_and_scenarios
from f1tenth_h2h.errors import EnvError
from f1tenth_h2h.observations import flat_observation, select
from f1tenth_h2h.sim import dynamics
from f1tenth_h2h.sim.simulator import SimConfig

AGENTS = ("ego", "opponent")


def env_sim_config(sim_config: SimConfig | None, beam_stride: int | None, default_stride: int = 1) -> SimConfig:
    """The simulator config of an env: ``sim_config`` (or the default) with ``beam_stride`` applied when given."""
    import dataclasses

    cfg = sim_config or SimConfig(beam_stride=default_stride)
    if beam_stride is not None and beam_stride != cfg.beam_stride:
        cfg = dataclasses.replace(cfg, beam_stride=beam_stride)
    return cfg


def final_info(outcome: dict) -> dict:
    """The last ``info`` of an episode: its outcome plus ``is_success`` (an overtake), as SB3 reads it."""
    return {**outcome, "is_success": outcome.get("outcome") == "overtake"}


class H2HParallelEnv(ParallelEnv):
    """Head-to-head F1TENTH racing.

    ## Description
    Two F1TENTH cars on one track: the ``ego`` starts on the center reference line,
    the ``opponent`` a gap ahead on a reference line (the scenario says which).
    Both are controlled from outside; the single-agent `H2HEnv` embeds an opponent.

    | agents | ``["ego", "opponent"]`` |
    |---|---|
    | action (each) | ``Box([-0.4189, -5], [0.4189, 17.9])`` = (steer rad, speed m/s) |
    | observation (each) | ``Dict`` (view ``full``) or ``Box((B+1,))`` (view ``end2race``) |
    | control rate | 40 Hz (``sim_config.control_dt``) |

    ## Action Space
    ``(steer, speed)`` targets for the F1TENTH gym's command controller; values are
    clipped to the limits (speed below ``sim_config.min_speed``, 0 by default, is raised
    to it: no reversing); NaN/inf or a shape other than ``(2,)`` raise `SimulationError`.

    ## Observation Space
    See `f1tenth_h2h.envs.observations.observation_space`: LiDAR scan (B beams, beam
    ``i`` at ``-π + i·2π/1440·stride`` in the body frame, counter-clockwise; the middle
    beam looks forward), speed, pose, velocity, yaw rate, steering angle, Frenet (s, d).
    The ``end2race`` view is the scan followed by the speed.

    ## Rewards
    Per car, ``0.01·d_t − 3·c_t``: metres gained along the centerline this step and a
    penalty when the car is in a collision (`RewardConfig`).

    ## Starting State
    From a scenario ``(track, s0, Δs0, r_opp, α_opp, duration, …)``: ``options={"scenario":
    s}`` at reset (a `Scenario` or a dict of its fields), else the next from ``scenarios`` (cycled), else one sampled with the
    reset seed. Both cars start at rest unless the scenario says otherwise.

    ## Episode End
    Terminated when either car collides (wall or other car) or its physics diverge (kind
    ``diverged``: a state past the car's bounds); truncated at the scenario
    duration. The final ``infos`` of both agents hold ``"outcome"``: ``collision``,
    ``overtake`` (ego ahead by ≥ 0.58 m) or ``follow``, with the gap, progress, mean
    speed, peak lateral acceleration and collision kind.

    ## Arguments
    | name | type | default | meaning |
    |---|---|---|---|
    | track | str or Track | None | track name, path or object; None: the scenarios' one track, else ``"procedural:0"`` |
    | scenarios | ScenarioSet, set name, path, list or None | None | scenarios to cycle through (None: random ones) |
    | view | str | ``"full"`` | ``"full"`` or ``"end2race"`` |
    | beam_stride | int | None | compute every k-th of the 1440 beams (8 → 180); applied to ``sim_config`` too |
    | sim_config | SimConfig | None | rates, tyre model, LiDAR options |
    | reward | RewardConfig | None | reward coefficients |
    | render_mode | str | None | ``"rgb_array"`` or ``"human"`` |
    | duration | float | None | episode seconds for every scenario (None: each scenario's own) |
    | normalize_actions | bool | False | actions in ``[-1, 1]²``: steer × 0.4189 rad, speed ``(a+1)/2 · v_max`` |
    | v_max | float | None | speed of a normalised ``+1`` (default 17.9 m/s) |

    ``infos`` of every step hold ``progress``, ``opponent_progress``, ``gap`` (m, ego ahead)
    and ``time``; the final ones the outcome and ``is_success`` (an overtake).
    `state_space` is the space of `state`.
    | render_options | dict | None | `Renderer` options: ``camera`` (``"chase"``, a 15 m window around the ego with the map as an inset, or ``"full"``), ``view`` (m), ``rotate``, ``inset``, ``hud``, ``width`` |

    ## Version History
    * v0: initial release.
    """

    metadata = {"name": "f1tenth_h2h_v0", "render_modes": ["rgb_array", "human"], "render_fps": 40, "is_parallelizable": True}

    def __init__(
        self,
        track: Any = None,
        scenarios: Any = None,
        *,
        view: str = "full",
        beam_stride: int | None = None,
        sim_config: SimConfig | None = None,
        reward: RewardConfig | None = None,
        params=None,
        render_mode: str | None = None,
        duration: float | None = None,
        normalize_actions: bool = False,
        v_max: float | None = None,
        render_options: dict | None = None,
    ) -> None:
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.track, scenarios = resolve_track_and_scenarios(track, scenarios)
        cfg = env_sim_config(sim_config, beam_stride)
        self.worlds = HeadToHeadWorlds(self.track, 1, sim_config=cfg, params=params, reward=reward, duration=duration)
        self.view = view
        self.render_mode = render_mode
        self.render_options = dict(render_options or {})
        self._outcome: str | None = None
        self.source = ScenarioSource(self.track, scenarios)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        space = observation_space(cfg.n_beams, cfg.lidar.range_max, self.track.length, view)
        self.observation_spaces = {a: space for a in AGENTS}
        self.action_map = NormalizedActions(v_max) if normalize_actions else None
        act_space = self.action_map.space if self.action_map else action_space()
        self.action_spaces = {a: act_space for a in AGENTS}
        self.state_space = spaces.Box(-np.inf, np.inf, (len(AGENTS) * dynamics.STATE_DIM,), dtype=np.float32)
        self._np_random, _ = seeding.np_random(None)
        self._renderer = None
        self._actions = self.worlds.actions
        self.scenario = None

    def observation_space(self, agent: str):
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:  # same seed, same episode: the scenario cycle restarts too
            self._np_random, _ = seeding.np_random(seed)
            self.source.restart()
        if options is not None and not isinstance(options, dict):
            raise EnvError(f"reset(options=...) must be a dict or None, got {type(options).__name__}")
        given = (options or {}).get("scenario")
        scenario = as_scenario(given, "options['scenario']") if given is not None else self.source.next(self._np_random)
        self.scenario = scenario
        noise_seed = int(self._np_random.integers(2**31)) if seed is not None else None
        obs = self.worlds.reset_worlds([0], [scenario], seed=noise_seed)
        self.agents = list(AGENTS)
        if self._renderer is not None:
            self._renderer.reset()
        self._outcome = None
        info = {"scenario": scenario.to_dict() if hasattr(scenario, "to_dict") else scenario,
                **self.worlds.step_infos()[0]}
        return self._observe(obs), {a: dict(info) for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        for a in AGENTS:
            if a not in actions:
                raise KeyError(f"missing action for agent {a!r}; expected actions for {list(AGENTS)}")
        if self.action_map is not None:
            actions = {a: self.action_map(actions[a]) for a in AGENTS}
        return self.advance(actions)

    def advance(self, actions: dict[str, np.ndarray], opponent_fault: str | None = None):
        """`step` with physical (steer rad, speed m/s) actions, optionally ending the episode
        because the opponent failed."""
        self._check_running()
        for i, a in enumerate(AGENTS):
            self._actions[0, i] = check_action(actions[a], (2,), f"action of {a!r}")
        faults = [opponent_fault] if opponent_fault is not None else None
        return self._report(self.worlds.step(self._actions, faults=faults))

    def advance_ego(self, action: np.ndarray):
        """`step` with the ego's physical action only: the worlds' `OpponentPool` drives the
        opponent (`HeadToHeadWorlds.step_ego`), as in `H2HEnv`."""
        self._check_running()
        ego = check_action(action, (2,), "action of 'ego'")
        return self._report(self.worlds.step_ego(ego[None]))

    def _check_running(self) -> None:
        if not self.agents:
            raise EnvError("step() called before reset() or after the episode ended; call reset() first")

    def _report(self, result):
        """The PettingZoo step return of the worlds' step ``result``."""
        obs, rew, term, trunc, outcomes = result
        observations = self._observe(obs)
        rewards = {a: float(rew[0, i]) for i, a in enumerate(AGENTS)}
        terminations = {a: bool(term[0]) for a in AGENTS}
        truncations = {a: bool(trunc[0]) for a in AGENTS}
        if outcomes[0] is not None:
            infos = {a: final_info(outcomes[0]) for a in AGENTS}
            self.agents = []
            self._outcome = outcomes[0]["outcome"]
        else:
            step_info = self.worlds.step_infos()[0]
            infos = {a: dict(step_info) for a in AGENTS}
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _observe(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        out = {}
        for i, a in enumerate(AGENTS):
            o = select(obs, (0, i))
            out[a] = flat_observation(o) if self.view == "end2race" else o
        return out

    def state(self) -> np.ndarray:
        """Global state: both cars' ``[x, y, δ, v, ψ, r, β]``, flattened (in `state_space`)."""
        return self.worlds.sim.state[0].astype(np.float32).ravel()

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            self._renderer = Renderer(self.track, mode=self.render_mode, **self.render_options)
        hud = hud_from_worlds(self.worlds, 0, outcome=self._outcome)
        return self._renderer.draw(self.worlds.sim.state[0], self.worlds.sim.scan()[0], self.worlds.config, hud=hud)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
