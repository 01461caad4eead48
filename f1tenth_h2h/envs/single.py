"""The single-agent gymnasium env: the ParallelEnv with the scenario's opponent inside."""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from f1tenth_h2h.envs.opponents import OpponentPool
from f1tenth_h2h.envs.parallel import H2HParallelEnv
from f1tenth_h2h.errors import EnvError


class H2HEnv(gymnasium.Env):
    """Head-to-head racing from the ego's seat (``f1tenth_h2h/H2H-v0``).

    ## Description
    The ego races the opponent the scenario names (by default Pure Pursuit on the
    scenario's reference line at speed scale ``α_opp``). Everything else — actions,
    observations, reward, starting state, episode end — is as in `H2HParallelEnv`,
    seen by the ego.

    ## Episode End
    ``terminated`` on any collision or an opponent fault, ``truncated`` at the
    scenario duration (SB3 turns that into ``TimeLimit.truncated`` and bootstraps).
    The final ``info`` holds the episode outcome (``outcome``: ``overtake``,
    ``follow``, ``collision`` or ``opponent_fault``).

    ## Arguments
    All arguments of `H2HParallelEnv`; the observation ``view`` defaults to
    ``"end2race"`` with ``beam_stride=8`` (180 beams + own speed) here.

    ## Version History
    * v0: initial release.
    """

    metadata = H2HParallelEnv.metadata

    def __init__(self, track: Any = "procedural:0", scenarios: Any = None, *, view: str = "end2race",
                 beam_stride: int = 8, render_mode: str | None = None, **kwargs: Any) -> None:
        self.parallel = H2HParallelEnv(track, scenarios, view=view, beam_stride=beam_stride,
                                       render_mode=render_mode, **kwargs)
        self.observation_space = self.parallel.observation_space("ego")
        self.action_space = self.parallel.action_space("ego")
        self.render_mode = render_mode
        self.opponents = OpponentPool(self.parallel.track, self.parallel.worlds.config)
        self._opp_obs: dict[str, np.ndarray] | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.parallel.reset(seed=seed, options=options)
        scenario = self.parallel.scenario
        self.opponents.reset(scenario, seed=scenario.seed)
        self._opp_obs = self._opponent_observation()
        return obs["ego"], infos["ego"]

    def _opponent_observation(self) -> dict[str, np.ndarray]:
        obs = self.parallel.worlds.observations()
        return {k: v[:, 1] for k, v in obs.items()}

    def step(self, action):
        if self._opp_obs is None:
            raise EnvError("step() called before reset(); call reset() first")
        scenario = self.parallel.scenario
        opp_action, faults = self.opponents.act([scenario], self._opp_obs)  # (0, 0) if it failed
        actions = {"ego": np.asarray(action, dtype=np.float64), "opponent": opp_action[0]}
        obs, rew, term, trunc, infos = self.parallel.advance(actions, opponent_fault=faults[0])
        self._opp_obs = self._opponent_observation()
        return obs["ego"], rew["ego"], term["ego"], trunc["ego"], infos["ego"]

    def render(self):
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()
