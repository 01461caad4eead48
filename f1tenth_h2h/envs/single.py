"""The single-agent gymnasium env: the ParallelEnv with the scenario's opponent inside."""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from f1tenth_h2h.envs.observations import NormalizedActions
from f1tenth_h2h.envs.opponents import OpponentPool
from f1tenth_h2h.envs.parallel import H2HParallelEnv, env_sim_config
from f1tenth_h2h.errors import EnvError
from f1tenth_h2h.sim.simulator import SimConfig


class H2HEnv(gymnasium.Env):
    """Head-to-head racing from the ego's seat (``f1tenth_h2h/H2H-v0``).

    ## Description
    The ego races the opponent the scenario names (by default Pure Pursuit on the
    scenario's reference line at speed scale ``α_opp``), or the ``opponent=`` given. Everything else — actions,
    observations, reward, starting state, episode end — is as in `H2HParallelEnv`,
    seen by the ego.

    ## Episode End
    ``terminated`` on any collision or an opponent fault, ``truncated`` at the
    scenario duration (SB3 turns that into ``TimeLimit.truncated`` and bootstraps).
    The final ``info`` holds the episode outcome (``outcome``: ``overtake``,
    ``follow``, ``collision`` or ``opponent_fault``).

    ## Arguments
    All arguments of `H2HParallelEnv`; the observation ``view`` defaults to
    ``"end2race"`` with ``beam_stride=8`` (180 beams + own speed) here, and:

    | name | type | default | meaning |
    |---|---|---|---|
    | opponent | str, class or factory | None | drives the opponent in every scenario instead of the scenario's (``"follow_the_gap"``, ``"pkg.mod:Class"``) |
    | opponent_kwargs | dict | None | extra constructor arguments of the opponent |

    ``normalize_actions=True`` normalises the ego's action only (the opponent is an agent
    of this env). ``gym.make(..., max_episode_steps=N)`` adds gymnasium's `TimeLimit`;
    ``duration=`` (seconds) ends episodes with the outcome in the final ``info``.

    ## Version History
    * v0: initial release.
    """

    metadata = H2HParallelEnv.metadata

    def __init__(self, track: Any = None, scenarios: Any = None, *, view: str = "end2race",
                 beam_stride: int | None = None, sim_config: SimConfig | None = None,
                 render_mode: str | None = None, opponent: Any = None, opponent_kwargs: dict | None = None,
                 normalize_actions: bool = False, v_max: float | None = None, **kwargs: Any) -> None:
        cfg = env_sim_config(sim_config, beam_stride, default_stride=8)
        self.parallel = H2HParallelEnv(track, scenarios, view=view, sim_config=cfg,
                                       render_mode=render_mode, **kwargs)
        self.observation_space = self.parallel.observation_space("ego")
        self.action_map = NormalizedActions(v_max) if normalize_actions else None
        self.action_space = self.action_map.space if self.action_map else self.parallel.action_space("ego")
        self.render_mode = render_mode
        self.opponents = OpponentPool(self.parallel.track, self.parallel.worlds.config, opponent, opponent_kwargs)
        self.parallel.worlds.opponents = self.opponents  # the engine drives (and resets) the opponent
        self._started = False

    @property
    def track(self):
        """The env's `Track`."""
        return self.parallel.track

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self.parallel.reset(seed=seed, options=options)
        self._started = True
        return obs["ego"], infos["ego"]

    def step(self, action):
        if not self._started:
            raise EnvError("step() called before reset(); call reset() first")
        action = self.action_map(action) if self.action_map is not None else np.asarray(action, dtype=np.float64)
        obs, rew, term, trunc, infos = self.parallel.advance_ego(action)
        return obs["ego"], rew["ego"], term["ego"], trunc["ego"], infos["ego"]

    def render(self):
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()
