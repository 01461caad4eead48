"""Head-to-head evaluation: run an ego agent over a scenario set, in parallel processes.

Scenarios are run in chunks of worlds that start together in one batched simulator,
so one worker advances many episodes per Python step. A faulty opponent ends only its
own episode (outcome ``opponent_fault``); the run goes on.
"""
from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from f1tenth_h2h.agents import make_agent
from f1tenth_h2h.agents.base import DEFAULT_STEP_TIMEOUT, act_batch, agent_name, check_step_timeout, validate_action
from f1tenth_h2h.agents.context import agent_context
from f1tenth_h2h.envs.core import EGO, OPPONENT, HeadToHeadWorlds
from f1tenth_h2h.envs.opponents import OpponentPool, warn_unhonoured
from f1tenth_h2h.envs.outcomes import episode_outcome
from f1tenth_h2h.errors import F1TenthH2HError, ScenarioError, WorkerError
from f1tenth_h2h.evaluation.metrics import aggregate, markdown_table, write_csv
from f1tenth_h2h.observations import select
from f1tenth_h2h.scenarios.scenario_set import check_scenarios
from f1tenth_h2h.sim.simulator import SimConfig
from f1tenth_h2h.track.lookup import load_track

STUCK_FACTOR = 2.0
"""The process backend kills a worker whose opponent call has run this many times the
step timeout, plus one second (a merely slow call ends its episode in the worker)."""
SUMMARY_COLUMNS = {  # aggregate key -> table header with its unit
    "episodes": "scenarios", "safety_pct": "safety [%]", "overtake_pct": "overtake [%]",
    "follow_pct": "follow [%]", "collisions": "collisions", "mean_speed": "mean speed [m/s]",
    "peak_lat_acc_max": "peak lat. acc. [m/s²]", "opponent_faults": "opponent faults",
}


@dataclass
class EvaluationResult:
    """Per-scenario records (in scenario order) and their aggregate."""

    records: list[dict[str, Any]]
    summary: dict[str, float] = field(default_factory=dict)

    def to_csv(self, path: str | os.PathLike):
        """Write the per-scenario records as CSV (atomically)."""
        return write_csv(self.records, path)

    @property
    def opponents(self) -> list[str]:
        """The opponents the records were driven against, in first-seen order."""
        return list(dict.fromkeys(str(r.get("opponent", "?")) for r in self.records))

    def summary_markdown(self) -> str:
        """The aggregate as a one-row Markdown table, headers with units, the opponent named."""
        row = {"opponent": ", ".join(self.opponents), **self.summary}
        return markdown_table([row], ["opponent", *SUMMARY_COLUMNS], headers=SUMMARY_COLUMNS)


def make_ego_agents(ego: Any, n: int, track, sim_config, **kwargs) -> list:
    """One ego agent for all ``n`` worlds if it is batched, else one per world."""
    context = agent_context(track, sim_config, line="center", **kwargs)
    first = make_agent(ego, **context)
    if getattr(first, "batched", False):
        return [first]
    if isinstance(ego, (str, type)) or callable(ego) and not hasattr(ego, "act"):
        return [first] + [make_agent(ego, **context) for _ in range(n - 1)]
    return [first] + [copy.deepcopy(first) for _ in range(n - 1)]


def ego_actions(agents: list, obs: dict[str, np.ndarray]) -> np.ndarray:
    """``(K, 2)`` ego actions from a batched agent or one agent per world."""
    if len(agents) == 1 and getattr(agents[0], "batched", False):
        return act_batch(agents[0], obs)
    return np.stack([validate_action(a.act({k: v[i] for k, v in obs.items()}), source="ego agent")
                     for i, a in enumerate(agents)])


def agent_label(agent: Any) -> str:
    """A short name for an agent spec, for progress bars and tables: ``"policy.ckpt"``,
    ``"MyAgent"``, ``"follow_the_gap"``."""
    from f1tenth_h2h.evaluation.report import AgentSpec  # report imports this module

    if isinstance(agent, AgentSpec):
        path = agent.kwargs.get("path")
        if isinstance(path, str):
            return os.path.basename(path)
        agent = agent.agent
    if isinstance(agent, str):
        return agent.rpartition(":")[2] or agent
    if isinstance(agent, type) or callable(agent) and not hasattr(agent, "act"):
        return getattr(agent, "__name__", None) or repr(agent)
    return agent_name(agent)


def run_chunk(ego: Any, scenarios: Sequence, sim_config=None, ego_kwargs: dict | None = None,
              on_step: Callable[[dict, np.ndarray, np.ndarray], None] | None = None,
              perturb: Callable[[np.ndarray, dict], None] | None = None,
              opponent_step_timeout: float | None = DEFAULT_STEP_TIMEOUT,
              opponent: Any = None, opponent_kwargs: dict | None = None) -> list[dict]:
    """Run scenarios of one track together in a batched simulator; one record each.

    An opponent call slower than ``opponent_step_timeout`` seconds ends its episodes as
    ``opponent_fault`` (``"timeout: ..."``); ``None`` = no limit.

    ``on_step(obs, actions, active)``, if given, sees every control step before it is
    simulated: the ``(K, 2, ...)`` observations, the ``(K, 2, 2)`` actions about to be
    applied and the ``(K,)`` mask of worlds whose episode is still running (arrays are
    reused between steps: copy what you keep). Demonstration recording uses it.
    ``perturb(ego_actions, ego_obs)``, if given, then changes the ``(K, 2)`` ego actions in
    place before they are simulated: what ``on_step`` saw stays the label, what ``perturb``
    made is what the car does (noise-injected demonstrations, DART; a learner driving
    with the expert taking over, DAgger). Its ``ego_obs`` also holds the other car's
    ``opponent_pose`` ``(K, 3)`` when the view has poses.
    ``opponent`` / ``opponent_kwargs`` replace the scenarios' opponent (`OpponentPool`).
    """
    cfg = sim_config or SimConfig()
    track = load_track(scenarios[0].track)
    k = len(scenarios)
    opponents = OpponentPool(track, cfg, step_timeout=opponent_step_timeout, opponent=opponent,
                             opponent_kwargs=opponent_kwargs)
    worlds = HeadToHeadWorlds(track, k, sim_config=cfg, opponents=opponents)
    egos = make_ego_agents(ego, k, track, cfg, **(ego_kwargs or {}))
    for i, agent in enumerate(egos):
        agent.reset(seed=scenarios[i].seed)
    obs = worlds.reset_worlds(np.arange(k), list(scenarios), seed=scenarios[0].seed)
    records: list[dict | None] = [None] * k
    done = np.zeros(k, bool)

    def before_step(actions: np.ndarray) -> None:
        if on_step is not None:
            on_step(obs, actions, ~done)
        if perturb is not None:
            ego_now = actions[:, EGO].copy()
            perturb(ego_now, {**ego_obs, "opponent_pose": obs["pose"][:, OPPONENT]} if "pose" in obs else ego_obs)
            actions[:, EGO] = np.where(done[:, None], 0.0, ego_now)

    while not done.all():
        ego_obs = select(obs, (slice(None), EGO))
        obs, _, term, trunc, outcomes = worlds.step_ego(ego_actions(egos, ego_obs), active=~done,
                                                        before_step=before_step)
        for i in np.flatnonzero((term | trunc) & ~done):
            records[i] = {**_scenario_columns(scenarios[i]), **outcomes[i]}
            if opponent is not None:  # the record names the opponent that drove
                records[i]["opponent"] = agent_label(opponent)
            done[i] = True
    return records


def timeout_records(scenarios: Sequence, message: str) -> list[dict[str, Any]]:
    """Records of scenarios whose worker was killed with a stuck opponent: ``opponent_fault`` ``message``."""
    nan = float("nan")
    return [{**_scenario_columns(sc), **episode_outcome(gap=nan, collision_kinds=(None, None), opponent_fault=message),
             "gap": nan, "progress": nan, "opponent_progress": nan, "mean_speed": nan, "opponent_mean_speed": nan,
             "peak_lat_acc": nan, "time": nan, "steps": 0} for sc in scenarios]


def _scenario_columns(scenario) -> dict[str, Any]:
    d = scenario.to_dict()
    return {k: d[k] for k in ("scenario_id", "track", "s0", "delta_s0", "r_opp", "alpha_opp", "opponent", "seed")}


def evaluate(
    ego: Any,
    scenarios: Sequence,
    *,
    workers: int = 1,
    backend: Any = None,
    batch_size: int = 40,
    progress: bool = True,
    sim_config=None,
    ego_kwargs: dict | None = None,
    opponent_step_timeout: float | None = DEFAULT_STEP_TIMEOUT,
    opponent: Any = None,
    opponent_kwargs: dict | None = None,
    desc: str | None = None,
) -> EvaluationResult:
    """Evaluate an ego agent head-to-head over scenarios.

    Args:
        ego: an agent spec (``"pure_pursuit"``, ``"package.module:Class"``, a class, a
            factory) or an instance (copied per world unless it is batched).
        scenarios: a `ScenarioSet` or a list of scenarios (any tracks).
        workers: processes for the ``"process"`` backend (1 = in this process when
            ``backend`` is ``None``).
        backend: where chunks run: ``"local"`` (this process), ``"process"`` (a spawned
            pool of ``workers``), ``"ray"`` (Ray tasks, one CPU each; the cluster sets
            the parallelism) or a `~f1tenth_h2h.evaluation.backends.Backend`;
            ``None`` = local for 1 worker, else process. Records are the same for all.
        batch_size: scenarios simulated together per chunk.
        progress: show a progress bar.
        sim_config: simulator options (default: 40 Hz, full 1440-beam scans).
        ego_kwargs: extra constructor arguments for the ego agent.
        opponent_step_timeout: seconds one opponent call may take (default 10 s); a slower
            one ends its episodes as ``opponent_fault`` ``"timeout: ..."``. On the process
            backend a worker whose opponent call runs `STUCK_FACTOR` × that + 1 s is killed
            and its chunk's scenarios are recorded so. ``None`` = no limit.
        opponent: an agent spec (name, ``"package.module:Class"``, class or factory) that
            drives the opponent of every scenario instead of the one each names; the
            scenario's line, α_opp and speed cap still go to it. An opponent that does
            not declare ``speed_scale`` (``speed_cap``) cannot honour α_opp (the cap):
            that is warned about once (`ScenarioParameterWarning`).
        opponent_kwargs: extra constructor arguments for the opponent.
        desc: the progress bar's label (default ``"evaluate <agent>/<track>"``).

    Returns:
        per-scenario records (outcome, gap, progress, mean speed, peak lateral
        acceleration, collision kind, the scenario's fields) and the aggregate
        (safety %, overtake %, follow %, mean speed, peak lateral acceleration).

    Raises:
        AgentError: before anything runs, if the ego or an opponent cannot be built.
        EvaluationError: after every chunk has run, if any raised; it names the failed
            scenarios and carries the others' records as ``.result``.
    """
    from tqdm.auto import tqdm

    from f1tenth_h2h.evaluation.backends import EvaluationError, ProcessBackend, WorkerTimeout, make_backend

    scenarios = _checked(scenarios)
    timeout = check_step_timeout(opponent_step_timeout, "opponent_step_timeout")
    _check_opponents(scenarios, opponent, opponent_kwargs)
    runner = make_backend(backend, workers)
    if isinstance(runner, ProcessBackend) and runner.stuck_after is None and timeout is not None:
        runner = ProcessBackend(runner.workers, stuck_after=STUCK_FACTOR * timeout + 1.0)
    check_agents_build(ego, scenarios, sim_config, ego_kwargs, opponent, opponent_kwargs)
    chunks: list[list[int]] = []
    by_track: dict[str, list[int]] = {}
    for i, sc in enumerate(scenarios):
        by_track.setdefault(sc.track, []).append(i)
    for idx in by_track.values():
        chunks += [idx[j:j + batch_size] for j in range(0, len(idx), batch_size)]
    records: list[dict | None] = [None] * len(scenarios)
    errors: list[tuple[list[str], str]] = []
    first_error: BaseException | None = None
    where = next(iter(by_track)) if len(by_track) == 1 else f"{len(by_track)} tracks"
    bar = tqdm(total=len(scenarios), desc=desc or f"evaluate {agent_label(ego)}/{where}", unit="scenario",
               disable=not progress)
    args = [(ego, [scenarios[i] for i in idx], sim_config, ego_kwargs, None, None, timeout, opponent, opponent_kwargs)
            for idx in chunks]
    for out in runner.map(run_chunk, args):
        idx = chunks[out.index]
        if isinstance(out.error, WorkerTimeout):  # a stuck opponent: its chunk's scenarios are opponent faults
            out.result, out.error = timeout_records([scenarios[i] for i in idx], str(out.error)), None
        if out.error is None:
            for i, rec in zip(idx, out.result):
                records[i] = rec
        else:
            errors.append(([_scenario_id(scenarios[i], i) for i in idx], out.traceback or first_line(out.error)))
            first_error = first_error or out.error
        bar.update(len(idx))
    bar.close()
    done = [r for r in records if r is not None]
    result = EvaluationResult(done, aggregate(done))
    if errors and not done and isinstance(first_error, WorkerError):
        raise first_error  # every worker died before it reported: the hint says why, the tracebacks don't
    if errors:
        failed = [_scenario_id(sc, i) for i, sc in enumerate(scenarios) if records[i] is None]
        raise EvaluationError(
            f"{len(errors)} of {len(chunks)} chunks raised on backend {runner.name!r}; "
            f"{len(failed)} of {len(scenarios)} scenarios have no record "
            f"({', '.join(failed[:5])}{', ...' if len(failed) > 5 else ''}). First error: {first_line(first_error)}. "
            "The finished scenarios' records are in the exception's .result.",
            result, failed, errors,
        ) from first_error
    return result


def _checked(scenarios: Sequence) -> list:
    """The scenarios as a list, checked against their tracks' laps as the envs check them."""
    if isinstance(scenarios, (str, bytes)) or not hasattr(scenarios, "__iter__"):
        raise ScenarioError(f"scenarios: expected a ScenarioSet or a list of Scenario, got {type(scenarios).__name__}")
    items = list(scenarios)
    for i, sc in enumerate(items):
        if not hasattr(sc, "track"):
            raise ScenarioError(f"scenarios[{i}]: expected a Scenario, got {type(sc).__name__}")
    lengths = {}
    for name in dict.fromkeys(sc.track for sc in items):
        try:
            lengths[name] = load_track(name).length
        except F1TenthH2HError:  # that track's chunks fail and are reported; the others keep their records
            pass
    return check_scenarios(scenarios if hasattr(scenarios, "check_track_lengths") else items, lengths)
def check_agents_build(ego: Any, scenarios: Sequence, sim_config=None, ego_kwargs: dict | None = None,
                       opponent: Any = None, opponent_kwargs: dict | None = None) -> None:
    """Build the ego (and an ``opponent`` override) once on the first scenario's track, so a
    bad spec, a missing policy file or a failing constructor stops the run before it starts
    (and before a worker process reports it chunk by chunk)."""
    cfg = sim_config or SimConfig()
    track = load_track(scenarios[0].track)
    make_ego_agents(ego, 1, track, cfg, **(ego_kwargs or {}))
    if opponent is not None:  # the scenarios' own opponents fault only their own episodes (UnbuiltOpponent)
        OpponentPool(track, cfg, opponent, opponent_kwargs)._build(scenarios[0])


def first_line(err: BaseException | None) -> str:
    """``"Type: first line of the message"``: what a one-paragraph error report needs."""
    if err is None:
        return "?"
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text else type(err).__name__


def _scenario_id(scenario, index: int) -> str:
    """The scenario's id, or its position in the list when it has none."""
    return scenario.scenario_id or f"#{index}"


def _check_opponents(scenarios: Sequence, opponent: Any, opponent_kwargs: dict | None) -> None:
    """Resolve every opponent spec and warn here, in the calling process, about scenario
    parameters an opponent cannot honour (warnings in worker processes go unseen)."""
    pool = OpponentPool(None, None, opponent, opponent_kwargs)  # checks the arguments' types
    seen = set()
    for sc in scenarios:
        spec = pool.spec_for(sc)
        key = (spec if isinstance(spec, str) else id(spec), sc.alpha_opp != 1.0, sc.opponent_speed_cap is not None)
        if key not in seen:
            seen.add(key)
            warn_unhonoured(spec, sc, given=opponent_kwargs)
