"""Head-to-head worlds: the batched engine behind the ParallelEnv, the gymnasium env
and the VecEnv.

It owns one `Simulator` (N worlds × 2 cars), places the cars from scenarios, tracks
each car's Frenet position and its unwrapped progress along the centerline, and turns
simulator output into rewards, terminations, truncations and episode outcomes. Given an
`OpponentPool` it also drives the opponents (`HeadToHeadWorlds.step_ego`), so the
gymnasium env, the VecEnv and the evaluation share one opponent step. The three env
classes only translate this to their APIs, so they cannot disagree.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from f1tenth_h2h.envs.opponents import OpponentPool
from f1tenth_h2h.envs.outcomes import CAR_LENGTH, episode_outcome
from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.errors import EnvError, ScenarioError
from f1tenth_h2h.observations import full_observations, select
from f1tenth_h2h.scenarios.scenario import initial_frenet
from f1tenth_h2h.sim import dynamics
from f1tenth_h2h.sim.collisions import car_corners, rectangles_touch
from f1tenth_h2h.sim.params import LENGTH, WIDTH
from f1tenth_h2h.sim.simulator import COLLISION_KINDS, N_CARS, NO_COLLISION, SimConfig, Simulator
from f1tenth_h2h.track.lookup import names_track

EGO, OPPONENT = 0, 1
FRENET_WINDOW = 6.0
"""Metres searched around the last known arc length when tracking a car's Frenet s."""
RL_MIN_SPEED = 0.0
"""Lowest speed command [m/s] in the envs and evaluation when ``SimConfig.min_speed`` is
None: no reversing, whose linear-tyre dynamics diverge (the raw simulator keeps the
gym's −5). Set ``SimConfig(min_speed=-5.0)`` to allow it."""
START_POSE_CACHE_SIZE = 4096
"""Start poses kept per `HeadToHeadWorlds` (least recently used go first): a scenario set
reuses its few thousand, while random scenarios would otherwise grow the cache forever."""


def start_poses(track, scenario) -> np.ndarray:
    """``(2, 3)`` start poses ``(x, y, yaw)`` of ego and opponent for a scenario.

    The ego starts on its reference line (``scenario.ego_line``) level with centerline
    arc length ``s0``; the opponent ``delta_s0`` further along on line ``r_opp``.
    Each car faces along its line.

    Raises:
        ScenarioError: a scenario of another track, or one that does not fit the lap
            (`f1tenth_h2h.scenarios.initial_frenet`: ``s0`` beyond it, ``|Δs0| >= L/2``).
    """
    if not names_track(scenario.track, track):
        raise ScenarioError(
            f"scenario {scenario.scenario_id or scenario} is for track {scenario.track!r}, "
            f"but this env runs on {track.name!r}"
        )
    (s_ego, ego_line), (s_opp, opp_line) = initial_frenet(scenario, track.length)
    return np.stack([pose_on_line(track, s_ego, ego_line), pose_on_line(track, s_opp, opp_line)])


def check_apart(poses: np.ndarray, dims: np.ndarray, scenario) -> None:
    """Refuse start poses ``(2, 3)`` whose footprints (``dims (2, 2)`` length, width) touch:
    the first step would count a collision neither car made (e.g. ``Δs0 = 0`` on one line)."""
    corners = np.zeros((1, 2, 4, 2))
    car_corners(np.ascontiguousarray(poses[None], dtype=np.float64), np.ascontiguousarray(dims[None]), corners)
    if rectangles_touch(corners[0, 0], corners[0, 1]):
        gap = float(np.hypot(*(poses[1, :2] - poses[0, :2])))
        raise ScenarioError(
            f"{scenario.scenario_id or scenario}: the cars overlap at the start (delta_s0 = "
            f"{scenario.delta_s0:g} m, ego on {scenario.ego_line!r}, opponent on {scenario.r_opp!r}, "
            f"centres {gap:.2f} m apart); use a larger |delta_s0| or another line"
        )


def pose_on_line(track, s: float, line: str) -> np.ndarray:
    """``(x, y, yaw)`` on reference line ``line`` level with centerline arc length ``s``, facing along it."""
    center = track.centerline
    curve = track.reference_line(line).curve
    s_line, _ = curve.project(center.position(center.wrap(s)))
    return np.array([*curve.position(s_line), curve.heading_at(s_line)])


@dataclass
class EpisodeStats:
    """Running per-world bookkeeping for outcomes (arrays over worlds)."""

    s: np.ndarray  # (N, 2) current centerline arc length
    progress: np.ndarray  # (N, 2) metres driven along the centerline since the start
    speed_sum: np.ndarray  # (N, 2) sum of speeds, for the mean
    steps: np.ndarray  # (N,) control steps since the reset
    max_steps: np.ndarray  # (N,) scenario duration in control steps
    delta_s0: np.ndarray  # (N,) initial gap


class HeadToHeadWorlds:
    """N head-to-head worlds on one track, each running its own scenario.

    Args:
        track: a `f1tenth_h2h.track.Track`.
        n_worlds: number of worlds.
        sim_config: simulator rates and options (``min_speed`` None becomes `RL_MIN_SPEED`).
        params: vehicle parameters (see `Simulator`).
        reward: reward coefficients.
        seed: seeds the simulator's noise.
        duration: episode length in seconds for every scenario, instead of each
            scenario's own ``duration`` (``None``).
        opponents: the `OpponentPool` that drives the opponent seats in `step_ego` (and is
            reset with each world); ``None`` when both cars are driven from outside. An env
            may set the ``opponents`` attribute after construction.
    """

    def __init__(
        self,
        track,
        n_worlds: int = 1,
        *,
        sim_config: SimConfig | None = None,
        params=None,
        reward: RewardConfig | None = None,
        seed: int | None = None,
        duration: float | None = None,
        opponents: OpponentPool | None = None,
    ) -> None:
        if duration is not None and not (isinstance(duration, (int, float)) and duration > 0):
            raise ValueError(f"duration: expected a positive number of seconds or None, got {duration!r}")
        self.duration = None if duration is None else float(duration)
        self.track = track
        self.n_worlds = n_worlds
        cfg = sim_config or SimConfig()
        if cfg.min_speed is None:
            cfg = replace(cfg, min_speed=RL_MIN_SPEED)
        self.sim = Simulator.from_track(track, n_worlds, config=cfg, params=params, seed=seed)
        self.reward = reward or RewardConfig()
        self.scenarios: list[Any] = [None] * n_worlds
        z2 = np.zeros((n_worlds, N_CARS))
        self.stats = EpisodeStats(
            z2.copy(), z2.copy(), z2.copy(), np.zeros(n_worlds, int), np.ones(n_worlds, int), np.zeros(n_worlds)
        )
        self._frenet = np.zeros((n_worlds, N_CARS, 2))
        self._collision = np.zeros((n_worlds, N_CARS), dtype=np.int8)
        self._start_cache: OrderedDict[Any, np.ndarray] = OrderedDict()
        # the largest footprint of either seat over all worlds (parameters may be randomised)
        self._car_dims = self.sim.params[..., [LENGTH, WIDTH]].max(axis=0)
        self.opponents = opponents
        self._obs: dict[str, np.ndarray] | None = None  # the latest observations, what the opponents act on
        self.actions = np.zeros((n_worlds, N_CARS, 2))
        """The ``(N, 2, 2)`` commands of the latest `step_ego` (reused from step to step)."""

    @property
    def config(self) -> SimConfig:
        return self.sim.config

    # ---------------------------------------------------------------- reset
    def reset_worlds(self, worlds, scenarios, seed: int | None = None) -> dict[str, np.ndarray]:
        """Start the given scenarios in the given worlds (and their opponents, with each
        scenario's seed); returns all worlds' observations."""
        worlds = np.asarray(worlds, dtype=np.intp).ravel()
        if len(worlds) != len(scenarios):
            raise ValueError(f"{len(worlds)} worlds but {len(scenarios)} scenarios")
        if self.opponents is not None:
            for w, sc in zip(worlds, scenarios):
                self.opponents.reset(sc, world=int(w), seed=sc.seed)
        poses = np.stack([self._start_poses(sc) for sc in scenarios])
        speeds = np.array([[sc.ego_speed0, sc.opp_speed0] for sc in scenarios], dtype=float)
        self._collision = self.sim.reset(poses, speeds, worlds=worlds, seed=seed).collision
        st = self.stats
        for w, sc in zip(worlds, scenarios):
            self.scenarios[w] = sc
            seconds = self.duration if self.duration is not None else sc.duration
            st.max_steps[w] = max(1, int(round(seconds / self.config.control_dt)))
            st.delta_s0[w] = sc.delta_s0
        st.progress[worlds] = 0.0
        st.speed_sum[worlds] = 0.0
        st.steps[worlds] = 0
        xy = self.sim.state[worlds][..., [dynamics.X, dynamics.Y]]
        s, d = self.track.centerline.project(xy)
        st.s[worlds] = s
        self._frenet[worlds, :, 0] = s
        self._frenet[worlds, :, 1] = d
        self._obs = self.observations()
        return self._obs

    def _start_poses(self, scenario) -> np.ndarray:
        key = (scenario.s0, scenario.delta_s0, scenario.ego_line, scenario.r_opp, scenario.track)
        cache = self._start_cache
        if key in cache:
            cache.move_to_end(key)
            return cache[key]
        poses = start_poses(self.track, scenario)
        check_apart(poses, self._car_dims, scenario)
        cache[key] = poses
        if len(cache) > START_POSE_CACHE_SIZE:
            cache.popitem(last=False)
        return poses

    def observations(self) -> dict[str, np.ndarray]:
        """Full observations of every car, arrays with leading shape ``(N, 2)``."""
        return full_observations(self.sim.state, self.sim.scan(), self._frenet)

    # ----------------------------------------------------------------- step
    def step(self, actions: np.ndarray, faults: list[str | None] | None = None):
        """Advance all worlds one control step.

        Args:
            actions: ``(N, 2, 2)`` commands.
            faults: per world, a description of an opponent fault this step (that
                world's episode ends as ``opponent_fault``), or ``None``.

        Returns:
            ``(obs, rewards (N, 2), terminated (N,), truncated (N,), outcomes)`` where
            ``outcomes[w]`` is the episode-outcome dict for worlds whose episode ended
            this step and ``None`` elsewhere.
        """
        res = self.sim.step(actions)
        self._collision = res.collision
        st = self.stats
        ahead_before = self._ego_ahead() if self.reward.lead > 0 else None
        xy = res.state[..., [dynamics.X, dynamics.Y]]
        s, d = self.track.centerline.project(xy, s_hint=st.s, window=FRENET_WINDOW)
        gained = self.track.centerline.progress(st.s, s)
        st.s[:] = s
        self._frenet[..., 0] = s
        self._frenet[..., 1] = d
        st.progress += gained
        st.speed_sum += res.state[..., dynamics.V]
        st.steps += 1
        collided = res.collision != NO_COLLISION
        separation = np.hypot(*(xy[:, EGO] - xy[:, OPPONENT]).T)[:, None] if self.reward.near > 0 else None
        lead_change = None
        if ahead_before is not None:  # the ego's change of lead, and the opponent's the opposite
            change = self._ego_ahead().astype(np.int64) - ahead_before
            lead_change = np.stack([change, -change], axis=1)
        rewards = self.reward(gained, collided, separation, lead_change)  # separation (N, 1): both cars' near term
        fault = np.array([f is not None for f in faults]) if faults else np.zeros(self.n_worlds, bool)
        terminated = collided.any(axis=1) | fault
        truncated = (st.steps >= st.max_steps) & ~terminated
        outcomes: list[dict | None] = [None] * self.n_worlds
        for w in np.flatnonzero(terminated | truncated):
            outcomes[w] = self.outcome(w, fault=faults[w] if faults else None)
        self._obs = self.observations()
        return self._obs, rewards, terminated, truncated, outcomes

    def _gap(self, w: int | slice = slice(None)):
        """Metres the ego of world(s) ``w`` is ahead of its opponent along the centerline (negative behind)."""
        st = self.stats
        return st.progress[w, EGO] - st.delta_s0[w] - st.progress[w, OPPONENT]

    def _ego_ahead(self) -> np.ndarray:
        """``(N,)`` whether each world's ego leads by an overtake's margin (`CAR_LENGTH`) now."""
        return self._gap() >= CAR_LENGTH

    def step_ego(self, ego_actions: np.ndarray, *, active: np.ndarray | None = None,
                 before_step: Callable[[np.ndarray], None] | None = None):
        """Drive the opponents on the latest observations, then advance all worlds one step.

        Args:
            ego_actions: ``(N, 2)`` ego commands.
            active: ``(N,)`` mask of worlds whose episode still counts; the others get zero
                commands and no opponent faults (the evaluation's finished worlds).
            before_step: called with the ``(N, 2, 2)`` commands about to be simulated; it
                may change them in place.

        Returns:
            What `step` returns. A faulty opponent (raised, NaN, too slow) drives ``(0, 0)``
            and ends its world's episode as ``opponent_fault``.
        """
        if self.opponents is None:
            raise EnvError("step_ego: these worlds have no opponents (opponents=None); use step()")
        if self._obs is None:
            raise EnvError("step_ego: reset_worlds() first, the opponents act on the latest observations")
        actions = self.actions
        actions[:, EGO] = ego_actions
        actions[:, OPPONENT], faults = self.opponents.act(self.scenarios, select(self._obs, (slice(None), OPPONENT)))
        if active is not None:
            actions[~active] = 0.0
            faults = [f if a else None for f, a in zip(faults, active)]
        if before_step is not None:
            before_step(actions)
        return self.step(actions, faults=faults)

    def step_infos(self) -> list[dict[str, float]]:
        """Per-step info of each world: progress of both cars, gap, time.

        ``gap`` is metres the ego is ahead of the opponent along the centerline (negative
        behind), the quantity the episode outcome is decided on.
        """
        st = self.stats
        gap = self._gap()
        t = st.steps * self.config.control_dt
        columns = (st.progress[:, EGO].tolist(), st.progress[:, OPPONENT].tolist(), gap.tolist(), t.tolist())
        return [{"progress": p, "opponent_progress": q, "gap": g, "time": tw} for p, q, g, tw in zip(*columns)]

    def outcome(self, w: int, fault: str | None = None) -> dict[str, Any]:
        """The outcome record of world ``w`` as it stands now."""
        st = self.stats
        code = self._collision[w]
        gap = float(self._gap(w))
        n = max(int(st.steps[w]), 1)
        out = episode_outcome(
            gap=gap,
            collision_kinds=(COLLISION_KINDS[int(code[0])], COLLISION_KINDS[int(code[1])]),
            opponent_fault=fault,
        )
        sc = self.scenarios[w]
        out.update(
            scenario_id=getattr(sc, "scenario_id", ""),
            gap=gap,
            progress=float(st.progress[w, EGO]),
            opponent_progress=float(st.progress[w, OPPONENT]),
            mean_speed=float(st.speed_sum[w, EGO] / n),
            opponent_mean_speed=float(st.speed_sum[w, OPPONENT] / n),
            peak_lat_acc=float(self.sim.peak_lat_acc[w, EGO]),
            time=float(st.steps[w] * self.config.control_dt),
            steps=int(st.steps[w]),
        )
        return out
