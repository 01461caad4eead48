"""The End2Race pipeline as named stages over one run folder, with presets.

``demos → bc → ablation → ppo → evaluate``: expert demonstrations on the Austin grid,
behaviour cloning of the GRU policy, the BC ablation variants, RecurrentPPO fine-tuning
(GRU, and LSTM from the LSTM BC policy), then the paper's tables and figures. Every
stage writes into its own sub-folder and resumes there (each trainer and the report
cache finished work), so rerunning the same command after an interruption, or with more
stages, redoes nothing already done. A run folder::

    pipeline.json     preset, versions, and per-stage wall times (rewritten after each stage)
    demos/            DemonstrationDataset (f1tenth_h2h.training.dataset)
    bc/gru/           train_bc output (policy.ckpt, curve.csv, last.pt, tb/)
    ablation/<v>/     the ablation variants' train_bc outputs (and a GRU row of their epoch
                      count when that differs from the main BC run's)
    ppo/<core>/       finetune_ppo output (policy.ckpt, curve.csv, last.pt, tb/); with several
                      GRU seeds, one such folder per seed in ppo/gru/seed_<s>/ and their
                      mean in ppo/gru/policy.ckpt
    report/           tables (.md/.csv/.json), figures, overtake.gif, results.md

Presets: ``smoke`` (seconds: CI's end-to-end check), ``quick`` (a 2-core CPU in under an
hour: every stage, smaller), ``paper`` (the paper's scale: 500 BC epochs, 500 PPO
iterations over all 720 Austin scenarios, full 720/240-scenario evaluation grids).
"""
from __future__ import annotations

import dataclasses
import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from f1tenth_h2h.atomic import write_json
from f1tenth_h2h.errors import TrainingError
from f1tenth_h2h.evaluation.tables import NOVEL_TRACKS, PAPER_TRACKS
from f1tenth_h2h.training.bc import BCConfig
from f1tenth_h2h.training.demonstrations import ActionNoise, LearnerDriving
from f1tenth_h2h.training.ppo import PPOConfig

STAGES = ("demos", "bc", "dagger", "ablation", "ppo", "evaluate")

ABLATION_LABELS = {"gru": "GRU (BC)", "no_norm": "No Norm.", "linear_norm": "Linear Norm.", "mlp": "MLP",
                   "transformer": "Transformer", "lstm": "LSTM"}
"""Ablation-table row label of each network variant (paper Table IV's names)."""


@dataclass(frozen=True)
class Preset:
    """Everything a pipeline run does, stage by stage.

    Args:
        name, description: shown in logs and results.md.
        demo_set: scenario set the expert demonstrates on (paper: Austin's 720-grid).
        demo_limit: seeded subset of it (0 = all).
        expert_kwargs: `LatticePlanner` options of the teacher that records the
            demonstrations ({} = the paper's expert); a teacher with options is evaluated
            as its own row ("Teacher") beside the paper's expert.
        demo_noise, demo_noise_repeats: noise-injected (DART) repeats of every
            demonstration scenario (`f1tenth_h2h.training.demonstrations.ActionNoise`).
        dagger_rounds: DAgger rounds after BC (0 = none, the paper's). Each round the
            latest BC policy drives every demonstration scenario once with the teacher
            labelling and taking over when they disagree (`LearnerDriving`), then BC goes
            on from that policy over all data so far for ``dagger_bc``'s epochs.
        dagger_bc: BC settings of the DAgger fine-tunes (None = ``bc``).
        dagger_steer_gap, dagger_speed_gap, dagger_hold: when the teacher takes over.
        dagger_blend: steps over which each hand-over is ramped (0 = a switch).
        bc: the GRU policy's BC settings.
        ablation: variants trained like ``bc`` for the ablation table (``lstm`` is also
            what the LSTM PPO run starts from).
        ablation_epochs: BC epochs of the ablation variants (None = ``bc.epochs``); when it
            differs, a GRU is trained at that count too, so the table compares like with like.
        ppo: PPO settings of the GRU run; ``ppo_lstm``: of the LSTM run (None = skip it).
        ppo_seeds: GRU PPO runs from the BC stage, seeded ``ppo.seed``, ``ppo.seed + 1``, …;
            with more than one, each runs in ``ppo/gru/seed_<s>/`` and ``ppo/gru/policy.ckpt``
            is the mean of their policies in weight space (a model soup: what one seed's
            rollouts happened to teach it averages out).
        eval_limit: scenarios per track of the 720-grids (0 = all); ``unseen_limit``:
            of the 240 Follow-the-Gap sets.
        eval_tracks, unseen_tracks: tracks of Tables I-II and of Table III.
        tables: which comparison tables to make.
        baselines: extra agents evaluated beside Expert/BC/PPO (label -> spec).
        trajectory_figures: Fig. 3-style figures drawn (PPO policy, Austin grid).
        gif: save a GIF of one PPO overtake.
    """

    name: str
    description: str
    demo_set: str = "austin_grid_v1"
    demo_limit: int = 0
    expert_kwargs: dict = field(default_factory=dict)
    demo_noise: ActionNoise | None = None
    demo_noise_repeats: int = 0
    dagger_rounds: int = 0
    dagger_bc: BCConfig | None = None
    dagger_steer_gap: float = LearnerDriving.steer_gap
    dagger_speed_gap: float = LearnerDriving.speed_gap
    dagger_hold: int = LearnerDriving.hold
    dagger_blend: int = LearnerDriving.blend
    bc: BCConfig = field(default_factory=BCConfig)
    ablation: tuple[str, ...] = ("no_norm", "linear_norm", "mlp", "transformer", "lstm")
    ablation_epochs: int | None = None
    ppo: PPOConfig = field(default_factory=PPOConfig)
    ppo_lstm: PPOConfig | None = field(default_factory=lambda: PPOConfig(variant="lstm"))
    ppo_seeds: int = 1
    eval_limit: int = 0
    unseen_limit: int = 0
    eval_tracks: tuple[str, ...] = PAPER_TRACKS
    unseen_tracks: tuple[str, ...] = NOVEL_TRACKS
    tables: tuple[str, ...] = ("timed_trials", "head_to_head", "unseen_opponent")
    baselines: dict = field(default_factory=lambda: {"Pure Pursuit": "pure_pursuit",
                                                     "Follow-the-Gap": "follow_the_gap"})
    trajectory_figures: int = 4
    gif: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.ppo_seeds, bool) or not isinstance(self.ppo_seeds, int) or self.ppo_seeds < 1:
            raise TrainingError(f"Preset.ppo_seeds must be an integer >= 1, got {self.ppo_seeds!r}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["bc"], d["ppo"] = self.bc.to_dict(), self.ppo.to_dict()
        d["dagger_bc"] = self.dagger_bc.to_dict() if self.dagger_bc else None
        d["ppo_lstm"] = self.ppo_lstm.to_dict() if self.ppo_lstm else None
        return d

    def with_device(self, device: str) -> "Preset":
        """The same preset training on ``device`` (``auto``, ``cpu``, ``cuda``)."""
        return dataclasses.replace(
            self, bc=dataclasses.replace(self.bc, device=device), ppo=dataclasses.replace(self.ppo, device=device),
            ppo_lstm=dataclasses.replace(self.ppo_lstm, device=device) if self.ppo_lstm else None)


QUICK_TEACHER = {"keep_pace": 0.7, "side_bias": 0.05, "profile_v_max": 8.5, "profile_brake": 4.0}
"""`LatticePlanner` options of our teacher: ``keep_pace`` and ``side_bias`` (on the full Austin grid:
98.2 % safety, 94.9 % overtakes against the paper expert's 92.5 / 91.8, before issue 12's fidelity
changes) and a faster speed profile, capped at 8.5 m/s and braking at 4 m/s² instead of 7.5 and 7
(fifteenth round: 95.0 / 92.8 on Austin against 96.1 / 92.8, every lap 3-4 s faster, 89.2 / 49.0 %
against the unseen opponent against 90.4 / 36.8: the pace to pass it). See docs/results.md."""

QUICK_PPO_STD = (0.015, 0.2)
"""Fixed exploration std (steer rad, speed m/s) of our PPO runs (measured on the full Austin grid
from the same BC + DAgger start: 76.8 / 74.7 % and faster laps on all four tracks, against 69.7 /
58.5 % and slower laps at the paper's (0.05, 0.5); see docs/results.md)."""

QUICK_BC = BCConfig(epochs=20, lr=1e-3, lr_final=1e-4, batch_size=32, chunk_steps=80, burn_in=40,
                    checkpoint_every=1, ema_decay=0.998, toward_weight=4.0, near_distance=3.0,
                    mirror=0.5, mirror_distance=3.0)
"""BC of our quick preset: truncated-BPTT windows (measured on the full Austin grid: 78.1 / 75.1 % after
20 epochs in 482 s, against 76.7 / 71.5 % for 12 whole-episode epochs in 450-510 s), a running
average of the weights (three seeds at 76.5-77.6 % safety, against 71.5-78.1 % without), steering
errors toward a car within 3 m weighing 4x (81.8 / 80.4 % with 73 sideswipes, against 77.6 / 73.6 % with
128; seventh round) and half the windows away from the other car (beyond 3 m) trained as their mirror
image: Austin turns mostly left, and without it one of two BC seeds crashed Hockenheim's right-hand
hairpin (32 of 32 laps from four starts with it, 29 of 32 without, at a mean 2.6 points of Austin
safety; docs/results.md, ninth round)."""

PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke", description="a seconds-long end-to-end check of every stage (CI)",
        demo_limit=6,
        bc=BCConfig(epochs=2, lr=1e-3, batch_size=4, val_fraction=0.2, checkpoint_every=1, chunk_steps=80),
        dagger_rounds=1, dagger_bc=BCConfig(epochs=1, lr=1e-3, batch_size=4, val_fraction=0.2, checkpoint_every=1),
        ablation=("mlp",), ablation_epochs=1,
        ppo=PPOConfig(n_envs=2, n_steps=48, iterations=1, n_epochs=1, align_episodes=False, snapshot_every=0),
        ppo_lstm=PPOConfig(n_envs=2, n_steps=48, iterations=1, n_epochs=1, align_episodes=False, variant="lstm",
                           snapshot_every=0),
        eval_limit=2, unseen_limit=1, eval_tracks=("Austin",), unseen_tracks=("Hockenheim",),
        tables=("head_to_head", "unseen_opponent"), baselines={"Pure Pursuit": "pure_pursuit"},
        trajectory_figures=1, gif=False,
    ),
    "quick": Preset(
        name="quick", description="our End2Race at laptop scale: a 2-core CPU in about an hour",
        # the teacher: the paper's lattice expert plus keep_pace (no cut-back while a car is alongside),
        # side_bias (a learnable pass side) and a faster profile (8.5 m/s, braking at 4 m/s²); one
        # noise-injected (DART) repeat of every demonstration
        expert_kwargs=QUICK_TEACHER, demo_noise=ActionNoise(), demo_noise_repeats=1,
        # BC on 80-step windows with a 40-step burn-in, 32 a batch (the samples of 8 whole episodes):
        # 1.9x the samples/s, so 20 epochs take the time 12 whole-episode epochs took; what is
        # validated and saved is a running average of the weights; near the other car a steering
        # error toward it weighs 4x; half the windows away from the other car train as their mirror
        # image, so the right-handers Austin lacks are seen (docs/results.md)
        bc=QUICK_BC,
        # no DAgger round: with the asymmetric loss it cost 3-11 points, and PPO from the BC stage
        # does as well as from the round (docs/results.md, seventh and eighth rounds)
        # the transformer costs ~10x the GRU per epoch on a CPU, and no/linear normalisation change
        # little: paper preset only; the LSTM is what the LSTM PPO run starts from
        ablation=("mlp", "lstm"), ablation_epochs=8,
        # PPO, each choice measured one at a time on the full Austin grid (docs/results.md, the
        # rounds named): the critic at 30x the actor's rate with a value-only warm-up until it
        # explains 30 % of the returns (the unfitted critic); a fixed exploration std, 0.015 rad /
        # 0.2 m/s (at the paper's 0.05 / 0.5 the rollouts crash and PPO learns to slow down); the
        # update on 80-step sequences from the stored states (2.2x the samples/s); a running
        # average of the iterates (decay 0.7: a third of the seed spread, sixth round); the saved
        # policy half way back to the BC start in weight space (WiSE-FT; eighth and thirteenth
        # rounds); the start's failures visited 3x a pass (tenth); exploration noise correlated
        # over 0.25 s (twelfth); an eighth of the worlds on the mirror image of Austin, so PPO
        # also drives the right-hand hairpins Austin lacks, for 40 iterations (over three PPO
        # seeds: mean safety 88.4 -> 90.8 % on Austin and 89.6 -> 91.7 % against the unseen
        # opponent, Hockenheim's hairpin 10 / 3 / 46 wall hits -> 3 / 5 / 0; Austin overtakes
        # 80.2 -> 78.1 %; seventeenth round). The paper's reward: a bonus for taking the lead
        # (`reward_lead`) drives faster but is no safer on Austin over three seeds (fourteenth round)
        ppo=PPOConfig(n_envs=64, n_steps=320, iterations=40, mirror=0.125, n_epochs=4, batch_size=2560, lr=3e-5,
                      action_std=QUICK_PPO_STD, learn_std=False, value_warmup=2, warmup_until_ev=0.3,
                      max_value_warmup=6, critic_lr_scale=30.0, shuffle_scenarios=True, sequence_steps=80,
                      snapshot_every=0, average_decay=0.7, start_weight=0.5, focus=3, noise_tau=0.25),
        ppo_lstm=PPOConfig(n_envs=64, n_steps=320, iterations=4, n_epochs=4, batch_size=2560, lr=3e-5,
                           action_std=QUICK_PPO_STD, learn_std=False, value_warmup=2, critic_lr_scale=30.0,
                           shuffle_scenarios=True, variant="lstm", snapshot_every=0),
        eval_limit=0, unseen_limit=0, trajectory_figures=4, gif=True,
    ),
    "quick_paper": Preset(
        name="quick_paper", description="the paper's method (its expert, BC and PPO) at laptop scale",
        bc=BCConfig(epochs=20, lr=1e-3, lr_final=1e-4, batch_size=8, checkpoint_every=1),
        ablation=("no_norm", "linear_norm", "mlp", "lstm"), ablation_epochs=8,
        # 64 shuffled scenarios per iteration; 2 value-only warm-up iterations (the BC policy's own
        # rollouts); a fixed exploration std: a learned one grew and destabilised such short runs
        ppo=PPOConfig(n_envs=64, n_steps=320, iterations=16, n_epochs=4, batch_size=2560, lr=3e-5,
                      learn_std=False, value_warmup=2, shuffle_scenarios=True, snapshot_every=0),
        ppo_lstm=PPOConfig(n_envs=64, n_steps=320, iterations=4, n_epochs=4, batch_size=2560, lr=3e-5,
                           learn_std=False, value_warmup=2, shuffle_scenarios=True, variant="lstm",
                           snapshot_every=0),
        eval_limit=0, unseen_limit=0, trajectory_figures=4, gif=True,
    ),
    "paper": Preset(
        name="paper", description="the paper's scale (GPU and many cores)",
        bc=BCConfig(epochs=500, lr=1e-4, batch_size=32, checkpoint_every=10),
        ppo=PPOConfig(iterations=500, snapshot_every=50),
        ppo_lstm=PPOConfig(iterations=500, variant="lstm", snapshot_every=50),
    ),
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise TrainingError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name]


# ------------------------------------------------------------------ paths of a run
@dataclass(frozen=True)
class RunPaths:
    """Where each stage of a run folder writes."""

    root: Path

    @property
    def demos(self) -> Path:
        return self.root / "demos"

    def bc(self, variant: str = "gru") -> Path:
        return self.root / "bc" / variant

    def dagger_demos(self, round_: int) -> Path:
        return self.root / "dagger" / f"round_{round_}" / "demos"

    def dagger_bc(self, round_: int) -> Path:
        return self.root / "dagger" / f"round_{round_}" / "bc"

    def ablation(self, variant: str) -> Path:
        return self.root / "ablation" / variant

    def ppo(self, core: str = "gru") -> Path:
        return self.root / "ppo" / core

    def ppo_seed(self, seed: int) -> Path:
        """One GRU PPO run of a preset with several seeds (``Preset.ppo_seeds``)."""
        return self.ppo("gru") / f"seed_{seed}"

    @property
    def report(self) -> Path:
        return self.root / "report"

    @property
    def record(self) -> Path:
        return self.root / "pipeline.json"


def _learned(path: Path) -> tuple[str, dict]:
    return ("learned", {"path": str(path)})


# ------------------------------------------------------------------ stages
def _demo_scenarios(preset: Preset):
    """The scenarios the teacher demonstrates on (and the student drives in DAgger rounds)."""
    from f1tenth_h2h.scenarios import load_scenario_set

    scenarios = load_scenario_set(preset.demo_set)
    return scenarios.subset(preset.demo_limit, seed=0) if preset.demo_limit else scenarios


def stage_demos(preset: Preset, paths: RunPaths, *, workers: int = 2, progress: bool = True) -> dict[str, Any]:
    """Record the lattice expert on the preset's scenario set (resumes finished shards)."""
    from f1tenth_h2h.training.dataset import DemonstrationDataset
    from f1tenth_h2h.training.demonstrations import collect_demonstrations

    scenarios = _demo_scenarios(preset)
    collect_demonstrations(scenarios, paths.demos, expert="lattice", workers=workers,
                           chunk_size=min(40, len(scenarios)), progress=progress,
                           expert_kwargs=dict(preset.expert_kwargs) or None, noise=preset.demo_noise,
                           noise_repeats=preset.demo_noise_repeats)
    return DemonstrationDataset(paths.demos).summary()


def _separate_gru_row(preset: Preset) -> bool:
    return preset.ablation_epochs is not None and preset.ablation_epochs != preset.bc.epochs


def ablation_variants(preset: Preset) -> list[str]:
    """Variants the ablation stage trains (the LSTM too when the LSTM PPO run needs it)."""
    variants = (["gru"] if _separate_gru_row(preset) else []) + [v for v in preset.ablation if v != "gru"]
    if preset.ppo_lstm is not None and "lstm" not in variants:
        variants.append("lstm")
    return variants


def ablation_checkpoint(preset: Preset, paths: RunPaths, variant: str) -> Path:
    """The BC policy of ``variant`` in the ablation table (the main BC run for the GRU when it has
    the same epoch count)."""
    if variant == "gru" and not _separate_gru_row(preset):
        return paths.bc("gru") / "policy.ckpt"
    return paths.ablation(variant) / "policy.ckpt"


def _bc_summary(r) -> dict[str, Any]:
    return {"epochs": r.epochs_done, "best_epoch": r.best_epoch, "best_val_loss": r.best_val_loss,
            "final_train_loss": r.final_train_loss, "seconds": r.seconds}


def stage_bc(preset: Preset, paths: RunPaths, *, progress: bool = True, **_: Any) -> dict[str, Any]:
    """Behaviour cloning of the paper's GRU network."""
    from f1tenth_h2h.training.bc import train_bc

    return _bc_summary(train_bc(paths.demos, paths.bc("gru"), preset.bc, progress=progress))


def final_bc(preset: Preset, paths: RunPaths) -> Path:
    """The BC policy PPO starts from: the last DAgger round's, else the BC stage's."""
    if preset.dagger_rounds:
        return paths.dagger_bc(preset.dagger_rounds) / "policy.ckpt"
    return paths.bc("gru") / "policy.ckpt"


def stage_dagger(preset: Preset, paths: RunPaths, *, workers: int = 2, progress: bool = True,
                 **_: Any) -> dict[str, Any]:
    """DAgger rounds on top of BC: the student drives, the teacher labels and takes over."""
    from f1tenth_h2h.training.bc import train_bc
    from f1tenth_h2h.training.dataset import DemonstrationDataset
    from f1tenth_h2h.training.demonstrations import LearnerDriving, collect_demonstrations

    scenarios = _demo_scenarios(preset)
    policy, data, out = paths.bc("gru") / "policy.ckpt", [paths.demos], {}
    for r in range(1, preset.dagger_rounds + 1):
        if not policy.is_file():
            raise TrainingError(f"DAgger round {r} needs the policy {policy}; run the bc stage first")
        driving = LearnerDriving(str(policy), steer_gap=preset.dagger_steer_gap, speed_gap=preset.dagger_speed_gap,
                                 hold=preset.dagger_hold, blend=preset.dagger_blend)
        collect_demonstrations(scenarios, paths.dagger_demos(r), expert="lattice", workers=workers,
                               chunk_size=min(40, len(scenarios)), progress=progress,
                               expert_kwargs=dict(preset.expert_kwargs) or None, noise=driving, noise_repeats=1,
                               clean=False)
        data.append(paths.dagger_demos(r))
        config = dataclasses.replace(preset.dagger_bc or preset.bc, init_from=str(policy))
        result = train_bc(data, paths.dagger_bc(r), config, progress=progress)
        out[f"round_{r}"] = {"demos": DemonstrationDataset(paths.dagger_demos(r)).summary(), **_bc_summary(result)}
        policy = result.policy_path
    return out


def stage_ablation(preset: Preset, paths: RunPaths, *, progress: bool = True, **_: Any) -> dict[str, Any]:
    """Behaviour cloning of each ablation variant (and of the LSTM the LSTM PPO run needs)."""
    from f1tenth_h2h.training.bc import train_bc

    out = {}
    for v in ablation_variants(preset):
        config = dataclasses.replace(preset.bc, variant=v, epochs=preset.ablation_epochs or preset.bc.epochs)
        out[v] = _bc_summary(train_bc(paths.demos, paths.ablation(v), config, progress=progress))
    return out


def stage_ppo(preset: Preset, paths: RunPaths, *, progress: bool = True, **_: Any) -> dict[str, Any]:
    """RecurrentPPO fine-tuning from the GRU BC policy (one run per seed, averaged) and the LSTM one."""
    from f1tenth_h2h.policies.checkpoint import save_soup
    from f1tenth_h2h.training.ppo import finetune_ppo

    network = dict(preset.bc.network)  # the head options the BC networks were trained with
    gru = dataclasses.replace(preset.ppo, variant="gru", network=network)
    runs = {"gru": (gru, final_bc(preset, paths), paths.ppo("gru"))}
    seeds = gru_ppo_seeds(preset)
    if preset.ppo_seeds > 1:
        runs = {f"gru seed {s}": (dataclasses.replace(gru, seed=s), final_bc(preset, paths), paths.ppo_seed(s))
                for s in seeds}
    if preset.ppo_lstm is not None:
        runs["lstm"] = (dataclasses.replace(preset.ppo_lstm, variant="lstm", network=network),
                        ablation_checkpoint(preset, paths, "lstm"), paths.ppo("lstm"))
    out = {}
    for name, (config, start, folder) in runs.items():
        if not start.is_file():
            raise TrainingError(f"PPO ({name}) starts from {start}, which does not exist; run the "
                                f"{'ablation' if name == 'lstm' else 'bc'} stage first")
        r = finetune_ppo(start, folder, config, progress=progress)
        out[name] = {"iterations": r.iterations, "timesteps": r.timesteps, "last": r.last}
    if preset.ppo_seeds > 1:  # the final GRU policy: the mean of the seeds' (rewritten, it is cheap)
        members = [paths.ppo_seed(s) / "policy.ckpt" for s in seeds]
        save_soup(paths.ppo("gru") / "policy.ckpt", members, info={"seeds": seeds})
        out["gru"] = {"soup_of": [str(m) for m in members]}
    return out


def gru_ppo_seeds(preset: Preset) -> list[int]:
    """The seeds of the GRU PPO runs: ``ppo.seed`` and the ``ppo_seeds - 1`` after it."""
    return list(range(preset.ppo.seed, preset.ppo.seed + preset.ppo_seeds))


def ppo_curves(preset: Preset, paths: RunPaths) -> dict[str, Path]:
    """The PPO training curves of a run: per GRU seed when it has several, and the LSTM's."""
    gru = ({f"PPO gru seed {s}": paths.ppo_seed(s) / "curve.csv"
            for s in gru_ppo_seeds(preset)}
           if preset.ppo_seeds > 1 else {"PPO gru": paths.ppo("gru") / "curve.csv"})
    return {k: v for k, v in {**gru, "PPO lstm": paths.ppo("lstm") / "curve.csv"}.items() if v.is_file()}


COMPARE_LABELS = ("BC (paper method)", "PPO (paper method)")
"""Table labels of the compared run's policies (``--compare``)."""


def evaluation_agents(preset: Preset, paths: RunPaths, compare: RunPaths | None = None) -> dict[str, Any]:
    """Table label -> agent spec for the comparison tables: Expert (and our Teacher), BC, PPO
    (GRU, LSTM), the paper method's BC and PPO of the ``compare`` run folder if given, baselines."""
    agents: dict[str, Any] = {"Expert": "lattice"}
    if preset.expert_kwargs:
        agents["Teacher"] = ("lattice", dict(preset.expert_kwargs))
    agents["BC"] = _learned(paths.bc("gru") / "policy.ckpt")
    if preset.dagger_rounds:
        agents["BC + DAgger"] = _learned(final_bc(preset, paths))
    agents["PPO"] = _learned(paths.ppo("gru") / "policy.ckpt")
    if preset.ppo_lstm is not None:
        agents["PPO (LSTM)"] = _learned(paths.ppo("lstm") / "policy.ckpt")
    if compare is not None:
        found = {label: path for label, path in ((COMPARE_LABELS[0], compare.bc("gru") / "policy.ckpt"),
                                                 (COMPARE_LABELS[1], compare.ppo("gru") / "policy.ckpt"))
                 if path.is_file()}
        if not found:
            raise TrainingError(f"--compare {compare.root}: it holds no bc/gru/policy.ckpt or ppo/gru/policy.ckpt; "
                                "run `python recipes/end2race.py --preset quick_paper --stages demos bc ppo` first")
        agents |= {label: _learned(path) for label, path in found.items()}
    agents.update(preset.baselines)
    missing = [p for p in (paths.bc("gru") / "policy.ckpt", paths.ppo("gru") / "policy.ckpt") if not p.is_file()]
    if missing:
        raise TrainingError(f"the evaluate stage needs {', '.join(map(str, missing))}; run the bc and ppo stages first")
    return agents


def stage_evaluate(preset: Preset, paths: RunPaths, *, workers: int = 2, progress: bool = True,
                   backend: str | None = None, started: float | None = None,
                   compare: str | Path | None = None) -> dict[str, Any]:
    """The paper's tables and figures for the trained policies, into ``report/``.

    ``compare``: another run folder (e.g. of the ``quick_paper`` preset) whose BC and PPO
    policies join the tables as the paper method's rows, on the same simulator.
    """
    from f1tenth_h2h.evaluation import report
    from f1tenth_h2h.evaluation.tables import track_scenarios

    out = paths.report
    common = dict(workers=workers, progress=progress, backend=backend)
    agents = evaluation_agents(preset, paths, RunPaths(Path(compare)) if compare else None)
    tables = report.comparison_tables(agents, out, tracks=preset.eval_tracks, unseen_tracks=preset.unseen_tracks,
                                      tables=preset.tables, limit=preset.eval_limit,
                                      unseen_limit=preset.unseen_limit, **common)
    variants = [v for v in ["gru", *preset.ablation] if ablation_checkpoint(preset, paths, v).is_file()]
    ablation_track = preset.eval_tracks[0]
    tables["ablation"] = report.ablation_table(
        {ABLATION_LABELS.get(v, v): _learned(ablation_checkpoint(preset, paths, v)) for v in variants}, out,
        track=ablation_track, limit=preset.eval_limit, paper_keys={ABLATION_LABELS.get(v, v): v for v in variants},
        **common)
    figures: dict[str, Any] = {"Training curves (paper Fig. 5)": report.plot_training_curves(
        {"BC gru": paths.bc("gru") / "curve.csv",
         **{f"BC {v} (ablation)": paths.ablation(v) / "curve.csv" for v in ablation_variants(preset)}},
        ppo_curves(preset, paths),
        out / "training_curves.png")}
    grid, _ = track_scenarios(ablation_track, "grid")
    hardest = [sc for sc in grid if sc.r_opp == "center" and abs(sc.alpha_opp - 0.8) < 1e-9]
    for i, fig in enumerate(report.trajectory_figures(agents["PPO"], hardest[: preset.trajectory_figures],
                                                      out / "trajectories")):
        figures[f"PPO trajectory {i + 1} (paper Fig. 3 style)"] = fig
    if preset.gif:
        others = [sc for sc in grid if sc not in hardest]  # the hardest pairing first, then a spread of the rest
        candidates = hardest[:40] + others[:: max(1, len(others) // 80)]
        figures["One PPO overtake (GIF)"] = report.overtake_gif(agents["PPO"], candidates, out / "overtake.gif",
                                                                max_tries=len(candidates))
    from f1tenth_h2h.evaluation.breakdown import write_breakdown_report

    if (out / "records").is_dir():
        figures["Failure breakdown (opponent line × speed scale, collision phase)"] = write_breakdown_report(
            out / "records", out / "breakdown.md")
    wall = time.time() - started if started else None
    notes = (f"Preset `{preset.name}`: {preset.description}. Head-to-head grids: "
             f"{preset.eval_limit or 720} scenarios per track; unseen opponent: {preset.unseen_limit or 240} per "
             "track (seeded subsets, seed 0). Training on Austin only; the other tracks are novel.")
    path = report.write_report(out, tables, figures=figures, notes=notes, wall_s=wall)
    return {"results": str(path), "tables": {k: str(t.paths["md"]) for k, t in tables.items()}}


STAGE_FUNCTIONS: dict[str, Callable[..., dict[str, Any]]] = {
    "demos": stage_demos, "bc": stage_bc, "dagger": stage_dagger, "ablation": stage_ablation, "ppo": stage_ppo,
    "evaluate": stage_evaluate,
}


def required_tracks(preset: Preset, stages: Sequence[str] = STAGES) -> list[str]:
    """The tracks ``stages`` of ``preset`` drive on, in first-use order (checked before any stage starts)."""
    from f1tenth_h2h.scenarios import load_scenario_set

    names: list[str] = []
    if "demos" in stages:
        names += load_scenario_set(preset.demo_set).tracks
    if "ppo" in stages:
        names += [preset.ppo.track] + ([preset.ppo_lstm.track] if preset.ppo_lstm is not None else [])
    if "evaluate" in stages:
        names += [*preset.eval_tracks, *preset.unseen_tracks]
    return list(dict.fromkeys(names))


def run_pipeline(preset: Preset | str, out_dir: str | Path, *, stages: Sequence[str] = STAGES,
                 workers: int = 2, device: str = "auto", backend: str | None = None,
                 progress: bool = True, compare: str | Path | None = None) -> dict[str, Any]:
    """Run ``stages`` (in pipeline order) of ``preset`` in ``out_dir``; returns the run record.

    Each stage resumes what an earlier, interrupted run left; ``pipeline.json`` records the
    preset, versions and each stage's wall time and summary.
    """
    import f1tenth_h2h

    preset = get_preset(preset) if isinstance(preset, str) else preset
    preset = preset.with_device(device)
    unknown = [s for s in stages if s not in STAGES]
    if unknown:
        raise TrainingError(f"unknown stage(s) {unknown}; stages are {', '.join(STAGES)}")
    from f1tenth_h2h.track.lookup import require_tracks

    paths = RunPaths(Path(out_dir))
    record = json.loads(paths.record.read_text()) if paths.record.is_file() else {}
    if record.get("preset", {}).get("name", preset.name) != preset.name:  # before any download
        raise TrainingError(f"{paths.root} holds a run of preset {record['preset']['name']!r}, not {preset.name!r}; "
                            "use another --out folder")
    require_tracks(required_tracks(preset, stages))  # fail here, in one paragraph, not inside a stage
    paths.root.mkdir(parents=True, exist_ok=True)
    record.update(preset=preset.to_dict(), package=f1tenth_h2h.__version__, python=platform.python_version())
    record.setdefault("stages", {})
    started = time.time()
    for stage in [s for s in STAGES if s in stages]:
        t0 = time.time()
        kwargs: dict[str, Any] = dict(workers=workers, progress=progress)
        if stage == "evaluate":
            kwargs.update(backend=backend, started=started, compare=compare)
        summary = STAGE_FUNCTIONS[stage](preset, paths, **kwargs)
        record["stages"][stage] = {"seconds": round(time.time() - t0, 1), "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
                                   "summary": summary}
        write_json(paths.record, record)
        if progress:
            print(f"[end2race] stage {stage} done in {time.time() - t0:.0f} s", flush=True)
    return record
