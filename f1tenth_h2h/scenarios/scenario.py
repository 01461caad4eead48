"""One head-to-head start: where both cars begin, how the opponent drives, how long it lasts."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from f1tenth_h2h.errors import ScenarioError
from f1tenth_h2h.scenarios.schema import FIELD_CHECKS, check_field, suggest


@dataclass(frozen=True)
class Scenario:
    """A head-to-head scenario (SPEC §3), immutable and JSON-serialisable.

    Starting state: the ego starts on its reference line ``ego_line`` at centerline arc
    length ``s0``; the opponent starts ``delta_s0`` further along the centerline (wrapped
    modulo the lap length; negative puts it behind) on reference line ``r_opp``. Each car
    sits on its line, heading along it, at rest unless ``ego_speed0`` / ``opp_speed0``
    say otherwise. `initial_frenet` gives those two ``(s, line)`` pairs; the env turns
    them into poses.

    The opponent is the agent ``opponent`` (a built-in name such as ``"pure_pursuit"``,
    ``"follow_the_gap"``, ``"lattice"``, or a plugin ``"package.module:Class"``). Its
    speed command is scaled by ``alpha_opp``: a line follower drives its line's speed
    profile times ``alpha_opp``; a reactive agent scales its own speed. When
    ``opponent_speed_cap`` is set the scaled speed is clipped to it (m/s).

    Attributes:
        track: track name, e.g. ``"Austin"`` or ``"procedural:7"``.
        s0: ego start, centerline arc length in metres, ``>= 0``.
        delta_s0: opponent start gap along the centerline in metres (positive = ahead).
        r_opp: opponent reference line, ``"left"``, ``"center"`` or ``"right"``.
        alpha_opp: opponent speed scale in ``(0, 2]``.
        duration: episode length in seconds (the paper grid uses 8 s).
        seed: per-scenario seed for anything random in the episode (noise, randomisation).
        opponent: opponent agent spec.
        opponent_speed_cap: optional cap on the opponent's speed command (m/s).
        ego_line: ego reference line (where it starts).
        ego_speed0, opp_speed0: initial speeds along the heading (m/s).
        scenario_id: stable identifier, e.g. ``"Austin/grid/0123"``; unique within a set.
    """

    track: str
    s0: float
    delta_s0: float
    r_opp: str
    alpha_opp: float
    duration: float = 8.0
    seed: int = 0
    opponent: str = "pure_pursuit"
    opponent_speed_cap: float | None = None
    ego_line: str = "center"
    ego_speed0: float = 0.0
    opp_speed0: float = 0.0
    scenario_id: str = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, check_field(f.name, getattr(self, f.name)))

    def to_dict(self, full: bool = True) -> dict[str, Any]:
        """Plain dict of the fields; with ``full=False`` optional fields at their default are left out."""
        d = {"scenario_id": self.scenario_id, **dataclasses.asdict(self)}  # id first: files read better
        if full:
            return d
        keep = {"scenario_id", "track", "s0", "delta_s0", "r_opp", "alpha_opp", "duration", "seed"}
        return {k: v for k, v in d.items() if k in keep or v != _DEFAULTS.get(k)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Scenario":
        """Inverse of `to_dict`; unknown keys raise `ScenarioError` naming the key."""
        for key in d:
            if key not in FIELD_CHECKS:
                raise ScenarioError(f"{key}: unknown scenario field{suggest(str(key), FIELD_CHECKS)}")
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in d and f.name not in _DEFAULTS]
        if missing:
            raise ScenarioError(f"{missing[0]}: missing required field")
        return cls(**d)

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


_DEFAULTS: dict[str, Any] = {
    f.name: f.default for f in dataclasses.fields(Scenario) if f.default is not dataclasses.MISSING
}


LAP_RTOL = 1e-3
"""Relative tolerance on lap lengths: a set laid out on a lap this close to the track's
fits it (`ScenarioSet.check_track_lengths`), and ``s0`` may pass ``L`` by this much."""


def initial_frenet(scenario: Scenario, track_length: float) -> tuple[tuple[float, str], tuple[float, str]]:
    """``((s_ego, ego_line), (s_opp, r_opp))`` with both arc lengths wrapped into ``[0, L)``.

    Raises `ScenarioError` when ``|delta_s0| >= L/2`` (progress is wrapped into
    ``(-L/2, L/2]``, so such a gap would not say which car is ahead) and when ``s0``
    is beyond the lap (``s0 > L``, up to `LAP_RTOL`: a set made for a longer lap, or a
    typo, would otherwise wrap silently).
    """
    length = float(track_length)
    if not length > 0:
        raise ScenarioError(f"track_length: expected a positive number (metres), got {track_length!r}")
    name = scenario.scenario_id or f"scenario on {scenario.track}"
    if abs(scenario.delta_s0) >= length / 2:
        raise ScenarioError(
            f"{name}: delta_s0: expected |delta_s0| < half the lap ({length / 2:g} m on {scenario.track}), "
            f"got {scenario.delta_s0:g}"
        )
    if scenario.s0 > length * (1 + LAP_RTOL):
        raise ScenarioError(
            f"{name}: s0: expected an arc length within the lap, [0, {length:g}] m on {scenario.track}, "
            f"got {scenario.s0:g}"
        )
    s_ego = _wrap(scenario.s0, length)
    s_opp = _wrap(scenario.s0 + scenario.delta_s0, length)
    return (s_ego, scenario.ego_line), (s_opp, scenario.r_opp)


def _wrap(s: float, length: float) -> float:
    """``s mod length`` in ``[0, length)`` (a tiny negative ``s`` would round to ``length``)."""
    w = s % length
    return 0.0 if w >= length else w
