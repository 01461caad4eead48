"""Where an env's next scenario comes from: a fixed list (cycled) or random draws.

Also where an env's ``track`` and ``scenarios`` arguments are made sense of together
(`resolve_track_and_scenarios`), so the ParallelEnv, the gymnasium env and the VecEnv
accept the same things: a scenario-set name or file, a list, one scenario, or nothing.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from f1tenth_h2h.errors import ScenarioError
from f1tenth_h2h.scenarios import Scenario, load_scenario_set
from f1tenth_h2h.scenarios.sampler import ScenarioSampler
from f1tenth_h2h.scenarios.scenario_set import check_scenarios
from f1tenth_h2h.track.lookup import names_track, resolve_track

DEFAULT_TRACK = "procedural:0"
"""The track of an env given neither ``track`` nor ``scenarios``."""


def load_scenarios(scenarios: Any) -> Any:
    """``scenarios`` as a `ScenarioSet` or list: a set name (``"austin_grid_v1"``) or JSON path is loaded."""
    if isinstance(scenarios, (str, os.PathLike)):
        return load_scenario_set(scenarios)
    if hasattr(scenarios, "s0"):  # one Scenario
        return [scenarios]
    return scenarios


def resolve_track_and_scenarios(track: Any, scenarios: Any) -> tuple[Any, Any]:
    """The env's `Track` and its scenarios (loaded), from the constructor's arguments.

    ``track=None`` means the track of the scenarios when they are all on one track (the
    set's file then says which), else ``"procedural:0"`` when there are none.

    Raises:
        ScenarioError: ``track=None`` with scenarios on several tracks.
    """
    scenarios = load_scenarios(scenarios) if scenarios is not None else None
    if track is None:
        if scenarios is None:
            track = DEFAULT_TRACK
        else:
            tracks = list(dict.fromkeys(sc.track for sc in scenarios))
            if len(tracks) != 1:
                raise ScenarioError(
                    f"track: not given, and the scenarios are on {len(tracks)} tracks "
                    f"({', '.join(map(repr, tracks[:6]))}); pass track=... and the scenarios of that track"
                )
            track = tracks[0]
    return resolve_track(track), scenarios  # a name, a folder or a Track; anything else is refused


def as_scenario(value: Any, what: str = "scenario"):
    """A `Scenario` from a Scenario or a dict of its fields (``Scenario.from_dict``)."""
    if isinstance(value, Scenario):
        return value
    if isinstance(value, dict):
        return Scenario.from_dict(value)
    raise ScenarioError(f"{what}: expected a Scenario or a dict of its fields, got {type(value).__name__}")


class ScenarioSource:
    """Hands out scenarios for resets.

    Args:
        track: the env's track (scenarios for other tracks are rejected up front).
        scenarios: a `ScenarioSet`, a set name or JSON path, a list of scenarios, one
            scenario, or ``None`` for random scenarios drawn from the reset's RNG by the
            package's one sampler (`f1tenth_h2h.scenarios.ScenarioSampler` with its
            defaults: a start uniform over the lap, Δs0 = 3 m, a random line, α_opp ∈
            {0.4, 0.6, 0.8}, 8 s).
        shuffle: draw from the list at random instead of cycling it in order.
    """

    def __init__(self, track, scenarios: Any = None, *, shuffle: bool = False) -> None:
        self.track = track
        self.shuffle = shuffle
        self.sampler = ScenarioSampler([track.name], track_lengths={track.name: track.length},
                                       id_prefix=f"{track.name}/random")
        if scenarios is None:
            self.scenarios = None
        else:
            if hasattr(scenarios, "s0"):
                scenarios = [scenarios]
            scenarios = load_scenarios(scenarios)
            wrong = [s for s in scenarios if not names_track(getattr(s, "track", track.name), track)]
            if wrong:
                raise ScenarioError(
                    f"{len(wrong)} scenario(s) are for track {wrong[0].track!r}, but the env runs on "
                    f"{track.name!r}; filter the set by track or make the env on that track"
                )
            # every name the scenarios give this track (its name, or the folder it was loaded from)
            self.scenarios = check_scenarios(scenarios, {getattr(s, "track", track.name): track.length
                                                         for s in scenarios})
        self._cursor = 0

    def restart(self) -> None:
        """Start the cycle again from the first scenario (a seeded reset does this)."""
        self._cursor = 0

    @property
    def position(self) -> int:
        """How many scenarios the cycle has handed out; setting it goes on from there."""
        return self._cursor

    @position.setter
    def position(self, value: int) -> None:
        self._cursor = int(value)

    def __len__(self) -> int:
        return len(self.scenarios) if self.scenarios is not None else 0

    def next(self, rng: np.random.Generator):
        """The next scenario (cycled, shuffled or sampled with ``rng``)."""
        if self.scenarios is None:
            return self.sample(rng)
        if self.shuffle:
            return self.scenarios[int(rng.integers(len(self.scenarios)))]
        sc = self.scenarios[self._cursor % len(self.scenarios)]
        self._cursor += 1
        return sc

    def take(self, n: int, rng: np.random.Generator) -> list:
        """``n`` next scenarios."""
        return [self.next(rng) for _ in range(n)]

    def sample(self, rng: np.random.Generator):
        """One random scenario on this track, drawn with ``rng``."""
        return self.sampler.draw_with(rng)
