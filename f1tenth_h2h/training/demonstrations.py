"""Record an expert driving the ego over a scenario set: the BC dataset (SPEC §6).

Scenarios run in chunks through `f1tenth_h2h.evaluation.head_to_head.run_chunk` (the
same batched engine, ego agents and opponents as evaluation), with a per-step hook
that records what BC and analysis need. Each chunk becomes one shard file, written
atomically by the worker that ran it; ``index.json`` is rewritten after every shard,
so an interrupted collection resumes by redoing only the shards that are missing.
The format is described in `f1tenth_h2h.training.dataset`.
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
import warnings
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Generator, Sequence

import numpy as np

from f1tenth_h2h.fingerprints import jsonable, sha256_file, short_hash
from f1tenth_h2h.observations import in_ego_frame
from f1tenth_h2h.workers import explain_broken_pool, process_pool
from f1tenth_h2h.training.dataset import (
    FORMAT_NAME,
    FORMAT_VERSION,
    INDEX_FILE,
    DatasetError,
    read_index,
    read_shard_meta,
    shard_name,
    write_json,
    write_readme,
    write_shard,
)
from f1tenth_h2h.training.runs import RunFolder


@dataclass(frozen=True)
class ActionNoise:
    """Noise injected into the expert's executed actions, labels kept clean (DART).

    A student driven by its own imperfect policy drifts into states the expert never
    visits; demonstrations whose car is pushed off the expert's path by this noise, with
    the expert's own (clean) action as the label at every step, show how it recovers.
    The noise is an Ornstein-Uhlenbeck process per world and action component, so it
    pushes for a while (``tau``) instead of averaging out step by step.

    Args:
        steer_std: stationary std of the steering noise, rad.
        speed_std: stationary std of the speed-command noise, m/s.
        tau: correlation time, s.
        push: a steering bias, rad, toward the other car while its centre is within
            ``push_distance`` metres and its centre less than a car length behind the
            ego's (0 = none). A student
            passes with about two thirds of its teacher's lateral room and drifts into the
            other car; a push makes demonstrations of exactly that, with the teacher's
            correction as the label.
        push_distance: m, see ``push``.
    """

    steer_std: float = 0.03
    speed_std: float = 0.3
    tau: float = 0.3
    push: float = 0.0
    push_distance: float = 1.2

    def __post_init__(self) -> None:
        for name in ("steer_std", "speed_std", "tau", "push", "push_distance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"ActionNoise.{name} must be a finite number >= 0, got {v!r}")
        if self.tau <= 0:
            raise ValueError(f"ActionNoise.tau must be > 0 s, got {self.tau!r}")

    def perturber(self, noisy: np.ndarray, control_dt: float, seed: int) -> Callable[[np.ndarray], None]:
        """The ``perturb`` hook of `run_chunk`: adds this noise to the worlds where ``noisy`` is True."""
        from f1tenth_h2h.agents.base import SPEED_MAX, SPEED_MIN, STEER_LIMIT

        rng = np.random.default_rng(seed)
        theta = min(1.0, control_dt / self.tau)
        std = np.array([self.steer_std, self.speed_std])
        state = rng.standard_normal((len(noisy), 2)) * std
        mask = np.asarray(noisy, bool)[:, None]

        def perturb(actions: np.ndarray, obs: dict | None = None) -> None:
            state[:] += -theta * state + std * math.sqrt(2.0 * theta) * rng.standard_normal(state.shape)
            actions += np.where(mask, state, 0.0)
            if self.push:
                actions[:, 0] += np.where(mask[:, 0], self._push_toward_opponent(obs), 0.0)
            np.clip(actions[:, 0], -STEER_LIMIT, STEER_LIMIT, out=actions[:, 0])
            np.clip(actions[:, 1], max(SPEED_MIN, 0.0), SPEED_MAX, out=actions[:, 1])

        return perturb

    def _push_toward_opponent(self, obs: dict | None) -> np.ndarray:
        """``(K,)`` steering bias: ``±push`` toward a near car beside or ahead, else 0."""
        from f1tenth_h2h.envs.outcomes import CAR_LENGTH

        if obs is None or "opponent_pose" not in obs:
            raise ValueError("ActionNoise.push needs the ego's pose and the opponent_pose in the observation")
        ahead, left = in_ego_frame(obs["pose"], np.asarray(obs["opponent_pose"])[:, :2])
        near = (np.hypot(ahead, left) < self.push_distance) & (ahead > -CAR_LENGTH)
        return np.where(near, self.push * np.sign(left), 0.0)

    def to_dict(self) -> dict[str, float]:
        """The recorded settings; the push's only when it is on, so plain DART keeps its fingerprint."""
        d = dataclasses.asdict(self)
        if not self.push:
            d.pop("push"), d.pop("push_distance")
        return d


@dataclass(frozen=True)
class LearnerDriving:
    """A learner drives the repeats, the expert labels every step and takes over when they disagree.

    Intervention-style DAgger: the student policy (``policy``, an End2Race checkpoint)
    drives, the expert computes its action on every step (so its memory follows the
    states it labels), and when the two differ by more than ``steer_gap`` rad or
    ``speed_gap`` m/s the expert drives for the next ``hold`` steps. The recorded labels
    are always the expert's: they show it recovering from the learner's own mistakes,
    the states a student reaches and plain demonstrations never contain.

    Args:
        policy: path of the learner's ``.ckpt``.
        steer_gap, speed_gap: disagreement that hands control to the expert.
        hold: control steps the expert then keeps it (20 = 0.5 s at 40 Hz).
        blend: control steps over which each hand-over is ramped (0 = a switch). The
            driven action moves from the learner's to the expert's by ``1/blend`` of the way
            per step, and back the same way when the hold ends; a switch at racing speed is
            a steering step at the friction limit, which sends the car into the wall.
    """

    policy: str
    steer_gap: float = 0.1
    speed_gap: float = 1.5
    hold: int = 20
    blend: int = 0

    def __post_init__(self) -> None:
        if not Path(self.policy).is_file():
            raise ValueError(f"LearnerDriving.policy: {self.policy} is not a file")
        for name in ("steer_gap", "speed_gap"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"LearnerDriving.{name} must be a positive number, got {v!r}")
        for name in ("hold", "blend"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"LearnerDriving.{name} must be an integer >= 0, got {v!r}")

    def perturber(self, driven: np.ndarray, control_dt: float, seed: int) -> Callable[[np.ndarray, dict], None]:
        """The ``perturb`` hook of `run_chunk`: the learner's action where ``driven``, unless the expert holds."""
        from f1tenth_h2h.agents.learned import LearnedAgent

        learner = LearnedAgent(self.policy)
        mask = np.asarray(driven, bool)
        expert_left = np.zeros(len(mask), np.int64)
        share = np.zeros(len(mask))  # the expert's share of the driven action (blend > 0)
        gap = np.array([self.steer_gap, self.speed_gap])
        rate = 1.0 / self.blend if self.blend else 1.0

        def perturb(actions: np.ndarray, obs: dict) -> None:
            mine = np.asarray(learner.act_batch(obs), dtype=np.float64)
            take_over = mask & (np.abs(mine - actions) > gap).any(axis=1)
            expert_left[take_over] = self.hold
            expert_holds = expert_left > 0
            expert_left[:] = np.maximum(expert_left - 1, 0)
            share[:] = np.clip(share + np.where(expert_holds, rate, -rate), 0.0, 1.0)
            w = share[mask, None]
            actions[mask] = w * actions[mask] + (1.0 - w) * mine[mask]

        return perturb


NOISY_SUFFIX = ":dart"
"""Scenario-id suffix of a noise-injected repeat (``<id>:dart<r>``)."""


def noisy_repeats(scenarios: Sequence, repeats: int) -> list:
    """Copies of ``scenarios`` for noise-injected runs: ids ``<id>:dart<r>``, fresh seeds."""
    out = []
    for r in range(1, repeats + 1):
        for sc in scenarios:
            seed = int(np.random.SeedSequence([int(sc.seed), r, 0xDA27]).generate_state(1)[0] & 0x7FFFFFFF)
            out.append(dataclasses.replace(sc, scenario_id=f"{sc.scenario_id}{NOISY_SUFFIX}{r}", seed=seed))
    return out


def is_noisy(scenario_id: str) -> bool:
    """Whether a recorded episode is a noise-injected repeat."""
    return NOISY_SUFFIX in scenario_id


class StepRecorder:
    """The ``on_step`` hook of `run_chunk`: keeps each running world's ego view and both poses."""

    def __init__(self, control_dt: float) -> None:
        self.control_dt = control_dt
        self.rows: dict[str, list[np.ndarray]] = {k: [] for k in ("scan", "speed", "action", "pose", "frenet")}
        self.active: list[np.ndarray] = []
        self.elapsed = 0.0
        self._t_last: float | None = None

    def __call__(self, obs: dict[str, np.ndarray], actions: np.ndarray, active: np.ndarray) -> None:
        now = time.perf_counter()
        if self._t_last is not None:
            self.elapsed += now - self._t_last
        self._t_last = now
        self.rows["scan"].append(obs["scan"][:, 0].astype(np.float16))
        self.rows["speed"].append(obs["speed"][:, :, 0].astype(np.float32))
        self.rows["action"].append(actions[:, 0].astype(np.float32))
        self.rows["pose"].append(obs["pose"].astype(np.float32))
        self.rows["frenet"].append(obs["frenet"].astype(np.float32))
        self.active.append(active.copy())

    def episodes(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Steps of all worlds concatenated world by world, and the ``(K + 1,)`` offsets."""
        active = np.stack(self.active)  # (T, K); a world stays inactive once its episode ended
        stacked = {k: np.stack(v) for k, v in self.rows.items()}  # (T, K, ...)
        lengths = active.sum(axis=0)
        offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        per_world = {k: [] for k in ("scan", "speed", "action", "pose", "car_speed", "frenet", "time")}
        for w, n in enumerate(lengths):
            per_world["scan"].append(stacked["scan"][:n, w])
            per_world["speed"].append(stacked["speed"][:n, w, 0])
            per_world["action"].append(stacked["action"][:n, w])
            per_world["pose"].append(stacked["pose"][:n, w])
            per_world["car_speed"].append(stacked["speed"][:n, w])
            per_world["frenet"].append(stacked["frenet"][:n, w])
            per_world["time"].append((np.arange(n) * self.control_dt).astype(np.float32))
        return {k: np.concatenate(v) for k, v in per_world.items()}, offsets


def collect_shard(
    out_dir: str | os.PathLike,
    shard: int,
    scenarios: Sequence,
    expert: Any,
    sim_config,
    fingerprint: str,
    expert_kwargs: dict | None = None,
    noise: ActionNoise | LearnerDriving | None = None,
) -> dict:
    """Run one chunk of scenarios with the expert as ego, write ``shard_<shard>.npz``; returns its meta.

    With ``noise``, the noise-injected repeats among ``scenarios`` (`is_noisy`) drive with
    it; every recorded action is the expert's own.
    """
    from f1tenth_h2h import __version__
    from f1tenth_h2h.evaluation.head_to_head import run_chunk

    t0 = time.perf_counter()
    rec = StepRecorder(sim_config.control_dt)
    noisy = np.array([is_noisy(sc.scenario_id) for sc in scenarios])
    perturb = (noise.perturber(noisy, sim_config.control_dt, seed=int(scenarios[0].seed) + 7919 * shard)
               if noise is not None and noisy.any() else None)
    records = run_chunk(expert, list(scenarios), sim_config, expert_kwargs, on_step=rec, perturb=perturb)
    steps, offsets = rec.episodes()
    episodes = []
    for j, (sc, r) in enumerate(zip(scenarios, records)):
        n = int(offsets[j + 1] - offsets[j])
        if n != r["steps"]:
            raise DatasetError(f"{sc.scenario_id}: recorded {n} steps but the episode lasted {r['steps']}")
        episodes.append({**sc.to_dict(), **r, "shard": shard_name(shard), "shard_episode": j})
    wall = time.perf_counter() - t0
    meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "package_version": __version__,
            "fingerprint": fingerprint, "shard": shard_name(shard),
            "scenario_ids": [sc.scenario_id for sc in scenarios],
            "sim_seed": int(scenarios[0].seed), "n_steps": int(offsets[-1]), "wall_s": round(wall, 3),
            "loop_s": round(rec.elapsed, 3), "episodes": episodes}
    write_shard(Path(out_dir) / shard_name(shard), steps, offsets, meta)
    return meta


def _label(spec: Any) -> str:
    if isinstance(spec, str):
        return spec
    obj = spec if isinstance(spec, type) or callable(spec) and not hasattr(spec, "act") else type(spec)
    return f"{obj.__module__}:{obj.__qualname__}" + ("" if obj is spec else " (instance)")


def plan_shards(scenarios: Sequence, chunk_size: int) -> list[list[int]]:
    """Scenario positions of each shard: per track (first-seen order), ``chunk_size`` at a time."""
    by_track: dict[str, list[int]] = {}
    for i, sc in enumerate(scenarios):
        by_track.setdefault(sc.track, []).append(i)
    return [idx[j:j + chunk_size] for idx in by_track.values() for j in range(0, len(idx), chunk_size)]


def collect_demonstrations(
    scenarios,
    out_dir: str | os.PathLike,
    *,
    expert: Any = "lattice",
    workers: int = 2,
    chunk_size: int = 40,
    beam_stride: int = 8,
    progress: bool = True,
    resume: bool = True,
    sim_config=None,
    expert_kwargs: dict | None = None,
    noise: ActionNoise | LearnerDriving | None = None,
    noise_repeats: int = 0,
    clean: bool = True,
) -> Path:
    """Record ``expert`` as the ego over every scenario; returns the dataset folder.

    Args:
        scenarios: a `ScenarioSet` or list of scenarios (any tracks; 8 s at 40 Hz
            gives 320 steps per episode).
        out_dir: dataset folder (created). A folder holding a dataset of another
            config raises `DatasetError`; pick a new folder or delete the old one.
        expert: agent spec for the ego (``"lattice"``, ``"pure_pursuit"``, a class, …).
        workers: processes (1 = in this process); results do not depend on it.
        chunk_size: scenarios simulated together, one shard each.
        beam_stride: record (and simulate) every ``beam_stride``-th of the 1440 beams.
        progress: show a tqdm bar.
        resume: skip shards already on disk with this config; ``False`` redoes them all.
        sim_config: simulator options (default 40 Hz); its ``beam_stride`` is set to
            ``beam_stride``.
        expert_kwargs: extra constructor arguments for the expert.
        noise: with ``noise_repeats`` > 0, every scenario is also driven ``noise_repeats``
            more times with this noise injected into the executed actions (ids
            ``<id>:dart<r>``, labels the expert's clean actions; see `ActionNoise`).
            ``noise`` may instead be `LearnerDriving` (a student drives the repeats, the
            expert takes over when they disagree: DAgger).
        noise_repeats: noise-injected runs per scenario (0 = clean demonstrations only).
        clean: also record the plain demonstrations (False: only the repeats).
    """
    from tqdm.auto import tqdm

    scenarios_list = _scenarios_to_record(scenarios, noise, noise_repeats, clean)
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    cfg = _sim_config(sim_config, beam_stride)
    config = _collection_config(scenarios, expert, expert_kwargs, cfg, chunk_size, noise, noise_repeats, clean)
    fingerprint = short_hash({"config": {k: v for k, v in config.items() if k != "scenario_set_version"},
                              "scenarios": [sc.to_dict() for sc in scenarios_list]})

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _run_folder(out, config, fingerprint).check_resume(read_index(out) if (out / INDEX_FILE).exists() else None)
    plan = plan_shards(scenarios_list, chunk_size)
    index = _Index(out, fingerprint, config, [sc.scenario_id for sc in scenarios_list], plan)
    if resume:
        index.metas.update(_finished_shards(out, plan, index.ids, fingerprint))
    index.save()
    write_readme(out, index.doc)
    todo = [k for k in range(len(plan)) if k not in index.metas]
    bar = tqdm(total=len(scenarios_list), initial=sum(len(plan[k]) for k in index.metas), desc="demonstrations",
               unit="scenario", disable=not progress)
    args = [(out, k, [scenarios_list[i] for i in plan[k]], expert, cfg, fingerprint, expert_kwargs,
             noise if noise_repeats else None) for k in todo]
    try:
        with contextlib.closing(_collect_shards(args, workers)) as finished:  # closing stops the pool on errors
            for k, meta in finished:
                index.metas[k] = meta
                index.save()
                bar.update(len(plan[k]))
    finally:
        bar.close()
    write_readme(out, index.doc)
    return out


def _scenarios_to_record(scenarios, noise: ActionNoise | LearnerDriving | None, noise_repeats: int,
                         clean: bool) -> list:
    """The episodes to record: the scenarios (if ``clean``), then their noise-injected repeats."""
    scenarios_list = list(scenarios)
    if not scenarios_list:
        raise ValueError("collect_demonstrations: no scenarios given")
    if isinstance(noise_repeats, bool) or not isinstance(noise_repeats, int) or noise_repeats < 0:
        raise ValueError(f"noise_repeats must be an integer >= 0, got {noise_repeats!r}")
    if noise_repeats and noise is None:
        raise ValueError("noise_repeats > 0 needs noise=ActionNoise(...)")
    if noise_repeats:
        scenarios_list = (scenarios_list if clean else []) + noisy_repeats(scenarios_list, noise_repeats)
    elif not clean:
        raise ValueError("clean=False needs noise_repeats > 0 (there would be nothing to record)")
    ids = [sc.scenario_id for sc in scenarios_list]
    if len(set(ids)) != len(ids) or "" in ids:
        raise ValueError("collect_demonstrations: scenarios need unique, non-empty scenario_id values "
                         "(a ScenarioSet assigns them)")
    return scenarios_list


def _sim_config(sim_config, beam_stride: int):
    """The simulator options (default 40 Hz) with ``beam_stride``; another stride there is a conflict."""
    from f1tenth_h2h.sim.simulator import SimConfig

    cfg = sim_config or SimConfig()
    if cfg.beam_stride not in (1, beam_stride):
        raise ValueError(f"sim_config.beam_stride={cfg.beam_stride} conflicts with beam_stride={beam_stride}")
    return dataclasses.replace(cfg, beam_stride=beam_stride)


def _collection_config(scenarios, expert: Any, expert_kwargs: dict | None, cfg, chunk_size: int,
                       noise: ActionNoise | LearnerDriving | None, noise_repeats: int, clean: bool) -> dict:
    """The dataset's ``config``: everything but the scenarios that its recordings depend on."""
    config = {
        "expert": _label(expert), "expert_kwargs": jsonable(expert_kwargs or {}), "beam_stride": cfg.beam_stride,
        "n_beams": cfg.n_beams, "scan_dtype": "float16", "chunk_size": chunk_size,
        "sim_config": jsonable(dataclasses.asdict(cfg)),
        "scenario_set": getattr(scenarios, "name", None), "scenario_set_version": getattr(scenarios, "version", None),
    }
    if noise_repeats:  # absent otherwise, so clean collections keep their fingerprint
        settings = noise.to_dict() if isinstance(noise, ActionNoise) else dataclasses.asdict(noise)
        config.update(noise={"kind": type(noise).__name__, **settings}, noise_repeats=noise_repeats)
        if isinstance(noise, LearnerDriving):
            config["noise"]["policy_sha256"] = sha256_file(noise.policy)
    if not clean:
        config["clean"] = False
    return config


def _same_collection(old: dict, new: dict) -> list[str]:
    """What makes a stored dataset another collection (`RunFolder.differences`): another fingerprint,
    shown as the config fields that differ, or else the scenario list."""
    if old.get("fingerprint") == new["fingerprint"]:
        return []
    old_cfg, config = old.get("config", {}), new["config"]
    diff = [k for k in config if k != "scenario_set_version" and old_cfg.get(k) != config[k]]
    return [f"{k}: {old_cfg.get(k)!r} on disk vs {config[k]!r} now" for k in diff] or ["the scenario list"]


def _run_folder(out: Path, config: dict, fingerprint: str) -> RunFolder:
    return RunFolder(out, {"fingerprint": fingerprint, "config": config}, INDEX_FILE,
                     what="demonstrations made with another config", advice="use a new folder or delete the old one",
                     differences=_same_collection, error=DatasetError)


def _finished_shards(out: Path, plan: list[list[int]], ids: list[str], fingerprint: str) -> dict[int, dict]:
    """Meta data of the shards already on disk for this collection; a damaged one is deleted (collected again)."""
    metas: dict[int, dict] = {}
    for k, idx in enumerate(plan):
        if not (out / shard_name(k)).exists():
            continue
        try:
            meta = read_shard_meta(out / shard_name(k))
        except DatasetError as err:  # damaged (e.g. truncated by a full disk): collect it again
            warnings.warn(f"{err}; collecting this shard again", stacklevel=3)
            (out / shard_name(k)).unlink()
            continue
        if meta.get("fingerprint") != fingerprint or meta.get("scenario_ids") != [ids[i] for i in idx]:
            raise DatasetError(f"{out / shard_name(k)} belongs to another collection "
                               f"(fingerprint {meta.get('fingerprint')}, expected {fingerprint}); "
                               "use a new folder or delete the old one")
        metas[k] = meta
    return metas


class _Index:
    """``index.json`` of a collection in progress: rewritten from the finished shards' meta data."""

    def __init__(self, out: Path, fingerprint: str, config: dict, ids: list[str], plan: list[list[int]]) -> None:
        from f1tenth_h2h import __version__

        self.out, self.ids, self.plan = out, ids, plan
        self.metas: dict[int, dict] = {}
        self.doc = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "package_version": __version__,
                    "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "fingerprint": fingerprint, "config": config,
                    "n_scenarios": len(ids), "complete": False, "shards": [], "episodes": []}

    def save(self) -> None:
        shards = [self.metas[k] for k in sorted(self.metas)]
        self.doc["shards"] = [{key: m[key] for key in ("shard", "scenario_ids", "sim_seed", "n_steps", "wall_s",
                                                        "loop_s", "package_version")}
                              | {"bytes": (self.out / m["shard"]).stat().st_size} for m in shards]
        episodes = {e["scenario_id"]: e for m in shards for e in m["episodes"]}
        self.doc["episodes"] = [episodes[i] for i in self.ids if i in episodes]
        self.doc["complete"] = len(self.metas) == len(self.plan)
        write_json(self.out / INDEX_FILE, self.doc)


def _collect_shards(args: list[tuple], workers: int) -> Generator[tuple[int, dict], None, None]:
    """``(shard, meta)`` of each `collect_shard` call as it finishes: here, or in ``workers`` processes."""
    if workers == 1 or len(args) <= 1:
        for a in args:
            yield a[1], collect_shard(*a)
        return
    with process_pool(min(workers, len(args))) as pool:
        futures = {pool.submit(collect_shard, *a): a for a in args}
        for fut in as_completed(futures):
            err = fut.exception()
            if err is not None:
                raise explain_broken_pool(err) from err
            yield futures[fut][1], fut.result()
