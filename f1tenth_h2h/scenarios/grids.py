"""Grids of scenarios: a generic cartesian product and the two grids of the End2Race paper."""
from __future__ import annotations

import itertools
from typing import Any, Sequence

import numpy as np

from f1tenth_h2h.errors import ScenarioError
from f1tenth_h2h.limits import PAPER_V_MAX
from f1tenth_h2h.scenarios.schema import FIELD_CHECKS, LINES, suggest
from f1tenth_h2h.scenarios.scenario import Scenario
from f1tenth_h2h.scenarios.scenario_set import ScenarioSet

S0_DECIMALS = 6
"""Start positions are rounded to the micrometre so JSON files stay short and exact."""


def grid(*, id_prefix: str = "", seed_by_index: bool = False, **axes: Any) -> list[Scenario]:
    """Every combination of the given `Scenario` field values (cartesian product).

    A list, tuple, range or 1-D array is an axis; anything else (strings included) is a
    fixed value. The first keyword varies slowest. With ``id_prefix`` scenario ``i`` gets
    id ``f"{id_prefix}/{i:04d}"``; with ``seed_by_index`` (and no ``seed`` axis) its seed is ``i``.

    >>> [s.alpha_opp for s in grid(track="Austin", s0=0.0, delta_s0=3.0, r_opp="left", alpha_opp=[0.4, 0.8])]
    [0.4, 0.8]
    """
    for name in axes:
        if name not in FIELD_CHECKS:
            raise ScenarioError(f"grid: unknown scenario field {name!r}{suggest(name, FIELD_CHECKS)}")
    names = list(axes)
    values = [_as_axis(name, axes[name]) for name in names]
    combos = list(itertools.product(*values))
    width = max(4, len(str(len(combos) - 1)))
    out = []
    for i, combo in enumerate(combos):
        kw = dict(zip(names, combo))
        if id_prefix:
            kw["scenario_id"] = f"{id_prefix}/{i:0{width}d}"
        if seed_by_index and "seed" not in kw:
            kw["seed"] = i
        out.append(Scenario(**kw))
    return out


def _as_axis(name: str, value: Any) -> list[Any]:
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ScenarioError(f"grid: {name}: expected a 1-D array of values, got shape {value.shape}")
        value = value.tolist()
    if isinstance(value, (list, tuple, range)):
        if len(value) == 0:
            raise ScenarioError(f"grid: {name}: empty axis (give at least one value)")
        return [v.item() if isinstance(v, np.generic) else v for v in value]
    return [value.item() if isinstance(value, np.generic) else value]


def start_positions(track_length: float, n_starts: int) -> list[float]:
    """``n_starts`` arc lengths equally spaced over ``[0, L)``: ``s_i = i·L/n`` (rounded to 1 µm)."""
    if isinstance(n_starts, bool) or not isinstance(n_starts, int) or n_starts < 1:
        raise ScenarioError(f"n_starts: expected a positive integer, got {n_starts!r}")
    if not float(track_length) > 0:
        raise ScenarioError(f"track_length: expected a positive number (metres), got {track_length!r}")
    length = float(track_length)
    return [float(min(round(i * length / n_starts, S0_DECIMALS), np.nextafter(length, 0))) for i in range(n_starts)]


def paper_grid(
    track_name: str,
    track_length: float,
    n_starts: int = 80,
    delta_s0: float = 3.0,
    lines: Sequence[str] = LINES,
    alphas: Sequence[float] = (0.4, 0.6, 0.8),
    duration: float = 8.0,
) -> list[Scenario]:
    """The End2Race head-to-head grid: 80 starts × 3 opponent lines × 3 speed scales = 720.

    Pure Pursuit opponent ``delta_s0`` = 3 m ahead, 8 s each (paper §III-B). Order: start
    (slowest), then line, then α; ids ``"{track}/grid/0000"``…; seed = index.
    """
    return grid(
        id_prefix=f"{track_name}/grid",
        seed_by_index=True,
        track=track_name,
        s0=start_positions(track_length, n_starts),
        delta_s0=delta_s0,
        r_opp=list(lines),
        alpha_opp=list(alphas),
        duration=duration,
        opponent="pure_pursuit",
    )


def unseen_opponent_grid(
    track_name: str,
    track_length: float,
    n_starts: int = 80,
    delta_s0: float = 10.0,
    alphas: Sequence[float] = (0.5, 0.7, 0.9),
    duration: float = 12.0,
    speed_cap: float = PAPER_V_MAX,
    opponent: str = "follow_the_gap",
    r_opp: str = "center",
) -> list[Scenario]:
    """The unseen-opponent grid: Follow-the-Gap, 80 starts × α ∈ {0.5, 0.7, 0.9} = 240.

    Paper §IV-E gives the opponent, α, the 7.5 m/s cap, the 10 m gap and 12 s, but not the
    starts. We keep the 80 equally spaced starts; the line axis is dropped because
    Follow-the-Gap steers at the widest gap and follows no line, so three lines would only
    triplicate near-identical runs. ``r_opp="center"`` is where it starts.
    """
    return grid(
        id_prefix=f"{track_name}/ftg",
        seed_by_index=True,
        track=track_name,
        s0=start_positions(track_length, n_starts),
        delta_s0=delta_s0,
        r_opp=r_opp,
        alpha_opp=list(alphas),
        duration=duration,
        opponent=opponent,
        opponent_speed_cap=speed_cap,
    )


# --- the shipped sets ----------------------------------------------------------------------
SET_KINDS = ("grid", "ftg")
"""``grid``: `paper_grid` (720 per track); ``ftg``: `unseen_opponent_grid` (240 per track)."""

PROCEDURAL_STARTS = 4
"""Starts per procedural track in `procedural_set`: 4 × 3 lines × 3 α = 36 scenarios each."""


def set_name(track_name: str, kind: str, version: int = 1) -> str:
    """File-safe set name, e.g. ``("MoscowRaceway", "ftg") -> "moscowraceway_ftg_v1"`` (``"/maps/Spa"`` -> ``"spa_..."``)."""
    base = track_name.replace("\\", "/").rstrip("/").rsplit("/", 1)[-1]  # a track-folder path: its folder name
    slug = "".join(c if c.isalnum() else "_" for c in base.lower()).strip("_")
    return f"{slug}_{kind}_v{version}"


def standard_set(kind: str, track_name: str, track_length: float, version: int = 1, created_with: str = "") -> ScenarioSet:
    """The ``grid`` or ``ftg`` set of one track as a `ScenarioSet` named by `set_name`."""
    if kind == "grid":
        scenarios = paper_grid(track_name, track_length)
        desc = (
            f"End2Race head-to-head grid on {track_name}: 80 equally spaced starts x opponent line "
            "{left, center, right} x alpha_opp {0.4, 0.6, 0.8}, Pure Pursuit opponent 3 m ahead, 8 s."
        )
    elif kind == "ftg":
        scenarios = unseen_opponent_grid(track_name, track_length)
        desc = (
            f"End2Race unseen-opponent grid on {track_name}: 80 equally spaced starts x alpha_opp "
            "{0.5, 0.7, 0.9}, Follow-the-Gap opponent capped at 7.5 m/s, 10 m ahead, 12 s."
        )
    else:
        raise ScenarioError(f"kind: expected one of {', '.join(SET_KINDS)}, got {kind!r}")
    return ScenarioSet(
        name=set_name(track_name, kind, version),
        version=version,
        scenarios=tuple(scenarios),
        description=desc,
        created_with=created_with,
        track_lengths={track_name: float(track_length)},
    )


def procedural_set(
    track_lengths: dict[str, float], n_starts: int = PROCEDURAL_STARTS, version: int = 1, created_with: str = ""
) -> ScenarioSet:
    """The paper grid, with ``n_starts`` starts, on each given (procedural) track, in one set."""
    scenarios = [sc for track, length in track_lengths.items() for sc in paper_grid(track, length, n_starts=n_starts)]
    tracks = list(track_lengths)
    return ScenarioSet(
        name=f"procedural_grid_v{version}",
        version=version,
        scenarios=tuple(scenarios),
        description=(
            f"Paper grid with {n_starts} starts x 3 lines x 3 alpha_opp on {len(tracks)} procedural tracks "
            f"({tracks[0]} .. {tracks[-1]}): Pure Pursuit opponent 3 m ahead, 8 s."
        ),
        created_with=created_with,
        track_lengths={t: float(v) for t, v in track_lengths.items()},
    )
