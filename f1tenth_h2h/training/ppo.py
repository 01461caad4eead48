"""PPO fine-tuning of a BC End2Race policy (paper §III-E) with sb3-contrib ``RecurrentPPO``.

Each iteration every world drives one trajectory of its scenario (``n_steps`` = the
8 s scenario at 40 Hz; ``n_envs`` = all scenarios of the set, the paper's 720 on
Austin), and one PPO update follows. With ``align_episodes`` a world whose episode
ended early (collision) starts a filler episode so the batch keeps its size; at the
next iteration every world starts fresh again, so each iteration measures exactly one
episode per world, the paper's training curve (Fig. 4b). Scenarios are cycled: every
reset takes the next ones, so with ``n_envs`` = the set size each iteration covers the
whole set; with fewer worlds successive iterations walk through it (an iteration that
restarts worlds early skips a block of ``n_envs``).

Output folder (``out_dir``):

* ``run.json``     the config and the BC checkpoint it started from (resuming checks it)
* ``curve.csv``    one row per iteration (`CURVE_COLUMNS`), rewritten atomically
* ``last.pt``      resume state after the last finished iteration: policy and optimizer
  state dicts, counters, RNG states and the env's scenario-cycle position, a plain
  ``torch.save`` dict read with ``torch.load(weights_only=True)`` (no pickled code runs).
  A resumed run reproduces an uninterrupted one bit for bit on the CPU (with
  ``align_episodes``, every iteration starts all worlds afresh, so nothing mid-episode is lost)
* ``policy.ckpt``  the fine-tuned actor as an End2Race checkpoint (`save_policy`), at the end
* ``snapshots/iter_NNNN.ckpt`` every ``snapshot_every`` iterations; ``tb/`` TensorBoard
* ``focus.json``   with ``focus`` > 1: the scenarios the BC start failed, visited more often
                   (a resume reads them back instead of evaluating the start again);
                   ``focus_mirror.json`` the same on the mirror image (`PPOConfig.mirror`)
"""
from __future__ import annotations

import copy
import io
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.envs.rewards import RewardConfig
from f1tenth_h2h.errors import PolicyError, TrainingError
from f1tenth_h2h.fingerprints import sha256_file
from f1tenth_h2h.track.mirror import mirror_name
from f1tenth_h2h.training import runs
from f1tenth_h2h.training.runs import (
    RunFolder,
    config_differences,
    config_from_dict,
    resolve_device,
    rng_states,
    set_rng_states,
    with_defaults,
    write_curve,
)

_REWARD = RewardConfig()
RESUMABLE_CHANGES = ("iterations", "device", "snapshot_every", "torch_threads", "start_weight")
"""Config fields that may differ when a run is resumed."""
RESUME_FILE = "last.pt"
RESUME_FORMAT = "f1tenth_h2h.ppo_resume"
RESUME_VERSION = 1

CURVE_COLUMNS = (
    "iteration", "timesteps", "episodes", "safety_pct", "overtake_pct", "follow_pct", "collision_pct",
    "opponent_fault_pct", "mean_episode_reward", "mean_speed", "mean_progress", "extra_episodes",
    "steer_std", "speed_std", "approx_kl", "clip_fraction", "policy_loss", "value_loss",
    "explained_variance", "rollout_seconds", "train_seconds", "seconds",
)
"""``curve.csv`` columns. Percentages are over ``episodes`` (one per world per iteration
with ``align_episodes``; every episode that ended in the iteration otherwise);
``extra_episodes`` counts filler episodes that ended too (not in the percentages);
``seconds`` is the iteration's wall time."""


@dataclass(frozen=True)
class PPOConfig:
    """PPO fine-tuning settings (defaults: the paper's).

    Args:
        track: training track.
        scenarios: scenario-set name or JSON path; its scenarios on ``track`` are used.
        mirror: the share of the worlds that drive the left-right mirror image of ``track``
            (``"<track>:mirror"``, `f1tenth_h2h.track.mirror`) on the same scenarios mirrored,
            with their own focus (``focus_mirror.json``). Austin turns mostly left, and the
            novel tracks' sharpest bends are right-hand hairpins where a policy trained on
            Austin alone hits the wall behind a braking car. 0 = the track only (the paper's).
        n_envs: parallel worlds; ``None`` = one per scenario (paper: 720).
        n_steps: steps per world per iteration (320 = one 8 s scenario at 40 Hz).
        iterations: PPO iterations (rollout + update); the paper's "500 epochs".
        lr, clip_range, gamma, gae_lambda, n_epochs, ent_coef, vf_coef, max_grad_norm,
            target_kl: as in SB3 PPO.
        batch_size: minibatch size in steps; ``None`` = the whole rollout in one batch.
        action_std: initial Gaussian std (steer rad, speed m/s).
        learn_std: learn the std (True) or keep it at ``action_std`` (a fixed exploration
            noise: short runs stay stable, as a learned std tends to grow on noisy advantages).
        noise_tau: correlation time in seconds of the rollouts' exploration noise (an
            Ornstein-Uhlenbeck draw per world with the same Gaussian marginal,
            `f1tenth_h2h.policies.sb3_policy`); 0 = a fresh draw every step (SB3's and the
            paper's). Fresh draws at 40 Hz average out before they move the car off its line.
        value_warmup: first iterations that train only the fresh value head (the actor and
            std frozen), so the first policy updates use advantages of a fitted critic;
            their curve rows are the BC policy's own rollouts, a "before" baseline.
        warmup_until_ev: if set, the value-only warm-up goes on past ``value_warmup``
            iterations until an iteration's explained variance reaches this (at most
            ``max_value_warmup`` iterations in all).
        max_value_warmup: cap on the warm-up iterations ``warmup_until_ev`` may add.
        critic_lr_scale: the critic's learning rate as a multiple of ``lr`` (1 = one rate,
            SB3's and the paper's). The fresh value head fits in a few iterations at a
            rate far above the BC actor's (`f1tenth_h2h.training.critic_optim`).
        shuffle_scenarios: visit the set in a seeded random order instead of its own. With
            ``n_envs`` smaller than the set, each iteration's block is then a sample of the
            whole track, not one stretch of it (the set is ordered by start position).
        focus: scenarios the BC start fails (collides in, or follows through without passing;
            one deterministic evaluation of it over the set before the first iteration) are
            visited this many times per pass over the set, the others once, so the rollouts
            dwell on what the start cannot yet do (prioritised replay of levels). 1 = every
            scenario alike (SB3's and the paper's). Which ones: ``focus.json`` in the run folder.
        critic: ``"shared"`` (value head on the detached actor GRU) or ``"separate"``.
        sequence_steps: if set, the update cuts each world's rollout into sequences of this
            many steps, each from the recurrent state stored at its start (truncated
            backpropagation through time, `f1tenth_h2h.training.rollout_buffer`): about twice
            the update's samples/s on a CPU. ``None``: whole rollouts (SB3's and the paper's).
        align_episodes: restart every world at each iteration (needs ``n_steps`` to cover
            the scenario duration).
        variant: if set, the BC checkpoint must be this End2Race variant (e.g. ``"gru"``).
        network: with ``variant``, `NetworkConfig` field overrides the checkpoint must also
            have (as `BCConfig.network`), e.g. ``{"mixture": 3}``.
        reward_progress, reward_collision, reward_time, reward_near, reward_near_distance,
            reward_lead: the env's `RewardConfig` (``reward_near`` and ``reward_lead`` 0, the
            paper's reward, leave out the penalty for driving close to the other car and the
            bonus for taking the lead).
        device: ``"auto"``, ``"cpu"`` or ``"cuda"``.
        seed: seeds the model, the scenario noise and the env.
        snapshot_every: also save an End2Race checkpoint every this many iterations (0 = never).
        average_decay: if set, the saved policy (``policy.ckpt`` and the snapshots) is a running
            average of the actor's weights, which starts at the BC weights and moves after every
            iteration that trains the actor: ``average = d·average + (1 − d)·actor``. The rollouts
            still use the actor as trained. None = the actor as trained (SB3's and the paper's).
            At the quick preset's budget the policy swings by several points from iteration to
            iteration (docs/results.md, fourth round); an average of the last iterates damps that.
        start_weight: the saved policy is ``(1 − w)·PPO + w·start`` in weight space, PPO being the
            actor or its running average and start the BC policy it began from (WiSE-FT,
            `f1tenth_h2h.policies.network.interpolate_networks`). The rollouts still use the actor
            as trained. 0 = PPO's weights (SB3's and the paper's). Measured (docs/results.md, eighth
            round): for the quick preset's seed, half way is better than either end and keeps the
            start's laps on tracks PPO never drove; over three seeds it lifts the mean and caps a
            collapsed run. A finished run run again with another weight is re-saved, not retrained.
        anchor_weight: after every iteration that trains the actor, the actor itself moves this
            fraction of the way back to the BC start in weight space, so the rollouts too stay near
            it (a soft trust region around the start; 0 = none, SB3's and the paper's). Measured at
            0.1 (docs/results.md, eighth round): three seeds within 1.5 points of Austin safety (mean
            83.0) where the quick preset's PPO spans 10.9 (mean 81.6); the best seed is lower.
        torch_threads: ``torch.set_num_threads`` for the run (``None`` = leave it).
    """

    track: str = "Austin"
    scenarios: str = "austin_grid_v1"
    mirror: float = 0.0
    n_envs: int | None = None
    n_steps: int = 320
    iterations: int = 500
    lr: float = 1e-5
    clip_range: float = 0.2
    gamma: float = 0.99
    gae_lambda: float = 0.95
    n_epochs: int = 10
    batch_size: int | None = None
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None
    action_std: tuple[float, float] = (0.05, 0.5)
    learn_std: bool = True
    noise_tau: float = 0.0
    value_warmup: int = 0
    warmup_until_ev: float | None = None
    max_value_warmup: int = 8
    critic_lr_scale: float = 1.0
    shuffle_scenarios: bool = False
    focus: int = 1
    critic: str = "shared"
    sequence_steps: int | None = None
    align_episodes: bool = True
    variant: str | None = None
    network: dict = field(default_factory=dict)
    reward_progress: float = _REWARD.progress
    reward_collision: float = _REWARD.collision
    reward_time: float = _REWARD.time
    reward_near: float = _REWARD.near
    reward_near_distance: float = _REWARD.near_distance
    reward_lead: float = _REWARD.lead
    device: str = "auto"
    seed: int = 0
    snapshot_every: int = 50
    torch_threads: int | None = None
    average_decay: float | None = None
    start_weight: float = 0.0
    anchor_weight: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "action_std", tuple(float(s) for s in self.action_std))
        for name in ("n_steps", "iterations", "n_epochs"):
            _check_int(name, getattr(self, name), 1)
        for name in ("n_envs", "batch_size", "torch_threads", "sequence_steps"):
            if getattr(self, name) is not None:
                _check_int(name, getattr(self, name), 1)
        _check_int("snapshot_every", self.snapshot_every, 0)
        _check_int("value_warmup", self.value_warmup, 0)
        _check_int("max_value_warmup", self.max_value_warmup, 0)
        if not (isinstance(self.critic_lr_scale, (int, float)) and math.isfinite(self.critic_lr_scale)
                and self.critic_lr_scale > 0):
            raise TrainingError(f"PPOConfig.critic_lr_scale must be a positive number, got {self.critic_lr_scale!r}")
        if self.warmup_until_ev is not None and not (isinstance(self.warmup_until_ev, (int, float))
                                                     and -1.0 <= self.warmup_until_ev <= 1.0):
            raise TrainingError(f"PPOConfig.warmup_until_ev must be None or in [-1, 1], got {self.warmup_until_ev!r}")
        _check_int("seed", self.seed, 0)
        _check_int("focus", self.focus, 1)
        for name in ("lr", "clip_range", "max_grad_norm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise TrainingError(f"PPOConfig.{name} must be a positive number, got {getattr(self, name)!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise TrainingError(f"PPOConfig.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if len(self.action_std) != 2 or not all(math.isfinite(s) and s > 0 for s in self.action_std):
            raise TrainingError(f"PPOConfig.action_std must be two positive numbers, got {self.action_std!r}")
        if self.critic not in ("shared", "separate"):
            raise TrainingError(f"PPOConfig.critic must be 'shared' or 'separate', got {self.critic!r}")
        if self.average_decay is not None and not (isinstance(self.average_decay, float)
                                                   and 0.0 < self.average_decay < 1.0):
            raise TrainingError("PPOConfig.average_decay must be None or a float in (0, 1), "
                                f"got {self.average_decay!r}")
        if isinstance(self.noise_tau, bool) or not (isinstance(self.noise_tau, (int, float))
                                                    and math.isfinite(self.noise_tau) and self.noise_tau >= 0):
            raise TrainingError(f"PPOConfig.noise_tau must be a number of seconds >= 0, got {self.noise_tau!r}")
        for name in ("start_weight", "anchor_weight", "mirror"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                               and 0.0 <= value <= 1.0):
                raise TrainingError(f"PPOConfig.{name} must be a number in [0, 1], got {value!r}")
        try:
            self.reward()
        except ValueError as exc:
            raise TrainingError(f"PPOConfig reward_*: {exc}") from None
        if self.device != "auto" and not self.device.startswith(("cpu", "cuda")):
            raise TrainingError(f"PPOConfig.device must be 'auto', 'cpu' or 'cuda[:i]', got {self.device!r}")

    def reward(self) -> RewardConfig:
        return RewardConfig(progress=self.reward_progress, collision=self.reward_collision, time=self.reward_time,
                            near=self.reward_near, near_distance=self.reward_near_distance, lead=self.reward_lead)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["action_std"] = list(self.action_std)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PPOConfig":
        return config_from_dict(cls, d)


def _check_int(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise TrainingError(f"PPOConfig.{name} must be an integer >= {low}, got {value!r}")


@dataclass(frozen=True)
class PPOResult:
    """What `finetune_ppo` left in ``out_dir``."""

    out_dir: Path
    policy_path: Path  # policy.ckpt (End2Race checkpoint)
    model_path: Path  # last.pt (resume state, `RESUME_FORMAT`)
    curve_path: Path  # curve.csv
    iterations: int  # iterations done in total
    iterations_this_run: int
    timesteps: int
    last: dict[str, float]  # the last curve row


# --------------------------------------------------------------------------- statistics
class _IterationStats:
    """Episode bookkeeping over one rollout, from the VecEnv's final ``infos``."""

    def __init__(self, n_envs: int, align: bool) -> None:
        self.n_envs, self.align = n_envs, align
        self.returns = np.zeros(n_envs)
        self.begin()

    def begin(self, fresh: bool = False) -> None:
        if fresh:
            self.returns[:] = 0.0
        self.episodes: list[tuple[dict, float]] = []
        self.extra = 0
        self.seen = np.zeros(self.n_envs, dtype=bool)
        self.actions: list[np.ndarray] = []

    def step(self, rewards: np.ndarray, dones: np.ndarray, infos: list[dict], actions: np.ndarray) -> None:
        self.returns += rewards
        self.actions.append(np.asarray(actions, dtype=np.float64).reshape(-1, 2))
        for i in np.flatnonzero(dones):
            if self.align and self.seen[i]:
                self.extra += 1
            else:
                self.episodes.append((infos[i], float(self.returns[i])))
            self.seen[i] = True
            self.returns[i] = 0.0

    def summary(self) -> dict[str, float]:
        n = len(self.episodes)
        infos = [info for info, _ in self.episodes]

        def pct(pred) -> float:
            return 100.0 * sum(bool(pred(o)) for o in infos) / n if n else math.nan

        def mean(values) -> float:
            values = list(values)
            return float(np.mean(values)) if values else math.nan

        acts = np.concatenate(self.actions) if self.actions else np.zeros((0, 2))
        return {
            "episodes": n,
            "safety_pct": pct(lambda o: not o.get("collision", False)),
            "overtake_pct": pct(lambda o: o.get("outcome") == "overtake"),
            "follow_pct": pct(lambda o: o.get("outcome") == "follow"),
            "collision_pct": pct(lambda o: o.get("collision", False)),
            "opponent_fault_pct": pct(lambda o: o.get("outcome") == "opponent_fault"),
            "mean_episode_reward": mean(r for _, r in self.episodes),
            "mean_speed": mean(o.get("mean_speed", math.nan) for o in infos),
            "mean_progress": mean(o.get("progress", math.nan) for o in infos),
            "extra_episodes": self.extra,
            "steer_std": float(acts[:, 0].std()) if len(acts) else math.nan,
            "speed_std": float(acts[:, 1].std()) if len(acts) else math.nan,
        }


def _callback(stats: _IterationStats, clock: dict[str, float]):
    from stable_baselines3.common.callbacks import BaseCallback

    class _Collect(BaseCallback):
        def _on_rollout_start(self) -> None:
            clock["rollout_start"] = time.perf_counter()

        def _on_step(self) -> bool:
            loc = self.locals  # called before SB3 adds the time-out bootstrap to ``rewards``
            stats.step(loc["rewards"], loc["dones"], loc["infos"], loc["clipped_actions"])
            return True

        def _on_rollout_end(self) -> None:
            clock["rollout_end"] = time.perf_counter()

    return _Collect()


# --------------------------------------------------------------------------- files
CURVE_INT_COLUMNS = frozenset({"iteration", "timesteps", "episodes", "extra_episodes"})


def read_curve_rows(path: str | os.PathLike) -> list[dict[str, float]]:
    """The rows of a PPO ``curve.csv`` (ints for counts, floats elsewhere); none if it does not exist."""
    return runs.read_curve_rows(path, CURVE_INT_COLUMNS)


def _run_doc(config: PPOConfig, bc_path: Path, network: dict[str, Any], n_envs: int) -> dict[str, Any]:
    from f1tenth_h2h import __version__
    import sb3_contrib
    import stable_baselines3
    import torch

    return {"ppo_config": config.to_dict(), "n_envs": n_envs, "network": network,
            "bc_checkpoint": str(bc_path), "bc_sha256": sha256_file(bc_path),
            # str(): torch.__version__ is a TorchVersion, which weights_only loading refuses
            "versions": {"f1tenth_h2h": str(__version__), "torch": str(torch.__version__),
                         "stable_baselines3": str(stable_baselines3.__version__),
                         "sb3_contrib": str(sb3_contrib.__version__)}}


def _same_ppo_run(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What makes a stored PPO run another one: its config, BC checkpoint or network (`RunFolder.differences`)."""
    from f1tenth_h2h.policies.network import NetworkConfig

    stored = with_defaults(PPOConfig().to_dict(), old.get("ppo_config"))
    diff = config_differences(stored, new["ppo_config"], RESUMABLE_CHANGES)
    if old.get("bc_sha256") != new["bc_sha256"]:
        diff.append(f"bc checkpoint: {old.get('bc_checkpoint')!r} there vs {new['bc_checkpoint']!r} now "
                    "(contents differ)")
    if with_defaults(NetworkConfig().to_dict(), old.get("network")) != new["network"]:
        diff.append("network config")
    return diff


def _open_folder(out: Path, run: dict[str, Any]) -> RunFolder:
    """The run folder, created; a folder with a resume file must hold this run (same settings)."""
    folder = RunFolder(out, run, "run.json", what="a PPO run with other settings",
                       advice="use a new out_dir, or the same settings to resume", differences=_same_ppo_run)
    if folder.file("last.zip").exists() and not folder.file(RESUME_FILE).exists():
        raise TrainingError(f"{out / 'last.zip'} is the resume file of an older version of this package, an SB3 "
                            "zip that only SB3's unpickling loader reads (it can run code stored in the file), so it "
                            "is not loaded; use a new out_dir, or delete last.zip to restart this run from the BC "
                            "checkpoint")
    if folder.file(RESUME_FILE).exists():
        if not folder.file("run.json").is_file():
            raise TrainingError(f"{out} has {RESUME_FILE} but no run.json; it is not a PPO run folder of this package")
        folder.check_resume(folder.stored_identity())
    out.mkdir(parents=True, exist_ok=True)
    return folder


# --------------------------------------------------------------------------- setup
def _scenarios(config: PPOConfig, track) -> list:
    from f1tenth_h2h.scenarios import load_scenario_set

    sset = load_scenario_set(config.scenarios)
    if track.name not in sset.tracks:
        raise TrainingError(f"scenario set {config.scenarios!r} has no scenarios on track {track.name!r} "
                            f"(it has {sset.tracks})")
    sset = sset.filter(track=track.name)
    sset.check_track_lengths({track.name: track.length})
    return list(sset)


def _visiting_order(config: PPOConfig, scenarios: list, bc_path: Path, record: Path) -> list:
    """The order the worlds take the scenarios in: each failure of the BC start ``focus`` times
    (`PPOConfig.focus`, the failures written to ``record``), then shuffled (`shuffle_scenarios`)."""
    from f1tenth_h2h.atomic import write_json

    if config.focus > 1:
        key = _focus_key(bc_path, scenarios)
        failed = _stored_failures(record, key, len(scenarios))
        if failed is None:
            failed = _start_failures(bc_path, scenarios)
            write_json(record, {
                "focus": config.focus, "scenarios": len(scenarios), "failed": len(failed), "key": key,
                "failed_index": failed.tolist(), "failed_ids": [scenarios[i].scenario_id or str(i) for i in failed]})
        repeats = np.ones(len(scenarios), np.int64)
        repeats[failed] = config.focus
        scenarios = [scenarios[i] for i in np.repeat(np.arange(len(scenarios)), repeats)]
    if config.shuffle_scenarios:  # blocks of n_envs < the set are then samples of the whole track
        order = np.random.default_rng(config.seed).permutation(len(scenarios))
        scenarios = [scenarios[i] for i in order]
    return scenarios


def _focus_key(bc_path: Path, scenarios: list) -> str:
    """What the start's failures depend on: its weights, the scenarios in order, the simulator's version."""
    from f1tenth_h2h import __version__
    from f1tenth_h2h.fingerprints import short_hash

    return short_hash({"bc_sha256": sha256_file(bc_path), "version": str(__version__),
                       "scenarios": [sc.to_dict() for sc in scenarios]})


def _stored_failures(record: Path, key: str, n: int) -> np.ndarray | None:
    """The failures an earlier start of this run found (a resume), if ``record`` holds them for ``key``."""
    import json

    try:
        doc = json.loads(record.read_text())
        failed = [int(i) for i in doc["failed_index"]] if isinstance(doc, dict) and doc.get("key") == key else None
    except (OSError, ValueError, KeyError, TypeError):
        return None  # absent or unreadable: evaluate again
    if failed is None or any(i < 0 or i >= n for i in failed):
        return None
    return np.asarray(failed, np.int64)


def _start_failures(bc_path: Path, scenarios: list) -> np.ndarray:
    """Indices of the scenarios the policy in ``bc_path`` does not pass in (a collision or a follow)."""
    from f1tenth_h2h.evaluation.head_to_head import evaluate

    res = evaluate("learned", scenarios, ego_kwargs={"path": str(bc_path)}, progress=False)
    return np.flatnonzero([r["outcome"] in ("collision", "follow") for r in res.records])


def _logger(out: Path):
    from stable_baselines3.common.logger import configure

    try:
        import torch.utils.tensorboard  # noqa: F401  (optional)
        formats = ["tensorboard"]
    except ImportError:
        formats = []
    return configure(str(out / "tb") if formats else None, formats)


def _load_bc(path: Path, variant: str | None, network: dict | None = None):
    from f1tenth_h2h.policies.checkpoint import load_policy
    from f1tenth_h2h.policies.network import variant_config

    try:
        return load_policy(path, expect=variant_config(variant, **(network or {})) if variant else None)
    except PolicyError as err:
        raise TrainingError(f"BC checkpoint cannot start this PPO run: {err}") from err


# --------------------------------------------------------------------------- main
def finetune_ppo(bc_checkpoint: str | os.PathLike, out_dir: str | os.PathLike,
                 config: PPOConfig | None = None, progress: bool = True) -> PPOResult:
    """Fine-tune the BC policy in ``bc_checkpoint`` with RecurrentPPO; resumable.

    Rerunning with the same ``out_dir`` and config continues after the last finished
    iteration (``iterations`` may be raised); another config or BC checkpoint raises
    `TrainingError` naming the fields. Writes the files listed in the module docstring.
    """
    import torch

    from f1tenth_h2h.track.lookup import load_track

    config = config or PPOConfig()
    if config.torch_threads is not None:
        torch.set_num_threads(config.torch_threads)
    bc_path = Path(bc_checkpoint)
    net, bc_info = _load_bc(bc_path, config.variant, config.network)
    device = resolve_device(config.device, "PPOConfig")
    track = load_track(config.track)
    scenarios = _scenarios(config, track)
    n_envs = config.n_envs or len(scenarios) * (2 if config.mirror else 1)
    sizes = _world_split(config, n_envs)  # before any work: a share that leaves a part empty is refused
    folder = _open_folder(Path(out_dir), _run_doc(config, bc_path, net.config.to_dict(), n_envs))
    parts = [(track, scenarios, "focus.json")]
    if config.mirror:
        parts.append((load_track(mirror_name(track.name)), _mirrored(scenarios, track.name), "focus_mirror.json"))
    parts = [(t, _visiting_order(config, sc, bc_path, folder.file(record))) for t, sc, record in parts]
    model_path = folder.file(RESUME_FILE)
    resume = _read_resume(model_path, device) if model_path.exists() else None
    env = _make_env(config, parts, sizes)
    if resume is None:
        folder.write_identity()
    model = _make_model(net, env, config, device, n_envs * config.n_steps)
    weights = _WeightSpace.build(model, config, net)
    done = _restore(model, env, resume, n_envs * config.n_steps, model_path, weights) if resume is not None else 0
    _finish_setup(model, folder.path, config.sequence_steps)
    rows = [r for r in read_curve_rows(folder.file("curve.csv")) if r["iteration"] <= done]  # curve may be a row ahead
    start_done = done
    done = _iterate(model, env, folder, config, bc_info, rows, done, progress, weights)

    policy_path = folder.file("policy.ckpt")
    _save_actor(policy_path, model, config, folder.identity, bc_info, done, rows[-1] if rows else {}, weights)
    return PPOResult(out_dir=folder.path, policy_path=policy_path, model_path=model_path,
                     curve_path=folder.file("curve.csv"), iterations=done, iterations_this_run=done - start_done,
                     timesteps=int(model.num_timesteps), last=rows[-1] if rows else {})


def _mirrored(scenarios: list, track_name: str) -> list:
    """The scenarios on the mirror image of their track: the same starts, lines and speeds."""
    mirror = mirror_name(track_name)
    return [replace(sc, track=mirror, scenario_id=(
        mirror + sc.scenario_id[len(track_name):] if (sc.scenario_id or "").startswith(track_name)
        else sc.scenario_id)) for sc in scenarios]


def _world_split(config: PPOConfig, n_envs: int) -> list[int]:
    """Worlds on the track and (with ``mirror``) on its mirror image."""
    if not config.mirror:
        return [n_envs]
    n_mirror = int(round(n_envs * config.mirror))
    if not 0 < n_mirror < n_envs:
        raise TrainingError(f"PPOConfig.mirror={config.mirror!r} of {n_envs} worlds leaves the track or its "
                            "mirror image without a world; use a share that gives each at least one")
    return [n_envs - n_mirror, n_mirror]


def _control_dt(env) -> float:
    return float(env.get_attr("worlds", [0])[0].config.control_dt)


def _make_env(config: PPOConfig, parts: list[tuple[Any, list]], sizes: list[int]):
    """The training VecEnv: one `H2HVecEnv` of ``sizes[j]`` worlds per ``(track, scenarios)`` part
    (side by side in a `ConcatVecEnv` when there are several); with ``align_episodes``, ``n_steps``
    must cover the longest scenario."""
    from f1tenth_h2h.envs.concat_vec_env import ConcatVecEnv
    from f1tenth_h2h.envs.vec_env import H2HVecEnv

    envs = [H2HVecEnv(track, n, scenarios, reward=config.reward(), seed=config.seed + j)
            for j, ((track, scenarios), n) in enumerate(zip(parts, sizes))]
    env = envs[0] if len(envs) == 1 else ConcatVecEnv(envs)
    dt = _control_dt(env)
    longest = max(int(round(sc.duration / dt)) for _, scenarios in parts for sc in scenarios)
    if config.align_episodes and config.n_steps < longest:
        raise TrainingError(f"align_episodes needs n_steps >= the longest scenario ({longest} steps at "
                            f"{1 / dt:g} Hz); got n_steps={config.n_steps}. Raise n_steps or set align_episodes=False")
    return env


def _make_model(net, env, config: PPOConfig, device: str, steps_per_iter: int):
    """RecurrentPPO around the BC network, with the critic's learning rate (before any restore:
    the saved optimizer state has the two parameter groups)."""
    from f1tenth_h2h.policies.sb3_policy import recurrent_ppo_from_network
    from f1tenth_h2h.training.critic_optim import use_critic_learning_rate

    model = recurrent_ppo_from_network(
        net, env, critic=config.critic, action_std=config.action_std,
        noise_correlation=math.exp(-_control_dt(env) / config.noise_tau) if config.noise_tau else 0.0,
        learning_rate=config.lr, n_steps=config.n_steps, batch_size=config.batch_size or steps_per_iter,
        n_epochs=config.n_epochs, gamma=config.gamma, gae_lambda=config.gae_lambda,
        clip_range=config.clip_range, ent_coef=config.ent_coef, vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm, target_kl=config.target_kl,
        seed=config.seed, device=device, verbose=0,
    )
    if config.critic_lr_scale != 1.0:
        use_critic_learning_rate(model, config.critic_lr_scale)
    return model


def _finish_setup(model, out: Path, sequence_steps: int | None) -> None:
    """The rollout buffer and logger every run uses, restored or fresh."""
    from f1tenth_h2h.training.rollout_buffer import use_episode_spanning_buffer

    use_episode_spanning_buffer(model, sequence_steps)  # sequences run across episode starts: no 4x padding
    model.set_logger(_logger(out))


@dataclass
class _WeightSpace:
    """What a run keeps in weight space beside the actor: the BC start the actor is pulled back to
    (`PPOConfig.anchor_weight`) and the saved policy leans back to (`start_weight`), and the running
    average of the actor (`average_decay`); either is None when its options are off."""

    config: PPOConfig
    start: Any = None
    average: Any = None

    @classmethod
    def build(cls, model, config: PPOConfig, bc_net) -> "_WeightSpace":
        """Both at the BC weights, before the first update (and before a resume restores the run's)."""
        from f1tenth_h2h.policies.sb3_policy import network_from_policy

        start = copy.deepcopy(bc_net) if config.start_weight > 0 or config.anchor_weight > 0 else None
        average = network_from_policy(model.policy).requires_grad_(False) if config.average_decay is not None else None
        return cls(config, start, average)

    def after_update(self, model) -> None:
        """After an update that trained the actor: pull it toward the start, then fold it into the average."""
        from f1tenth_h2h.policies.sb3_policy import blend_policy_into, pull_policy_toward

        if self.config.anchor_weight > 0:
            pull_policy_toward(model.policy, self.start, self.config.anchor_weight)
        if self.average is not None:
            blend_policy_into(self.average, model.policy, 1.0 - self.config.average_decay)

    def saved_network(self, model):
        """The policy to save: the actor (or its average), leaning ``start_weight`` back to the start."""
        from f1tenth_h2h.policies.network import interpolate_networks
        from f1tenth_h2h.policies.sb3_policy import network_from_policy

        net = self.average if self.average is not None else network_from_policy(model.policy)
        if self.start is not None and self.config.start_weight > 0:
            net = interpolate_networks(net, self.start, self.config.start_weight)
        return net


def _iterate(model, env, folder: RunFolder, config: PPOConfig, bc_info: dict[str, Any],
             rows: list[dict[str, float]], done: int, progress: bool, weights: _WeightSpace) -> int:
    """Run iterations until ``config.iterations`` are done, appending to ``rows``; returns the count done."""
    from tqdm.auto import tqdm

    stats = _IterationStats(env.num_envs, config.align_episodes)
    clock: dict[str, float] = {}
    callback = _callback(stats, clock)
    bar = tqdm(total=config.iterations, initial=min(done, config.iterations), desc="PPO", unit="it",
               disable=not progress, dynamic_ncols=True)
    try:
        while done < config.iterations:
            done += 1
            actor = _actor_trains(config, rows, done - 1)
            row = _iteration(model, env, config, stats, clock, callback, actor, done)
            rows.append(row)
            if actor:
                weights.after_update(model)
            _log_iteration(model, env, folder, config, bc_info, rows, done, weights)
            bar.update(1)
            bar.set_postfix(safety=f"{row['safety_pct']:.1f}", overtake=f"{row['overtake_pct']:.1f}",
                            reward=f"{row['mean_episode_reward']:.2f}")
    finally:
        bar.close()
        model.logger.close()
    return done


def _iteration(model, env, config: PPOConfig, stats: _IterationStats, clock: dict[str, float], callback,
               actor: bool, it: int) -> dict[str, float]:
    """Iteration ``it``: one rollout of every world and one PPO update (of the actor too, if
    ``actor``; else of the value head only); returns its curve row."""
    t0 = time.perf_counter()
    fresh = model._last_obs is None
    if config.align_episodes and not fresh and not np.all(model._last_episode_starts):
        model._last_obs = env.reset()  # restart worlds that are mid-episode: one trajectory each
        model._last_episode_starts = np.ones(env.num_envs, dtype=bool)
        fresh = True
    stats.begin(fresh=fresh)
    _train_actor(model, actor, config.learn_std)
    model.learn(env.num_envs * config.n_steps, callback=callback, reset_num_timesteps=False, log_interval=None,
                progress_bar=False)
    return _row(it, model, stats, clock, t0, time.perf_counter())


def _log_iteration(model, env, folder: RunFolder, config: PPOConfig, bc_info: dict[str, Any],
                   rows: list[dict[str, float]], done: int, weights: _WeightSpace) -> None:
    """Log the iteration's row, then save the curve, the resume state and (when due) a snapshot."""
    row = rows[-1]
    for k, v in row.items():
        model.logger.record(f"h2h/{k}", v)
    model.logger.dump(step=model.num_timesteps)
    write_curve(folder.file("curve.csv"), CURVE_COLUMNS, rows)  # curve first: a crash before the model re-runs it
    _save_resume(folder.file(RESUME_FILE), model, env, config, done, weights.average)
    if config.snapshot_every and done % config.snapshot_every == 0:
        _save_actor(folder.file("snapshots") / f"iter_{done:04d}.ckpt", model, config, folder.identity, bc_info,
                    done, row, weights)


def _actor_trains(config: PPOConfig, rows: list[dict[str, float]], done: int) -> bool:
    """Whether iteration ``done + 1`` updates the actor, or is still a value-only warm-up."""
    if done < config.value_warmup:
        return False
    if config.warmup_until_ev is None or done >= config.max_value_warmup:
        return True
    # the warm-up ends once an iteration's critic explained enough of the returns, and stays ended
    return any(r["explained_variance"] >= config.warmup_until_ev for r in rows[:done])


def _save_resume(path: Path, model, env, config: PPOConfig, iterations: int, average=None) -> Path:
    """Write what resuming needs as a plain ``torch.save`` dict of tensors, lists and numbers."""
    import torch

    states = model._last_lstm_states
    doc = {
        "format": RESUME_FORMAT, "version": RESUME_VERSION, "iterations": iterations,
        "ppo_config": config.to_dict(),
        "num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num),
        "policy": {k: v.detach().cpu().clone() for k, v in model.policy.state_dict().items()},
        "optimizer": model.policy.optimizer.state_dict(),
        "lstm_states": [t.detach().cpu().clone() for t in (*states.pi, *states.vf)],
        "env": env.restart_state(),
        "rng": rng_states(),
        "average": ({k: v.detach().cpu().clone() for k, v in average.state_dict().items()}
                    if average is not None else {}),
    }
    buffer = io.BytesIO()
    torch.save(doc, buffer)
    return atomic_write(path, lambda f: f.write(buffer.getvalue()))


def _read_resume(path: Path, device: str) -> dict[str, Any]:
    """The resume dict of ``path`` (``weights_only=True``: a planted pickle is refused, not run)."""
    import torch

    from f1tenth_h2h.policies.checkpoint import load_error_text

    try:
        doc = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file: one clear error
        raise TrainingError(f"{path} is not a readable PPO resume file ({load_error_text(err)}); it is read "
                            "with torch.load(weights_only=True), which refuses pickled objects") from err
    if not isinstance(doc, dict) or doc.get("format") != RESUME_FORMAT or doc.get("version") != RESUME_VERSION:
        found = (doc.get("format"), doc.get("version")) if isinstance(doc, dict) else type(doc).__name__
        raise TrainingError(f"{path}: format {found!r}, expected a PPO resume file ({RESUME_FORMAT!r}, "
                            f"version {RESUME_VERSION})")
    return doc


def _restore(model, env, doc: dict[str, Any], steps_per_iter: int, path: Path, weights: _WeightSpace) -> int:
    """Put the model, the env and the RNGs back where the run stood; returns the iterations done."""
    import torch
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    if doc["num_timesteps"] != doc["iterations"] * steps_per_iter:
        raise TrainingError(f"{path}: {doc['num_timesteps']} timesteps after {doc['iterations']} iterations do not fit "
                            f"{steps_per_iter} steps per iteration")
    try:
        model.policy.load_state_dict(doc["policy"])
        model.policy.optimizer.load_state_dict(doc["optimizer"])
        if weights.average is not None:
            if not doc.get("average"):
                raise TrainingError(f"{path} holds no weight average, but average_decay is set")
            weights.average.load_state_dict(doc["average"])
    except (RuntimeError, ValueError, KeyError) as err:
        raise TrainingError(f"{path}: the stored policy does not fit this run's network: {err}") from err
    model.num_timesteps, model._n_updates, model._episode_num = (
        int(doc["num_timesteps"]), int(doc["n_updates"]), int(doc["episode_num"]))
    h_pi, c_pi, h_vf, c_vf = (torch.as_tensor(t, device=model.device) for t in doc["lstm_states"])
    model._last_lstm_states = RNNStates((h_pi, c_pi), (h_vf, c_vf))
    model._last_obs = env.restart(doc["env"])  # the episodes the uninterrupted run starts next
    model._last_episode_starts = np.ones(env.num_envs, dtype=bool)
    set_rng_states(doc["rng"])
    return int(doc["iterations"])


def _train_actor(model, actor: bool, std: bool) -> None:
    """Let the next update change the actor (and the std, if ``std``) or only the value head."""
    for module in model.policy.actor_modules():
        for p in module.parameters():
            p.requires_grad_(actor)
    model.policy.log_std.requires_grad_(actor and std)


def _row(it: int, model, stats: _IterationStats, clock: dict[str, float], t0: float, t1: float) -> dict[str, float]:
    train = model.logger.name_to_value
    rollout_s = clock.get("rollout_end", t0) - clock.get("rollout_start", t0)
    row: dict[str, Any] = {"iteration": it, "timesteps": int(model.num_timesteps)}
    row.update(stats.summary())
    row.update({
        "approx_kl": float(train.get("train/approx_kl", math.nan)),
        "clip_fraction": float(train.get("train/clip_fraction", math.nan)),
        "policy_loss": float(train.get("train/policy_gradient_loss", math.nan)),
        "value_loss": float(train.get("train/value_loss", math.nan)),
        "explained_variance": float(train.get("train/explained_variance", math.nan)),
        "rollout_seconds": rollout_s,
        "train_seconds": (t1 - t0) - rollout_s,
        "seconds": t1 - t0,
    })
    return row


def _save_actor(path: Path, model, config: PPOConfig, run: dict[str, Any], bc_info: dict[str, Any],
                iterations: int, row: dict[str, float], weights: _WeightSpace) -> Path:
    """The policy `_WeightSpace.saved_network` gives as an End2Race checkpoint, so BC and PPO
    policies load the same way."""
    from f1tenth_h2h.policies.checkpoint import save_policy

    return save_policy(path, weights.saved_network(model), info={
        "stage": "ppo", "iterations": iterations, "timesteps": int(model.num_timesteps),
        "seed": config.seed, "ppo_config": config.to_dict(), "n_envs": run["n_envs"],
        "bc_checkpoint": run["bc_checkpoint"], "bc_sha256": run["bc_sha256"],
        "bc_info": {k: v for k, v in bc_info.items() if isinstance(v, (str, int, float, bool, type(None)))},
        "final": {k: float(v) for k, v in row.items()},
        "action_std": [float(s) for s in model.policy.log_std.detach().exp().cpu()],
        "versions": run["versions"],
    })
