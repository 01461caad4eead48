"""The one place that says what a valid scenario field and scenario-set file look like.

`Scenario.__post_init__` and the file loader share these checks, so a scenario built in
Python and one read from JSON are held to the same rules, and every error names the
field (and, for files, the file and the scenario index).
"""
from __future__ import annotations

import difflib
import json
import math
import re
from typing import Any, Callable, Mapping

from f1tenth_h2h.errors import ScenarioError

FORMAT = "f1tenth_h2h.scenario_set"
FORMAT_VERSION = 1

LINES: tuple[str, ...] = ("left", "center", "right")
"""Reference-line names (see `f1tenth_h2h.track.track.REFERENCE_FRACTIONS`)."""

MAX_SPEED = 20.0
"""Upper speed bound of the vehicle model (m/s); start speeds and caps above it are errors."""

_AGENT_SPEC = re.compile(r"^(?:[A-Za-z_][\w-]*|[A-Za-z_][\w.]*:[A-Za-z_][\w.]*)$")
_NAME = re.compile(r"^[A-Za-z0-9_.:\-]+$")
_ID = re.compile(r"^[A-Za-z0-9_.:\-/ ]+$")


def describe(value: Any) -> str:
    """How a bad value is shown in messages: JSON spelling where possible (``"fast"``, ``null``)."""
    try:
        return json.dumps(value, allow_nan=True)
    except (TypeError, ValueError):
        return repr(value)


def _fail(field: str, expected: str, value: Any) -> ScenarioError:
    return ScenarioError(f"{field}: expected {expected}, got {describe(value)}")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(expected: str, ok: Callable[[float], bool]) -> Callable[[str, Any], float]:
    def check(field: str, value: Any) -> float:
        if not _is_number(value) or not math.isfinite(value) or not ok(float(value)):
            raise _fail(field, expected, value)
        return float(value)

    return check


def _choice(choices: tuple[str, ...]) -> Callable[[str, Any], str]:
    def check(field: str, value: Any) -> str:
        if value not in choices or not isinstance(value, str):
            raise _fail(field, "one of " + ", ".join(f'"{c}"' for c in choices), value)
        return value

    return check


def _track(field: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise _fail(field, 'a track name such as "Austin" or "procedural:7"', value)
    return value


def _seed(field: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**63:
        raise _fail(field, "an integer in [0, 2**63)", value)
    return int(value)


def _agent(field: str, value: Any) -> str:
    if not isinstance(value, str) or not _AGENT_SPEC.match(value):
        raise _fail(field, 'an agent name such as "pure_pursuit" or "package.module:Class"', value)
    return value


def _speed_cap(field: str, value: Any) -> float | None:
    if value is None:
        return None
    return _number(f"null or a speed in (0, {MAX_SPEED:g}] m/s", lambda v: 0 < v <= MAX_SPEED)(field, value)


def _scenario_id(field: str, value: Any) -> str:
    if not isinstance(value, str) or (value and not _ID.match(value)):
        raise _fail(field, "a string of letters, digits, spaces and _ . : - /", value)
    return value


FIELD_CHECKS: dict[str, Callable[[str, Any], Any]] = {
    "track": _track,
    "s0": _number("a number >= 0 (metres)", lambda v: v >= 0),
    "delta_s0": _number("a finite number (metres)", lambda v: True),
    "r_opp": _choice(LINES),
    "alpha_opp": _number("a number in (0, 2]", lambda v: 0 < v <= 2),
    "duration": _number("a number in (0, 3600] (seconds)", lambda v: 0 < v <= 3600),
    "seed": _seed,
    "opponent": _agent,
    "opponent_speed_cap": _speed_cap,
    "ego_line": _choice(LINES),
    "ego_speed0": _number(f"a speed in [0, {MAX_SPEED:g}] m/s", lambda v: 0 <= v <= MAX_SPEED),
    "opp_speed0": _number(f"a speed in [0, {MAX_SPEED:g}] m/s", lambda v: 0 <= v <= MAX_SPEED),
    "scenario_id": _scenario_id,
}
"""Field name -> check(field, value) returning the normalised value or raising ScenarioError."""

REQUIRED_KEYS: tuple[str, ...] = ("scenario_id", "track", "s0", "delta_s0", "r_opp", "alpha_opp", "duration")
"""Keys every scenario in a file must spell out; the others default as in `Scenario`."""

_SET_KEYS: dict[str, bool] = {  # top-level key -> required
    "format": True,
    "format_version": True,
    "name": True,
    "version": True,
    "description": False,
    "created_with": False,
    "track_lengths": True,
    "scenarios": True,
}


def check_field(field: str, value: Any) -> Any:
    """Validate one scenario field; returns the normalised value (ints become floats, ...)."""
    if field not in FIELD_CHECKS:
        raise ScenarioError(f"unknown scenario field {field!r}{suggest(field, FIELD_CHECKS)}")
    return FIELD_CHECKS[field](field, value)


def suggest(name: str, known: Any) -> str:
    """A `; did you mean ...?` hint (or the list of valid names) for an unknown name."""
    known = sorted(known)
    close = difflib.get_close_matches(name, known, n=1)
    if close:
        return f"; did you mean {close[0]!r}?"
    return f"; expected one of {', '.join(known)}"


def check_scenario_dict(raw: Any, where: str = "scenario") -> dict[str, Any]:
    """Check one scenario mapping from a file: keys present, no extra keys, every field valid."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected an object, got {describe(raw)}")
    for key in REQUIRED_KEYS:
        if key not in raw:
            raise ScenarioError(f"{where}.{key}: missing required field")
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in FIELD_CHECKS:
            raise ScenarioError(f"{where}.{key}: unknown field{suggest(str(key), FIELD_CHECKS)}")
        try:
            out[key] = FIELD_CHECKS[key](key, value)
        except ScenarioError as err:
            raise ScenarioError(f"{where}.{err}") from None
    if not out["scenario_id"]:
        raise ScenarioError(f"{where}.scenario_id: expected a non-empty id, got \"\"")
    return out


def check_scenario_set_dict(doc: Any, source: str = "<scenario set>") -> dict[str, Any]:
    """Check a whole scenario-set document; returns it with every scenario normalised.

    Checks the format tag and version, required/unknown top-level keys, each scenario
    (via `check_scenario_dict`), unique ids, a length for every track, and
    ``0 <= s0 < track_length``.  Messages start with ``source`` (usually the file name).
    """
    if not isinstance(doc, dict):
        raise ScenarioError(f"{source}: expected a JSON object at the top level, got {type(doc).__name__}")
    for key, required in _SET_KEYS.items():
        if required and key not in doc:
            raise ScenarioError(f"{source}: {key}: missing required field")
    for key in doc:
        if key not in _SET_KEYS:
            raise ScenarioError(f"{source}: {key}: unknown field{suggest(str(key), _SET_KEYS)}")
    if doc["format"] != FORMAT:
        raise ScenarioError(f"{source}: format: expected \"{FORMAT}\", got {describe(doc['format'])}")
    fv = doc["format_version"]
    if isinstance(fv, bool) or not isinstance(fv, int) or fv < 1:
        raise ScenarioError(f"{source}: format_version: expected a positive integer, got {describe(fv)}")
    if fv > FORMAT_VERSION:
        raise ScenarioError(
            f"{source}: format_version: file has version {fv} but this f1tenth_h2h reads up to "
            f"{FORMAT_VERSION}; upgrade f1tenth_h2h"
        )
    name = doc["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise ScenarioError(f"{source}: name: expected a string of letters, digits and _ . : -, got {describe(name)}")
    version = doc["version"]
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ScenarioError(f"{source}: version: expected a positive integer, got {describe(version)}")
    for key in ("description", "created_with"):
        if not isinstance(doc.get(key, ""), str):
            raise ScenarioError(f"{source}: {key}: expected a string, got {describe(doc[key])}")
    lengths = _check_track_lengths(doc["track_lengths"], source)
    raw_scenarios = doc["scenarios"]
    if not isinstance(raw_scenarios, list) or not raw_scenarios:
        raise ScenarioError(f"{source}: scenarios: expected a non-empty list, got {describe(raw_scenarios)[:60]}")
    scenarios = []
    seen: dict[str, int] = {}
    for i, raw in enumerate(raw_scenarios):
        where = f"{source}: scenarios[{i}]"
        sc = check_scenario_dict(raw, where)
        sid = sc["scenario_id"]
        if sid in seen:
            raise ScenarioError(f"{where}.scenario_id: duplicate id {describe(sid)} (first used by scenarios[{seen[sid]}])")
        seen[sid] = i
        track = sc["track"]
        if track not in lengths:
            raise ScenarioError(f"{where}.track: {describe(track)} has no entry in track_lengths")
        if sc["s0"] >= lengths[track]:
            raise ScenarioError(
                f"{where}.s0: expected a number in [0, {lengths[track]:g}) (track_lengths[{track!r}]), got {describe(raw['s0'])}"
            )
        scenarios.append(sc)
    return {**doc, "track_lengths": lengths, "scenarios": scenarios}


def _check_track_lengths(raw: Any, source: str) -> dict[str, float]:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{source}: track_lengths: expected an object of track name -> metres, got {describe(raw)}")
    out: dict[str, float] = {}
    for track, length in raw.items():
        if not _is_number(length) or not math.isfinite(length) or length <= 0:
            raise ScenarioError(f"{source}: track_lengths[{track!r}]: expected a positive number (metres), got {describe(length)}")
        out[track] = float(length)
    return out


def check_lengths_mapping(lengths: Mapping[str, float], source: str) -> dict[str, float]:
    """Same check as a file's ``track_lengths``, for lengths given in Python."""
    return _check_track_lengths(dict(lengths), source)
