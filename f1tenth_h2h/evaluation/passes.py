"""The geometry of a pass: how much lateral room the ego leaves, and who closes it.

The collision breakdown (`f1tenth_h2h.evaluation.breakdown`) says *where* a pass fails
(most learned-policy collisions are "alongside"); this says *how*: measured in the
track's Frenet frame (arc length ``s`` and offset ``d`` on the centre line), the lateral
separation of the two cars when they come level and its minimum while they are, and in
a collision which car was moving sideways toward the other in its last quarter second.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from f1tenth_h2h.envs.outcomes import CAR_LENGTH

CLOSING_WINDOW = 0.25
"""Seconds before the end of an episode over which the closing speeds are measured."""


def pass_geometry(track, ego: np.ndarray, opponent: np.ndarray, dt: float, collided: bool = False) -> dict[str, Any]:
    """Lateral room of one episode's pass, from the two cars' ``(T, >=2)`` ``x, y`` trajectories.

    The cars are *level* while their centres are less than a car length apart along the
    track. Returns ``level`` (whether they ever were); ``entry_separation`` and
    ``min_separation`` (m, |d_ego − d_opp| when they first came level and its minimum while
    level; NaN if never); with ``collided`` and the cars level at the end, ``ego_closing``
    and ``opponent_closing`` (m/s, each car's mean lateral speed toward the other over the
    last `CLOSING_WINDOW` seconds; positive = toward) and ``gap`` (m along the track at
    the end, positive = the ego ahead), else NaN.
    """
    ego, opponent = np.asarray(ego, dtype=float), np.asarray(opponent, dtype=float)
    if ego.ndim != 2 or ego.shape[1] < 2 or ego.shape[:1] != opponent.shape[:1] or opponent.shape[1] < 2:
        raise ValueError(f"ego and opponent must be (T, >=2) trajectories of one length, got {ego.shape} and "
                         f"{opponent.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    curve = track.centerline
    s_ego, d_ego = curve.project(ego[:, :2])
    s_opp, d_opp = curve.project(opponent[:, :2])
    gap = curve.progress(s_opp, s_ego)  # positive: the ego ahead
    level = np.abs(gap) < CAR_LENGTH
    sep = np.abs(d_ego - d_opp)
    out: dict[str, Any] = {"level": bool(level.any()), "entry_separation": float("nan"),
                           "min_separation": float("nan"), "ego_closing": float("nan"),
                           "opponent_closing": float("nan"), "gap": float("nan")}
    if level.any():
        out["entry_separation"] = float(sep[np.argmax(level)])
        out["min_separation"] = float(sep[level].min())
    k = int(round(CLOSING_WINDOW / dt))
    if collided and level[-1] and len(ego) > k:
        toward = np.sign(d_opp[-1] - d_ego[-1])  # the ego moving this way closes the gap
        out["ego_closing"] = float(toward * (d_ego[-1] - d_ego[-1 - k]) / (k * dt))
        out["opponent_closing"] = float(-toward * (d_opp[-1] - d_opp[-1 - k]) / (k * dt))
        out["gap"] = float(gap[-1])
    return out


def summarise_passes(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Means over episodes of `pass_geometry` rows (each with ``outcome``): what a table shows."""
    def mean(key: str, pick=lambda r: True) -> float:
        vals = [r[key] for r in rows if pick(r) and np.isfinite(r[key])]
        return float(np.mean(vals)) if vals else float("nan")

    sideswipes = [r for r in rows if r["outcome"] == "collision" and np.isfinite(r["ego_closing"])]
    return {"episodes": len(rows), "level": sum(r["level"] for r in rows), "alongside_collisions": len(sideswipes),
            "entry_separation": mean("entry_separation"), "min_separation": mean("min_separation"),
            "ego_closing": mean("ego_closing"), "opponent_closing": mean("opponent_closing"),
            "ego_ahead": sum(r["gap"] > 0 for r in sideswipes)}
