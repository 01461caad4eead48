"""Where an env's next scenario comes from: a fixed list (cycled) or random draws."""
from __future__ import annotations

from typing import Any

import numpy as np

from f1tenth_h2h.errors import ScenarioError

DEFAULT_LINES = ("left", "center", "right")
DEFAULT_ALPHAS = (0.4, 0.6, 0.8)


def as_scenario(value: Any, what: str = "scenario"):
    """A `Scenario` from a Scenario or a dict of its fields (``Scenario.from_dict``)."""
    from f1tenth_h2h.scenarios import Scenario

    if isinstance(value, Scenario):
        return value
    if isinstance(value, dict):
        return Scenario.from_dict(value)
    raise ScenarioError(f"{what}: expected a Scenario or a dict of its fields, got {type(value).__name__}")


class ScenarioSource:
    """Hands out scenarios for resets.

    Args:
        track: the env's track (scenarios for other tracks are rejected up front).
        scenarios: a `ScenarioSet`, a list of scenarios, one scenario, or ``None`` for
            paper-style random scenarios (uniform ``s0``, Δs0 = 3 m, a random line and
            α ∈ {0.4, 0.6, 0.8}, 8 s) drawn from the reset's RNG.
        shuffle: draw from the list at random instead of cycling it in order.
    """

    def __init__(self, track, scenarios: Any = None, *, shuffle: bool = False) -> None:
        self.track = track
        self.shuffle = shuffle
        if scenarios is None:
            self.scenarios = None
        else:
            from f1tenth_h2h.scenarios.scenario_set import check_scenarios

            if hasattr(scenarios, "s0"):
                scenarios = [scenarios]
            wrong = [s for s in scenarios if getattr(s, "track", track.name) != track.name]
            if wrong:
                raise ScenarioError(
                    f"{len(wrong)} scenario(s) are for track {wrong[0].track!r}, but the env runs on "
                    f"{track.name!r}; filter the set by track or make the env on that track"
                )
            self.scenarios = check_scenarios(scenarios, {track.name: track.length})
        self._cursor = 0

    def restart(self) -> None:
        """Start the cycle again from the first scenario (a seeded reset does this)."""
        self._cursor = 0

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
        """One paper-style scenario at a uniformly random start."""
        from f1tenth_h2h.scenarios import Scenario

        return Scenario(
            track=self.track.name,
            s0=float(rng.uniform(0.0, self.track.length)),
            delta_s0=3.0,
            r_opp=str(DEFAULT_LINES[int(rng.integers(3))]),
            alpha_opp=float(DEFAULT_ALPHAS[int(rng.integers(3))]),
            duration=8.0,
            seed=int(rng.integers(2**31)),
        )

