"""Head-to-head evaluation: run an ego agent over a scenario set, in parallel processes.

Scenarios are run in chunks of worlds that start together in one batched simulator,
so one worker advances many episodes per Python step. A faulty opponent ends only its
own episode (outcome ``opponent_fault``); the run goes on.
"""
from __future__ import annotations

import os
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from f1tenth_h2h.evaluation.metrics import aggregate, markdown_table, write_csv
from f1tenth_h2h.workers import process_pool


@dataclass
class EvaluationResult:
    """Per-scenario records (in scenario order) and their aggregate."""

    records: list[dict[str, Any]]
    summary: dict[str, float] = field(default_factory=dict)

    def to_csv(self, path: str | os.PathLike):
        """Write the per-scenario records as CSV (atomically)."""
        return write_csv(self.records, path)

    def summary_markdown(self) -> str:
        cols = ["episodes", "safety_pct", "overtake_pct", "follow_pct", "collisions", "mean_speed", "peak_lat_acc_max"]
        return markdown_table([self.summary], cols)


def make_ego_agents(ego: Any, n: int, track, sim_config, **kwargs) -> list:
    """One ego agent for all ``n`` worlds if it is batched, else one per world."""
    import copy

    from f1tenth_h2h.agents import make_agent

    context = dict(track=track, lidar=sim_config.lidar, beam_stride=sim_config.beam_stride,
                   control_dt=sim_config.control_dt, line="center", **kwargs)
    first = make_agent(ego, **context)
    if getattr(first, "batched", False):
        return [first]
    if isinstance(ego, (str, type)) or callable(ego) and not hasattr(ego, "act"):
        return [first] + [make_agent(ego, **context) for _ in range(n - 1)]
    return [first] + [copy.deepcopy(first) for _ in range(n - 1)]


def ego_actions(agents: list, obs: dict[str, np.ndarray]) -> np.ndarray:
    """``(K, 2)`` ego actions from a batched agent or one agent per world."""
    from f1tenth_h2h.agents.base import act_batch, validate_action

    if len(agents) == 1 and getattr(agents[0], "batched", False):
        return act_batch(agents[0], obs)
    return np.stack([validate_action(a.act({k: v[i] for k, v in obs.items()}), source="ego agent")
                     for i, a in enumerate(agents)])


def run_chunk(ego: Any, scenarios: Sequence, sim_config=None, ego_kwargs: dict | None = None,
              on_step: Callable[[dict, np.ndarray, np.ndarray], None] | None = None) -> list[dict]:
    """Run scenarios of one track together in a batched simulator; one record each.

    ``on_step(obs, actions, active)``, if given, sees every control step before it is
    simulated: the ``(K, 2, ...)`` observations, the ``(K, 2, 2)`` actions about to be
    applied and the ``(K,)`` mask of worlds whose episode is still running (arrays are
    reused between steps: copy what you keep). Demonstration recording uses it.
    """
    from f1tenth_h2h.envs.core import HeadToHeadWorlds
    from f1tenth_h2h.envs.opponents import OpponentPool
    from f1tenth_h2h.sim.simulator import SimConfig
    from f1tenth_h2h.track.lookup import load_track

    cfg = sim_config or SimConfig()
    track = load_track(scenarios[0].track)
    k = len(scenarios)
    worlds = HeadToHeadWorlds(track, k, sim_config=cfg)
    opponents = OpponentPool(track, cfg)
    egos = make_ego_agents(ego, k, track, cfg, **(ego_kwargs or {}))
    for i, agent in enumerate(egos):
        agent.reset(seed=scenarios[i].seed)
    for i, sc in enumerate(scenarios):
        opponents.reset(sc, world=i, seed=sc.seed)
    obs = worlds.reset_worlds(np.arange(k), list(scenarios), seed=scenarios[0].seed)
    records: list[dict | None] = [None] * k
    done = np.zeros(k, bool)
    actions = np.zeros((k, 2, 2))
    while not done.all():
        ego_obs = {key: v[:, 0] for key, v in obs.items()}
        opp_obs = {key: v[:, 1] for key, v in obs.items()}
        actions[:, 0] = ego_actions(egos, ego_obs)
        actions[:, 1], faults = opponents.act(list(scenarios), opp_obs)
        actions[done] = 0.0
        if on_step is not None:
            on_step(obs, actions, ~done)
        obs, _, term, trunc, outcomes = worlds.step(actions, faults=[None if d else f for f, d in zip(faults, done)])
        for i in np.flatnonzero((term | trunc) & ~done):
            records[i] = {**_scenario_columns(scenarios[i]), **outcomes[i]}
            done[i] = True
    return records


def _scenario_columns(scenario) -> dict[str, Any]:
    d = scenario.to_dict()
    return {k: d[k] for k in ("scenario_id", "track", "s0", "delta_s0", "r_opp", "alpha_opp", "opponent", "seed")}


def evaluate(
    ego: Any,
    scenarios: Sequence,
    *,
    workers: int = 1,
    batch_size: int = 40,
    progress: bool = True,
    sim_config=None,
    ego_kwargs: dict | None = None,
) -> EvaluationResult:
    """Evaluate an ego agent head-to-head over scenarios.

    Args:
        ego: an agent spec (``"pure_pursuit"``, ``"package.module:Class"``, a class, a
            factory) or an instance (copied per world unless it is batched).
        scenarios: a `ScenarioSet` or a list of scenarios (any tracks).
        workers: processes to run chunks in (1 = in this process).
        batch_size: scenarios simulated together per chunk.
        progress: show a progress bar.
        sim_config: simulator options (default: 40 Hz, full 1440-beam scans).
        ego_kwargs: extra constructor arguments for the ego agent.

    Returns:
        per-scenario records (outcome, gap, progress, mean speed, peak lateral
        acceleration, collision kind, the scenario's fields) and the aggregate
        (safety %, overtake %, follow %, mean speed, peak lateral acceleration).
    """
    from tqdm.auto import tqdm

    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("no scenarios to evaluate")
    chunks: list[list[int]] = []
    by_track: dict[str, list[int]] = {}
    for i, sc in enumerate(scenarios):
        by_track.setdefault(sc.track, []).append(i)
    for idx in by_track.values():
        chunks += [idx[j:j + batch_size] for j in range(0, len(idx), batch_size)]
    records: list[dict | None] = [None] * len(scenarios)
    bar = tqdm(total=len(scenarios), desc="evaluate", unit="scenario", disable=not progress)
    if workers <= 1:
        for idx in chunks:
            for i, rec in zip(idx, run_chunk(ego, [scenarios[i] for i in idx], sim_config, ego_kwargs)):
                records[i] = rec
            bar.update(len(idx))
    else:
        with process_pool(workers) as pool:
            futures = {pool.submit(run_chunk, ego, [scenarios[i] for i in idx], sim_config, ego_kwargs): idx
                       for idx in chunks}
            for fut in as_completed(futures):
                idx = futures[fut]
                for i, rec in zip(idx, fut.result()):
                    records[i] = rec
                bar.update(len(idx))
    bar.close()
    return EvaluationResult(records, aggregate(records))
