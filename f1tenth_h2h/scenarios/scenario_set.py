"""Versioned, schema-checked JSON files of scenarios, and the lookup of the shipped ones.

File format (``format_version`` 1), one scenario per line so diffs stay readable::

    {"format": "f1tenth_h2h.scenario_set", "format_version": 1,
     "name": "austin_grid_v1", "version": 1, "description": "...", "created_with": "...",
     "track_lengths": {"Austin": 414.2},
     "scenarios": [
      {"scenario_id": "Austin/grid/0000", "track": "Austin", "s0": 0.0, ...},
      ...]}

``track_lengths`` records the lap length each ``s0`` was laid out on, so a user whose
track files differ can notice (`ScenarioSet.check_track_lengths`).
"""
from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from f1tenth_h2h.errors import ScenarioError
from f1tenth_h2h.scenarios.schema import (
    FIELD_CHECKS,
    FORMAT,
    FORMAT_VERSION,
    check_lengths_mapping,
    check_scenario_set_dict,
    suggest,
)
from f1tenth_h2h.scenarios.scenario import LAP_RTOL, Scenario, initial_frenet

ENV_VAR = "F1TENTH_H2H_SCENARIO_SETS"
"""Extra folders (``os.pathsep``-separated) searched for scenario sets by bare name, first."""

REPO_SETS_DIR = Path(__file__).resolve().parents[2] / "scenario_sets"
"""The repository's ``scenario_sets/`` (beside the package folder)."""

INSTALLED_SETS_DIR = Path(sys.prefix) / "share" / "f1tenth_h2h" / "scenario_sets"
"""Where a wheel install puts the same files (pyproject's ``data-files``)."""


@dataclass(frozen=True)
class ScenarioSet:
    """A named, versioned, ordered collection of scenarios with unique ids.

    Scenarios without an id get ``f"{name}/{i:04d}"``. ``track_lengths`` (track -> m)
    must cover every track before `save`.
    """

    name: str
    version: int
    scenarios: tuple[Scenario, ...]
    description: str = ""
    created_with: str = ""
    track_lengths: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        scenarios = tuple(self.scenarios)
        if not scenarios:
            raise ScenarioError(f"{self.name}: scenarios: expected at least one scenario, got none")
        for i, sc in enumerate(scenarios):
            if not isinstance(sc, Scenario):
                raise ScenarioError(f"{self.name}: scenarios[{i}]: expected a Scenario, got {type(sc).__name__}")
        scenarios = tuple(
            sc if sc.scenario_id else sc.replace(scenario_id=f"{self.name}/{i:04d}") for i, sc in enumerate(scenarios)
        )
        seen: dict[str, int] = {}
        for i, sc in enumerate(scenarios):
            if sc.scenario_id in seen:
                raise ScenarioError(
                    f"{self.name}: scenarios[{i}].scenario_id: duplicate id {sc.scenario_id!r} "
                    f"(first used by scenarios[{seen[sc.scenario_id]}])"
                )
            seen[sc.scenario_id] = i
        object.__setattr__(self, "scenarios", scenarios)
        object.__setattr__(self, "track_lengths", check_lengths_mapping(self.track_lengths, self.name))

    # --- sequence protocol -------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.scenarios)

    def __iter__(self) -> Iterator[Scenario]:
        return iter(self.scenarios)

    def __getitem__(self, index: int | slice) -> Scenario | "ScenarioSet":
        if isinstance(index, slice):
            return self._derived(self.scenarios[index], f"slice {index.start}:{index.stop}:{index.step}")
        return self.scenarios[index]

    @property
    def ids(self) -> list[str]:
        return [sc.scenario_id for sc in self.scenarios]

    @property
    def tracks(self) -> list[str]:
        """Track names in order of first appearance."""
        return list(dict.fromkeys(sc.track for sc in self.scenarios))

    # --- selections --------------------------------------------------------------------
    def filter(self, **field_values: Any) -> "ScenarioSet":
        """Scenarios whose fields equal the given values (a list/tuple/set means "any of").

        >>> s.filter(r_opp="left", alpha_opp=[0.4, 0.6])   # doctest: +SKIP
        """
        for name in field_values:
            if name not in FIELD_CHECKS:
                raise ScenarioError(f"filter: unknown scenario field {name!r}{suggest(name, FIELD_CHECKS)}")

        def keep(sc: Scenario) -> bool:
            for name, want in field_values.items():
                have = getattr(sc, name)
                if isinstance(want, (list, tuple, set, frozenset)):
                    if have not in want:
                        return False
                elif have != want:
                    return False
            return True

        chosen = tuple(sc for sc in self.scenarios if keep(sc))
        desc = ", ".join(f"{k}={v!r}" for k, v in field_values.items())
        return self._derived(chosen, f"filter {desc}")

    def subset(self, n: int, seed: int = 0) -> "ScenarioSet":
        """``n`` scenarios drawn without replacement (order kept), e.g. for small CI runs."""
        if isinstance(n, bool) or not isinstance(n, int) or not 0 < n <= len(self):
            raise ScenarioError(f"subset: n: expected an integer in [1, {len(self)}], got {n!r}")
        idx = np.sort(np.random.default_rng(seed).choice(len(self), size=n, replace=False))
        return self._derived(tuple(self.scenarios[i] for i in idx), f"subset n={n} seed={seed}")

    def _derived(self, scenarios: tuple[Scenario, ...], how: str) -> "ScenarioSet":
        if not scenarios:
            raise ScenarioError(f"{self.name}: {how} selects no scenarios")
        tracks = {sc.track for sc in scenarios}
        return ScenarioSet(
            name=self.name,
            version=self.version,
            scenarios=scenarios,
            description=f"{self.description} [{how}]".strip(),
            created_with=self.created_with,
            track_lengths={t: v for t, v in self.track_lengths.items() if t in tracks},
        )

    def check_track_lengths(self, actual: Mapping[str, float], rtol: float = LAP_RTOL) -> None:
        """Raise if a track's real lap length differs from the one this set was laid out on."""
        for track, length in actual.items():
            want = self.track_lengths.get(track)
            if want is not None and not math.isclose(length, want, rel_tol=rtol):
                raise ScenarioError(
                    f"{self.name}: track_lengths[{track!r}]: set was made for a {want:.3f} m lap but the "
                    f"track is {length:.3f} m; its s0 values would land elsewhere (regenerate the set)"
                )

    # --- JSON --------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "name": self.name,
            "version": self.version,
            "description": self.description,
            "created_with": self.created_with,
            "track_lengths": dict(self.track_lengths),
            "scenarios": [sc.to_dict(full=False) for sc in self.scenarios],
        }

    @classmethod
    def from_dict(cls, doc: Any, source: str = "<scenario set>") -> "ScenarioSet":
        """Build from a parsed document after the full schema check (errors start with ``source``)."""
        doc = check_scenario_set_dict(doc, source)
        return cls(
            name=doc["name"],
            version=doc["version"],
            scenarios=tuple(Scenario(**sc) for sc in doc["scenarios"]),
            description=doc.get("description", ""),
            created_with=doc.get("created_with", ""),
            track_lengths=doc["track_lengths"],
        )

    def dumps(self) -> str:
        """The JSON text: header keys one per line, then one compact scenario per line."""
        doc = self.to_dict()
        check_scenario_set_dict(json.loads(json.dumps(doc)), self.name)  # never write a file we cannot read
        header = [f"  {json.dumps(k)}: {json.dumps(v, separators=(', ', ': '))}" for k, v in doc.items() if k != "scenarios"]
        rows = [json.dumps(sc, separators=(",", ":")) for sc in doc["scenarios"]]
        return "{\n" + ",\n".join(header) + ',\n  "scenarios": [\n    ' + ",\n    ".join(rows) + "\n  ]\n}\n"

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temporary file in the same folder, then `os.replace`)."""
        path = Path(path)
        text = self.dumps()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file normal permissions
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return path


def check_scenarios(scenarios: "Sequence[Scenario] | ScenarioSet", lap_lengths: Mapping[str, float]) -> list[Scenario]:
    """The scenarios as a list, after the checks every env and evaluation path makes.

    One place for them: a `ScenarioSet` must have been laid out on these laps
    (`ScenarioSet.check_track_lengths`), the list must not be empty, and each scenario
    must fit its lap (`initial_frenet`: ``s0`` within the lap, ``|delta_s0| < L/2``).

    Args:
        scenarios: a `ScenarioSet` or a sequence of `Scenario`.
        lap_lengths: centerline lap length in metres per track; scenarios on a track
            not in it are left unchecked (evaluate() leaves a track that cannot be
            loaded to its own chunk, which reports the error).

    Raises:
        ScenarioError: naming the scenario and the field.
    """
    if isinstance(scenarios, ScenarioSet):
        scenarios.check_track_lengths({t: v for t, v in lap_lengths.items() if t in scenarios.tracks})
    out = list(scenarios)
    if not out:
        raise ScenarioError("scenarios: expected at least one scenario, got an empty list")
    for i, sc in enumerate(out):
        if not isinstance(sc, Scenario):
            raise ScenarioError(f"scenarios[{i}]: expected a Scenario, got {type(sc).__name__}")
        if sc.track in lap_lengths:
            initial_frenet(sc, lap_lengths[sc.track])
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def search_dirs() -> list[Path]:
    """Folders searched for a bare set name: `ENV_VAR` entries, the repo's ``scenario_sets/``,
    then the copy a wheel install made under ``sys.prefix``."""
    dirs = [Path(p) for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p]
    return [*dirs, REPO_SETS_DIR, INSTALLED_SETS_DIR]


def list_scenario_sets() -> list[str]:
    """Bare names of every set found in `search_dirs`."""
    names: set[str] = set()
    for d in search_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.json"))
    return sorted(names)


def resolve_scenario_set(path_or_name: str | os.PathLike) -> Path:
    """A path as given if it exists or looks like a path; else ``<dir>/<name>.json`` in `search_dirs`."""
    text = os.fspath(path_or_name)
    p = Path(text)
    if p.is_file() or text.endswith(".json") or os.sep in text or (os.altsep and os.altsep in text):
        if not p.is_file():
            raise ScenarioError(f"scenario set file {text!r} does not exist")
        return p
    for d in search_dirs():
        candidate = d / f"{text}.json"
        if candidate.is_file():
            return candidate
    known = list_scenario_sets()
    where = ", ".join(str(d) for d in search_dirs())
    hint = suggest(text, known) if known else "; no sets found"
    raise ScenarioError(f"no scenario set named {text!r} in {where} (set {ENV_VAR} to add folders){hint}")


def load_scenario_set(path_or_name: str | os.PathLike) -> ScenarioSet:
    """Load and schema-check a set by file path or bare name (e.g. ``"austin_grid_v1"``)."""
    path = resolve_scenario_set(path_or_name)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ScenarioError(f"{path.name}: not valid JSON: {err}") from err
    return ScenarioSet.from_dict(doc, source=path.name)


def save_scenario_set(scenarios: Sequence[Scenario] | ScenarioSet, path: str | os.PathLike, **meta: Any) -> Path:
    """Convenience: wrap plain scenarios in a `ScenarioSet` (``name`` etc. from ``meta``) and save."""
    if not isinstance(scenarios, ScenarioSet):
        meta.setdefault("name", Path(path).stem)
        meta.setdefault("version", 1)
        scenarios = ScenarioSet(scenarios=tuple(scenarios), **meta)
    return scenarios.save(path)
