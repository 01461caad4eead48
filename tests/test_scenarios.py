"""Scenarios: validation, grids, sampler, JSON sets and their schema, the shipped files."""
from __future__ import annotations

import copy
import importlib.util
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.errors import ScenarioError
from f1tenth_h2h.scenarios import (
    Scenario,
    ScenarioSampler,
    ScenarioSet,
    grid,
    initial_frenet,
    list_scenario_sets,
    load_scenario_set,
    paper_grid,
    start_positions,
    unseen_opponent_grid,
)
from f1tenth_h2h.scenarios.grids import set_name, standard_set
from f1tenth_h2h.scenarios.scenario_set import ENV_VAR, REPO_SETS_DIR

REPO = Path(__file__).resolve().parents[1]
BASE = dict(track="Austin", s0=10.0, delta_s0=3.0, r_opp="left", alpha_opp=0.6)


def raises(message: str):
    return pytest.raises(ScenarioError, match=re.escape(message))


# --- Scenario ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "change, message",
    [
        ({"alpha_opp": "fast"}, 'alpha_opp: expected a number in (0, 2], got "fast"'),
        ({"alpha_opp": 0.0}, "alpha_opp: expected a number in (0, 2], got 0.0"),
        ({"alpha_opp": float("nan")}, "alpha_opp: expected a number in (0, 2], got NaN"),
        ({"r_opp": "middle"}, 'r_opp: expected one of "left", "center", "right", got "middle"'),
        ({"ego_line": None}, 'ego_line: expected one of "left", "center", "right", got null'),
        ({"s0": -1.0}, "s0: expected a number >= 0 (metres), got -1.0"),
        ({"delta_s0": float("inf")}, "delta_s0: expected a finite number (metres), got Infinity"),
        ({"duration": 0}, "duration: expected a number in (0, 3600] (seconds), got 0"),
        ({"seed": True}, "seed: expected an integer in [0, 2**63), got true"),
        ({"seed": 1.5}, "seed: expected an integer in [0, 2**63), got 1.5"),
        ({"track": ""}, 'track: expected a track name such as "Austin" or "procedural:7", got ""'),
        ({"opponent": "my agent!"}, 'opponent: expected an agent name such as "pure_pursuit" or "package.module:Class", got "my agent!"'),
        ({"opponent_speed_cap": 0.0}, "opponent_speed_cap: expected null or a speed in (0, 20] m/s, got 0.0"),
        ({"opp_speed0": 25.0}, "opp_speed0: expected a speed in [0, 20] m/s, got 25.0"),
        ({"scenario_id": "a*b"}, 'scenario_id: expected a string of letters, digits, spaces and _ . : - /, got "a*b"'),
    ],
)
def test_scenario_validation_names_field(change, message):
    with raises(message):
        Scenario(**{**BASE, **change})


def test_scenario_normalises_and_round_trips():
    sc = Scenario(track="Austin", s0=10, delta_s0=3, r_opp="right", alpha_opp=1, opponent="my_pkg.agents:Rusher",
                  opponent_speed_cap=7, scenario_id="x/0001")
    assert isinstance(sc.s0, float) and isinstance(sc.alpha_opp, float) and isinstance(sc.opponent_speed_cap, float)
    assert Scenario.from_dict(sc.to_dict()) == sc
    assert Scenario.from_dict(sc.to_dict(full=False)) == sc
    assert set(sc.to_dict(full=False)) == {"scenario_id", "track", "s0", "delta_s0", "r_opp", "alpha_opp",
                                           "duration", "seed", "opponent", "opponent_speed_cap"}
    assert sc.replace(alpha_opp=0.4).alpha_opp == 0.4
    with raises("alpha_opp: expected a number in (0, 2], got 3"):
        sc.replace(alpha_opp=3)


def test_from_dict_names_unknown_and_missing_fields():
    with raises("alpha: unknown scenario field; did you mean 'alpha_opp'?"):
        Scenario.from_dict({**BASE, "alpha": 0.5})
    d = dict(BASE)
    del d["r_opp"]
    with raises("r_opp: missing required field"):
        Scenario.from_dict(d)


def test_initial_frenet_wraps():
    sc = Scenario(**{**BASE, "s0": 99.0, "delta_s0": 3.0, "r_opp": "right"})
    (s_e, l_e), (s_o, l_o) = initial_frenet(sc, 100.0)
    assert (s_e, l_e, l_o) == (99.0, "center", "right")
    assert s_o == pytest.approx(2.0, abs=1e-12)
    (s_e, _), (s_o, _) = initial_frenet(sc.replace(s0=1.0, delta_s0=-3.0), 100.0)
    assert (s_e, s_o) == (1.0, 98.0)
    assert initial_frenet(sc.replace(s0=100.05, delta_s0=0.0), 100.0)[0][0] == pytest.approx(0.05)
    with raises("scenario on Austin: s0: expected an arc length within the lap, [0, 100] m on Austin, got 250"):
        initial_frenet(sc.replace(s0=250.0), 100.0)  # wrapped silently before
    with raises("delta_s0: expected |delta_s0| < half the lap (50 m on Austin), got 50"):
        initial_frenet(sc.replace(delta_s0=50.0), 100.0)
    with raises("track_length: expected a positive number (metres), got 0"):
        initial_frenet(sc, 0)


# --- grids -------------------------------------------------------------------------------
def test_paper_grid_counts_and_spacing():
    length = 421.0
    g = paper_grid("Austin", length)
    assert len(g) == 720 and len({sc.scenario_id for sc in g}) == 720
    starts = sorted({sc.s0 for sc in g})
    assert len(starts) == 80 and starts[0] == 0.0 and starts[-1] < length
    np.testing.assert_allclose(np.diff(starts), length / 80, atol=2e-6)
    combos = {(sc.s0, sc.r_opp, sc.alpha_opp) for sc in g}
    assert len(combos) == 720
    assert {sc.r_opp for sc in g} == {"left", "center", "right"} and {sc.alpha_opp for sc in g} == {0.4, 0.6, 0.8}
    assert all(sc.delta_s0 == 3.0 and sc.duration == 8.0 and sc.opponent == "pure_pursuit" for sc in g)
    assert g[5].scenario_id == "Austin/grid/0005" and g[5].seed == 5
    assert (g[5].s0, g[5].r_opp, g[5].alpha_opp) == (0.0, "center", 0.8)  # start slowest, then line, then alpha
    assert g[9].s0 == round(length / 80, 6)


def test_unseen_opponent_grid():
    g = unseen_opponent_grid("Hockenheim", 360.0)
    assert len(g) == 240
    assert {sc.alpha_opp for sc in g} == {0.5, 0.7, 0.9} and len({sc.s0 for sc in g}) == 80
    assert all(sc.opponent == "follow_the_gap" and sc.opponent_speed_cap == 7.5 and sc.delta_s0 == 10.0
               and sc.duration == 12.0 and sc.r_opp == "center" for sc in g)
    assert g[-1].scenario_id == "Hockenheim/ftg/0239"


def test_generic_grid():
    g = grid(id_prefix="t", track="Austin", s0=np.array([0.0, 5.0]), delta_s0=3.0, r_opp="left",
             alpha_opp=(0.4, 0.8), ego_speed0=range(2))
    assert len(g) == 8
    assert [(sc.s0, sc.alpha_opp, sc.ego_speed0) for sc in g[:3]] == [(0.0, 0.4, 0.0), (0.0, 0.4, 1.0), (0.0, 0.8, 0.0)]
    assert g[7].scenario_id == "t/0007" and g[7].seed == 0
    with raises("grid: unknown scenario field 'alpha'; did you mean 'alpha_opp'?"):
        grid(track="Austin", alpha=[0.4])
    with raises("grid: s0: empty axis (give at least one value)"):
        grid(**{**BASE, "s0": []})
    with raises("n_starts: expected a positive integer, got 0"):
        start_positions(100.0, 0)


# --- sampler -----------------------------------------------------------------------------
LENGTHS = {"Austin": 421.0, "procedural:3": 90.0}


def test_sampler_deterministic_and_resumable():
    a = ScenarioSampler(list(LENGTHS), seed=7, track_lengths=LENGTHS).sample(20)
    b = ScenarioSampler(list(LENGTHS), seed=7, track_lengths=LENGTHS)
    assert b.sample(12) + b.sample(8) == a
    c = ScenarioSampler(list(LENGTHS), seed=7, track_lengths=LENGTHS.get)  # callable lengths
    assert [next(iter(c)) for _ in range(20)] == a
    assert ScenarioSampler(list(LENGTHS), seed=8, track_lengths=LENGTHS).sample(20) != a
    assert a[3] == b.draw(3) and a[3].scenario_id == "sampled/000003"


def test_sampler_respects_ranges():
    ranges = {"alpha_opp": (0.5, 0.7), "r_opp": ["left", "right"], "duration": 5.0, "seed": (10, 12),
              "delta_s0": (2.0, 8.0), "opponent": ["pure_pursuit", "follow_the_gap"]}
    out = ScenarioSampler(list(LENGTHS), ranges, seed=1, track_lengths=LENGTHS).sample(400)
    assert all(0.5 <= sc.alpha_opp < 0.7 and 2.0 <= sc.delta_s0 < 8.0 for sc in out)
    assert {sc.r_opp for sc in out} == {"left", "right"} and {sc.seed for sc in out} == {10, 11, 12}
    assert {sc.track for sc in out} == set(LENGTHS) and {sc.duration for sc in out} == {5.0}
    assert all(0 <= sc.s0 < LENGTHS[sc.track] for sc in out)
    s0 = np.array([sc.s0 for sc in out if sc.track == "Austin"])
    assert s0.max() > 0.8 * 421.0 and s0.min() < 0.2 * 421.0  # the whole lap is used


@pytest.mark.parametrize(
    "ranges, message",
    [
        ({"alpha_opp": (0.8, 0.4)}, "ranges['alpha_opp']: expected lo <= hi, got (0.8, 0.4)"),
        ({"alpha_opp": (0.0, 0.4)}, "ranges['alpha_opp']: alpha_opp: expected a number in (0, 2], got 0.0"),
        ({"r_opp": ("left", "right")}, "ranges['r_opp']: expected a (lo, hi) pair of numbers or a list of choices"),
        ({"r_opp": ["left", "middle"]}, "ranges['r_opp']: r_opp: expected one of"),
        ({"r_opp": []}, "ranges['r_opp']: expected a non-empty list of choices, got []"),
        ({"alpa_opp": 0.5}, "ranges['alpa_opp']: unknown scenario field; did you mean 'alpha_opp'?"),
        ({"track": ["Austin"]}, "ranges['track']: track is not sampled; use track_names"),
    ],
)
def test_sampler_bad_ranges(ranges, message):
    with raises(message):
        ScenarioSampler(["Austin"], ranges, track_lengths=LENGTHS)


def test_sampler_needs_lengths():
    with raises("track_lengths: needed to draw s0 over the lap (or fix ranges['s0'])"):
        ScenarioSampler(["Austin"])
    with raises("track_lengths: no length for track 'Hockenheim'"):
        ScenarioSampler(["Hockenheim"], track_lengths=LENGTHS)
    assert ScenarioSampler(["Hockenheim"], {"s0": (0.0, 5.0)}).sample(1)[0].s0 < 5.0


# --- scenario sets -----------------------------------------------------------------------
def small_set(name: str = "tiny_v1") -> ScenarioSet:
    scs = paper_grid("Austin", 100.0, n_starts=2) + unseen_opponent_grid("procedural:3", 90.0, n_starts=1)
    return ScenarioSet(name, 1, tuple(scs), "test", "tests", {"Austin": 100.0, "procedural:3": 90.0})


def test_set_json_round_trip(tmp_path):
    s = small_set()
    path = s.save(tmp_path / "tiny_v1.json")
    assert os.listdir(tmp_path) == ["tiny_v1.json"]  # no temporary file left behind
    text = path.read_text()
    assert text.count('{"scenario_id"') == len(s) == 21 and len(text.splitlines()) == 1 + 7 + 1 + len(s) + 2
    back = load_scenario_set(path)
    assert back == s and back.to_dict() == json.loads(text)
    s.save(path)  # overwrite in place
    assert load_scenario_set(str(path)) == s


def test_set_selections():
    s = small_set()
    assert isinstance(s[0], Scenario) and len(s[2:5]) == 3 and isinstance(s[2:5], ScenarioSet)
    left = s.filter(r_opp="left", alpha_opp=[0.4, 0.6])
    assert len(left) == 4 and all(sc.r_opp == "left" and sc.alpha_opp in (0.4, 0.6) for sc in left)
    assert s.filter(track="procedural:3").track_lengths == {"procedural:3": 90.0}
    sub = s.subset(5, seed=3)
    assert len(sub) == 5 and sub == s.subset(5, seed=3) and sub.ids == [i for i in s.ids if i in set(sub.ids)]
    with raises("tiny_v1: filter r_opp='nowhere' selects no scenarios"):
        s.filter(r_opp="nowhere")
    with raises("subset: n: expected an integer in [1, 21], got 22"):
        s.subset(22)
    with raises("filter: unknown scenario field 'line'"):
        s.filter(line="left")


def test_set_ids_and_lengths():
    scs = (Scenario(**BASE), Scenario(**{**BASE, "s0": 20.0}))
    assert ScenarioSet("auto_v1", 1, scs).ids == ["auto_v1/0000", "auto_v1/0001"]
    with raises("dup: scenarios[1].scenario_id: duplicate id 'a' (first used by scenarios[0])"):
        ScenarioSet("dup", 1, tuple(sc.replace(scenario_id="a") for sc in scs))
    with raises("auto_v1: scenarios[0].track: \"Austin\" has no entry in track_lengths"):
        ScenarioSet("auto_v1", 1, scs).dumps()  # refuses to write a file it could not read back
    with raises("empty_v1: scenarios: expected at least one scenario, got none"):
        ScenarioSet("empty_v1", 1, ())
    s = ScenarioSet("auto_v1", 1, scs, track_lengths={"Austin": 421.0})
    s.check_track_lengths({"Austin": 421.1})
    with raises("auto_v1: track_lengths['Austin']: set was made for a 421.000 m lap but the track is 430.000 m"):
        s.check_track_lengths({"Austin": 430.0})


def _doc() -> dict:
    return small_set("austin_grid_v1").to_dict()


def _set(path, value):
    def apply(doc):
        target = doc
        for key in path[:-1]:
            target = target[key]
        if value is KeyError:
            del target[path[-1]]
        else:
            target[path[-1]] = value
    return apply


F = "austin_grid_v1.json: "
SCHEMA_CASES = [
    (_set(("scenarios", 17, "alpha_opp"), "fast"), F + 'scenarios[17].alpha_opp: expected a number in (0, 2], got "fast"'),
    (_set(("scenarios", 3, "r_opp"), "middle"), F + 'scenarios[3].r_opp: expected one of "left", "center", "right", got "middle"'),
    (_set(("scenarios", 2, "s0"), "0"), F + 'scenarios[2].s0: expected a number >= 0 (metres), got "0"'),
    (_set(("scenarios", 2, "s0"), 100.0), F + "scenarios[2].s0: expected a number in [0, 100) (track_lengths['Austin']), got 100.0"),
    (_set(("scenarios", 4, "duration"), KeyError), F + "scenarios[4].duration: missing required field"),
    (_set(("scenarios", 4, "scenario_id"), ""), F + 'scenarios[4].scenario_id: expected a non-empty id, got ""'),
    (_set(("scenarios", 4, "speed"), 3.0), F + "scenarios[4].speed: unknown field; did you mean 'seed'?"),
    (_set(("scenarios", 5, "scenario_id"), "Austin/grid/0001"),
     F + 'scenarios[5].scenario_id: duplicate id "Austin/grid/0001" (first used by scenarios[1])'),
    (_set(("scenarios", 5, "track"), "Hockenheim"), F + 'scenarios[5].track: "Hockenheim" has no entry in track_lengths'),
    (_set(("scenarios", 6, "opponent_speed_cap"), -1), F + "scenarios[6].opponent_speed_cap: expected null or a speed in (0, 20] m/s, got -1"),
    (_set(("scenarios", 6), [1, 2]), F + "scenarios[6]: expected an object, got [1, 2]"),
    (_set(("scenarios",), []), F + "scenarios: expected a non-empty list, got []"),
    (_set(("track_lengths", "Austin"), 0), F + "track_lengths['Austin']: expected a positive number (metres), got 0"),
    (_set(("track_lengths",), [100.0]), F + "track_lengths: expected an object of track name -> metres, got [100.0]"),
    (_set(("format",), "other"), F + 'format: expected "f1tenth_h2h.scenario_set", got "other"'),
    (_set(("format_version",), 2), F + "format_version: file has version 2 but this f1tenth_h2h reads up to 1; upgrade f1tenth_h2h"),
    (_set(("format_version",), "1"), F + 'format_version: expected a positive integer, got "1"'),
    (_set(("version",), 0), F + "version: expected a positive integer, got 0"),
    (_set(("name",), "a name"), F + 'name: expected a string of letters, digits and _ . : -, got "a name"'),
    (_set(("description",), 3), F + "description: expected a string, got 3"),
    (_set(("name",), KeyError), F + "name: missing required field"),
    (_set(("scenario",), []), F + "scenario: unknown field; did you mean 'scenarios'?"),
]


@pytest.mark.parametrize("mutate, message", SCHEMA_CASES, ids=[m.split(": ", 1)[1][:40] for _, m in SCHEMA_CASES])
def test_schema_errors_name_file_index_and_field(tmp_path, mutate, message):
    doc = _doc()
    mutate(doc)
    path = tmp_path / "austin_grid_v1.json"
    path.write_text(json.dumps(doc))
    with raises(message):
        load_scenario_set(path)


def test_schema_rejects_non_json_and_non_object(tmp_path):
    bad = tmp_path / "broken.json"
    bad.write_text('{"format": ')
    with raises("broken.json: not valid JSON:"):
        load_scenario_set(bad)
    bad.write_text("[1]")
    with raises("broken.json: expected a JSON object at the top level, got list"):
        load_scenario_set(bad)
    assert _doc() == copy.deepcopy(_doc())  # the fixture document itself is valid
    ScenarioSet.from_dict(_doc(), "ok")


def test_lookup_by_name(tmp_path, monkeypatch):
    assert load_scenario_set("austin_grid_v1").name == "austin_grid_v1"
    small_set("austin_grid_v1").save(tmp_path / "austin_grid_v1.json")
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert len(load_scenario_set("austin_grid_v1")) == 21  # the env folder is searched first
    assert "austin_grid_v1" in list_scenario_sets()
    with raises("no scenario set named 'austin_grid_v2'"):
        load_scenario_set("austin_grid_v2")
    with pytest.raises(ScenarioError, match=re.escape("did you mean 'austin_grid_v1'?")):
        load_scenario_set("austin_grid_v2")
    with raises("scenario set file 'nowhere/x.json' does not exist"):
        load_scenario_set("nowhere/x.json")


# --- the shipped files -------------------------------------------------------------------
SHIPPED = {
    "austin_grid_v1": 720, "hockenheim_grid_v1": 720, "moscowraceway_grid_v1": 720, "nuerburgring_grid_v1": 720,
    "hockenheim_ftg_v1": 240, "moscowraceway_ftg_v1": 240, "nuerburgring_ftg_v1": 240, "procedural_grid_v1": 360,
}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_sets_load_with_counts(name):
    assert REPO_SETS_DIR == REPO / "scenario_sets"
    s = load_scenario_set(name)
    assert (s.name, s.version, len(s)) == (name, 1, SHIPPED[name])
    if name == "procedural_grid_v1":
        assert s.tracks == [f"procedural:{k}" for k in range(10)]
        assert all(len(s.filter(track=t)) == 36 for t in s.tracks)
        return
    # exactly what the code makes from the recorded lap length: no hand edits, reproducible
    (track,) = s.tracks
    kind = name.split("_")[1]
    assert set_name(track, kind) == name
    rebuilt = standard_set(kind, track, s.track_lengths[track], created_with=s.created_with)
    assert rebuilt.dumps() == (REPO_SETS_DIR / f"{name}.json").read_text()


@pytest.mark.paper_tracks
def test_shipped_lengths_match_paper_tracks():
    root = os.environ["F1TENTH_H2H_TRACKS"]
    from f1tenth_h2h.track.files import read_centerline_csv
    from f1tenth_h2h.track.geometry import ClosedCurve

    for name in ("Austin", "Hockenheim", "MoscowRaceway", "Nuerburgring"):
        xy, _, _ = read_centerline_csv(Path(root) / name / f"{name}_centerline.csv")
        load_scenario_set(f"{name.lower()}_grid_v1").check_track_lengths({name: ClosedCurve(xy).length}, rtol=1e-6)


def _recipe():
    spec = importlib.util.spec_from_file_location("make_scenario_sets", REPO / "recipes" / "make_scenario_sets.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_recipe_makes_sets_for_any_track(tmp_path, monkeypatch):
    recipe = _recipe()
    from f1tenth_h2h.scenarios import standard_sets

    monkeypatch.setattr(standard_sets, "track_length", {"My Track": 250.0, "procedural:4": 80.0}.__getitem__)
    assert recipe.main(["--tracks", "My Track", "--procedural", "4", "--out", str(tmp_path), "--version", "2"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_track_ftg_v2.json", "my_track_grid_v2.json",
                                                          "procedural_grid_v2.json"]
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    assert len(load_scenario_set("my_track_grid_v2")) == 720 and len(load_scenario_set("my_track_ftg_v2")) == 240
    assert load_scenario_set("procedural_grid_v2").track_lengths == {"procedural:4": 80.0}


def test_procedural_set_matches_the_generator():
    """The shipped procedural set was laid out on the laps the generator makes today."""
    from f1tenth_h2h.track.procedural import generate_procedural_track

    sset = load_scenario_set("procedural_grid_v1")
    lengths = {name: generate_procedural_track(int(name.split(":")[1])).length for name in sset.track_lengths}
    sset.check_track_lengths(lengths, rtol=1e-9)


def test_env_rejects_a_set_made_for_another_lap():
    import f1tenth_h2h
    from f1tenth_h2h.envs import H2HParallelEnv

    sset = load_scenario_set("procedural_grid_v1").filter(track="procedural:0")
    track = f1tenth_h2h.load_track("procedural:0")
    H2HParallelEnv(track, sset)  # consistent: fine
    sset.track_lengths["procedural:0"] += 1.0
    with pytest.raises(ScenarioError, match="regenerate the set"):
        H2HParallelEnv(track, sset)
