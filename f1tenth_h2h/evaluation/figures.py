"""The report's figures: training curves (paper Fig. 5), trajectories (Fig. 3) and an overtake GIF."""
from __future__ import annotations

import csv
import math
import os
import warnings
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from f1tenth_h2h.agents.spec import AgentSpec, slugify
from f1tenth_h2h.atomic import atomic_write


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def read_curve_columns(path: str | os.PathLike) -> dict[str, np.ndarray] | None:
    """A training-curve CSV as column -> float array (blank cells NaN); None, with a warning,
    when the file is missing or has no rows."""
    path = Path(path)
    if not path.is_file():
        warnings.warn(f"training curve {path} does not exist; skipping it", stacklevel=2)
        return None
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        warnings.warn(f"training curve {path} has no rows; skipping it", stacklevel=2)
        return None

    def num(v: str | None) -> float:
        try:
            return float(v) if v not in (None, "") else math.nan
        except ValueError:
            return math.nan

    return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}


def _need_columns(curve: dict, columns: Iterable[str], name: str, path) -> bool:
    missing = [c for c in columns if c not in curve]
    if missing:
        warnings.warn(f"training curve {name!r} ({path}) lacks columns {missing}; skipping it", stacklevel=3)
    return not missing


def plot_training_curves(bc_curves: Mapping[str, str | os.PathLike], ppo_curves: Mapping[str, str | os.PathLike],
                         out: str | os.PathLike) -> Path | None:
    """Paper Fig. 5: (a) BC train / validation loss per epoch (log scale), (b) PPO safety and
    overtake rates per iteration. Curves whose file is missing are skipped with a warning,
    and a panel with no curve is left out; returns the PNG's path, or None (with a warning)
    when there was no curve at all."""
    plt = _pyplot()
    bc = {n: c for n, p in bc_curves.items() if (c := read_curve_columns(p)) is not None
          and _need_columns(c, ("epoch", "train_loss"), n, p)}
    ppo = {n: c for n, p in ppo_curves.items() if (c := read_curve_columns(p)) is not None
           and _need_columns(c, ("iteration", "safety_pct", "overtake_pct"), n, p)}
    if not bc and not ppo:
        warnings.warn("plot_training_curves: no training curve could be read; no figure written", stacklevel=2)
        return None
    fig = training_curves_figure(bc, ppo)
    path = _save_figure(fig, out)
    plt.close(fig)
    return path


def training_curves_figure(bc: Mapping[str, Mapping[str, np.ndarray]], ppo: Mapping[str, Mapping[str, np.ndarray]]):
    """The Fig. 5 panels for the curves given (`read_curve_columns` dicts): one panel per family
    that has a curve. Short series get markers, so a one-point curve is a visible dot."""
    plt = _pyplot()
    panels = [name for name, curves in (("bc", bc), ("ppo", ppo)) if curves]
    if not panels:
        raise ValueError("training_curves_figure: no BC and no PPO curve to draw")
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    ax = dict(zip(panels, axes[0]))
    if bc:
        for i, (name, c) in enumerate(bc.items()):
            color = f"C{i}"
            ax["bc"].plot(c["epoch"], c["train_loss"], color=color, label=f"{name} train", **_markers(c["epoch"]))
            if "val_loss" in c and np.isfinite(c["val_loss"]).any():
                ax["bc"].plot(c["epoch"], c["val_loss"], color=color, ls="--", label=f"{name} val",
                              **_markers(c["epoch"], "s"))
        ax["bc"].set_yscale("log")
        ax["bc"].set(xlabel="epoch", ylabel="loss (steer MSE + 0.05 speed MSE)", title="(a) behavioural cloning")
    if ppo:
        for i, (name, c) in enumerate(ppo.items()):
            prefix = f"{name} " if len(ppo) > 1 else ""
            ax["ppo"].plot(c["iteration"], c["safety_pct"], color=f"C{2 * i}", label=f"{prefix}safety",
                           **_markers(c["iteration"]))
            ax["ppo"].plot(c["iteration"], c["overtake_pct"], color=f"C{2 * i + 1}", label=f"{prefix}overtake",
                           **_markers(c["iteration"], "s"))
        ax["ppo"].set(xlabel="iteration", ylabel="%", title=f"({'ab'[len(panels) - 1]}) PPO fine-tuning",
                      ylim=(0, 100))
    for a in ax.values():
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _markers(x: np.ndarray, marker: str = "o") -> dict[str, Any]:
    """Marker style for a series: markers on short ones (up to 40 points), none on long ones."""
    return {"marker": marker, "ms": 4} if np.isfinite(np.asarray(x, dtype=float)).sum() <= 40 else {}


def _save_figure(fig, out: str | os.PathLike) -> Path:
    import io

    buf = io.BytesIO()
    out = Path(out)
    fig.savefig(buf, format=out.suffix.lstrip(".") or "png", dpi=150, bbox_inches="tight")
    return atomic_write(out, lambda f: f.write(buf.getvalue()))


def _scenario_title(sc, outcome: str) -> str:
    return f"{sc.scenario_id}: r_opp={sc.r_opp}, alpha_opp={sc.alpha_opp:g} -> {outcome}"


def trajectory_figures(agent: Any, scenarios: Iterable, out_dir: str | os.PathLike, *,
                       sim_config=None) -> list[Path]:
    """Paper Fig. 3: one PNG per scenario with the ego (blue) and opponent (red) paths,
    ``<out_dir>/trajectory_<scenario id>.png``, titled with the outcome."""
    from f1tenth_h2h.evaluation.episode import run_episode, trajectory_figure

    plt = _pyplot()
    spec = AgentSpec.coerce(agent)
    paths = []
    for sc in scenarios:
        ep = run_episode(spec, sc, sim_config=sim_config)
        fig = trajectory_figure(ep["track"], ep["ego"], ep["opponent"],
                                title=_scenario_title(sc, ep["outcome"].get("outcome", "?")))
        paths.append(_save_figure(fig, Path(out_dir) / f"trajectory_{slugify(sc.scenario_id)}.png"))
        plt.close(fig)
    return paths


def overtake_gif(agent: Any, scenarios: Sequence, out: str | os.PathLike, *, max_tries: int = 80, fps: int = 20,
                 frame_every: int = 2, sim_config=None, render_options: dict | None = None) -> Path | None:
    """Animate the first of ``scenarios`` (at most ``max_tries`` tried) in which the agent
    overtakes, as a GIF at ``out``: by default through the chase camera (a 15 m window
    around the ego, the HUD with time, speeds, gap and outcome, the whole map as an inset;
    ``render_options`` go to the `Renderer`). The tries run batched (`evaluate`); only the
    chosen one is rendered. Returns None, with a warning, when none of them is an overtake."""
    from f1tenth_h2h.envs.rendering import save_animation
    from f1tenth_h2h.evaluation.episode import run_episode
    from f1tenth_h2h.evaluation.head_to_head import evaluate

    spec = AgentSpec.coerce(agent)
    tried = list(scenarios)[:max_tries]
    if not tried:
        raise ValueError("overtake_gif: no scenarios given")
    records = evaluate(spec, tried, workers=1, progress=False, sim_config=sim_config).records
    hit = next((i for i, r in enumerate(records) if r["outcome"] == "overtake"), None)
    if hit is None:
        outcomes = {o: sum(r["outcome"] == o for r in records) for o in {r["outcome"] for r in records}}
        warnings.warn(f"overtake_gif: {spec.agent} overtakes in none of the {len(tried)} scenarios tried "
                      f"({outcomes}); no GIF written", stacklevel=2)
        return None
    sc = tried[hit]
    ep = run_episode(spec, sc, render=True, frame_every=frame_every, sim_config=sim_config,
                     render_options=render_options)
    if ep["outcome"].get("outcome") != "overtake":
        warnings.warn(f"overtake_gif: {sc.scenario_id} was an overtake in the batched run but "
                      f"{ep['outcome'].get('outcome')!r} when rendered; saving it anyway", stacklevel=2)
    return save_animation(ep["frames"], out, fps=fps)
