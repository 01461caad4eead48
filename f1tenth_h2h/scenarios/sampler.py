"""Random scenarios drawn from ranges, for training diversity.

Scenario ``k`` of a sampler depends only on ``(seed, k)`` (its own
``np.random.default_rng([seed, k])``), so ``sample(10)`` then ``sample(5)`` gives the same
15 scenarios as ``sample(15)``, and any one can be redrawn with `ScenarioSampler.draw`.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from f1tenth_h2h.errors import ScenarioError
from f1tenth_h2h.scenarios.schema import FIELD_CHECKS, LINES, check_field, suggest
from f1tenth_h2h.scenarios.scenario import Scenario

PAPER_ALPHAS = [0.4, 0.6, 0.8]
"""The paper's opponent speed scales α_opp (its 720-scenario grid)."""

DEFAULT_RANGES: dict[str, Any] = {"delta_s0": 3.0, "r_opp": list(LINES), "alpha_opp": PAPER_ALPHAS, "duration": 8.0}
"""Used for fields the caller does not give: the paper's gap, lines, α values and duration
(SPEC §3), so a random scenario is a random cell of the paper grid at a random start. The
envs draw their random scenarios with these too."""

_STRING_FIELDS = {"r_opp", "ego_line", "opponent"}
_NOT_SAMPLED = {"track", "scenario_id"}


class ScenarioSampler:
    """Draws scenarios with fields from ranges.

    Args:
        track_names: tracks to draw from (uniformly).
        ranges: field -> ``(lo, hi)`` tuple (uniform in ``[lo, hi)``; integers in
            ``[lo, hi]`` for ``seed``), a list of choices (uniform), or a fixed value.
            Missing fields take `DEFAULT_RANGES`, then the `Scenario` defaults. ``s0``, when
            not given, is uniform over the whole lap ``[0, L)``; ``seed`` is a fresh 31-bit int.
        seed: sampler seed (non-negative int).
        track_lengths: ``{track: metres}`` or a callable ``name -> metres``; needed unless
            ``ranges`` fixes ``s0``.
        id_prefix: scenario ``k`` gets id ``f"{id_prefix}/{k:06d}"``.
    """

    def __init__(
        self,
        track_names: Sequence[str],
        ranges: Mapping[str, Any] | None = None,
        seed: int = 0,
        track_lengths: Mapping[str, float] | Callable[[str], float] | None = None,
        id_prefix: str = "sampled",
    ) -> None:
        if isinstance(track_names, str):
            track_names = [track_names]
        self.track_names = [check_field("track", t) for t in track_names]
        if not self.track_names:
            raise ScenarioError("track_names: expected at least one track name, got none")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ScenarioError(f"seed: expected a non-negative integer, got {seed!r}")
        self.seed = seed
        self.id_prefix = id_prefix
        self.ranges = {**DEFAULT_RANGES, **(ranges or {})}
        for name, spec in self.ranges.items():
            self._check_range(name, spec)
        self._lengths: dict[str, float] = {}
        self._length_fn: Callable[[str], float] | None = None
        if callable(track_lengths):
            self._length_fn = track_lengths
        elif track_lengths is not None:
            self._lengths = {k: float(v) for k, v in track_lengths.items()}
        if "s0" not in self.ranges:
            if track_lengths is None:
                raise ScenarioError("track_lengths: needed to draw s0 over the lap (or fix ranges['s0'])")
            if self._length_fn is None:
                for t in self.track_names:
                    self._length(t)
        self._next = 0

    def _check_range(self, name: str, spec: Any) -> None:
        where = f"ranges[{name!r}]"
        if name in _NOT_SAMPLED:
            what = "track_names" if name == "track" else "id_prefix"
            raise ScenarioError(f"{where}: {name} is not sampled; use {what}")
        if name not in FIELD_CHECKS:
            raise ScenarioError(f"{where}: unknown scenario field{suggest(name, FIELD_CHECKS)}")
        try:
            if isinstance(spec, tuple):
                if name in _STRING_FIELDS or len(spec) != 2:
                    raise ScenarioError(
                        f"expected a (lo, hi) pair of numbers or a list of choices, got {spec!r}"
                    )
                lo, hi = (check_field(name, v) for v in spec)
                if lo is None or hi is None or lo > hi:
                    raise ScenarioError(f"expected lo <= hi, got {spec!r}")
            elif isinstance(spec, list):
                if not spec:
                    raise ScenarioError("expected a non-empty list of choices, got []")
                for v in spec:
                    check_field(name, v)
            else:
                check_field(name, spec)
        except ScenarioError as err:
            raise ScenarioError(f"{where}: {err}") from None

    def _length(self, track: str) -> float:
        if track not in self._lengths:
            if self._length_fn is None:
                raise ScenarioError(f"track_lengths: no length for track {track!r}")
            self._lengths[track] = float(self._length_fn(track))
        length = self._lengths[track]
        if not length > 0:
            raise ScenarioError(f"track_lengths[{track!r}]: expected a positive number, got {length!r}")
        return length

    def draw(self, k: int) -> Scenario:
        """Scenario number ``k`` of this sampler (pure: the same ``k`` gives the same scenario)."""
        return self.draw_with(np.random.default_rng([self.seed, k]), f"{self.id_prefix}/{k:06d}")

    def draw_with(self, rng: np.random.Generator, scenario_id: str = "") -> Scenario:
        """One scenario from these ranges with the caller's ``rng`` (an env's reset RNG)."""
        track = self.track_names[int(rng.integers(len(self.track_names)))]
        kw: dict[str, Any] = {"track": track, "scenario_id": scenario_id}
        for f in dataclasses.fields(Scenario):
            name = f.name
            if name in _NOT_SAMPLED:
                continue
            if name in self.ranges:
                kw[name] = _draw(rng, name, self.ranges[name])
            elif name == "s0":
                kw[name] = float(rng.uniform(0.0, self._length(track)))
            elif name == "seed":
                kw[name] = int(rng.integers(0, 2**31))
        return Scenario(**kw)

    def sample(self, n: int) -> list[Scenario]:
        """The next ``n`` scenarios (continuing where the last call stopped)."""
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ScenarioError(f"n: expected a non-negative integer, got {n!r}")
        out = [self.draw(k) for k in range(self._next, self._next + n)]
        self._next += n
        return out

    def __iter__(self) -> Iterator[Scenario]:
        while True:
            yield self.sample(1)[0]


def _draw(rng: np.random.Generator, name: str, spec: Any) -> Any:
    if isinstance(spec, tuple):
        lo, hi = spec
        if name == "seed":
            return int(rng.integers(lo, hi, endpoint=True))
        return float(rng.uniform(lo, hi))
    if isinstance(spec, list):
        v = spec[int(rng.integers(len(spec)))]
        return v.item() if isinstance(v, np.generic) else v
    return spec
