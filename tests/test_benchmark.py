"""The benchmark score card: one agent beside the baselines, the baselines cached between runs."""
from __future__ import annotations

import re

import pytest

from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.evaluation.benchmark import BASELINE_PAPER_KEYS, BASELINES, benchmark, format_tables

FAST = dict(tracks=["procedural:3"], unseen_tracks=["procedural:3"], limit=2, workers=1, progress=False)


CRAWLER = "test_cli:Crawler"  # a plugin-style agent class from the CLI tests


def _sim():
    from f1tenth_h2h.sim.simulator import SimConfig

    return SimConfig(beam_stride=8)


def test_agent_beside_baselines_which_are_cached(tmp_path):
    base = {"Pure Pursuit": "pure_pursuit"}
    tables = benchmark(CRAWLER, tmp_path, baselines=base, sim_config=_sim(), paper="ppo", **FAST)
    assert [r["agent"] for r in tables["timed_trials"].rows] == ["Crawler", "Pure Pursuit"]
    unseen = tables["unseen_opponent"].rows
    assert [r["paper_safety_pct"] for r in unseen if r["track"] == "all novel tracks"] == [91.7, ""]
    text = format_tables(tables, tmp_path)
    assert "seeded subset (limit 2, seed 0)" in text and "| Crawler | procedural:3 | 2 |" in text
    assert "f1tenth_h2h benchmark: Crawler" in (tmp_path / "results.md").read_text()
    # the baseline itself, benchmarked next: read back, and shown once under the baseline's label
    again = benchmark("pure_pursuit", tmp_path, baselines=base, sim_config=_sim(), **FAST)
    assert {r["agent"] for t in again.values() for r in t.rows} == {"Pure Pursuit"}
    assert all(t.meta["cells_computed"] == 0 and t.meta["cells_cached"] >= 1 for t in again.values())


def test_benchmark_refuses_bad_settings(tmp_path):
    with pytest.raises(AgentError, match=re.escape("paper: expected one of ['bc', 'expert', 'ppo'] or None, got 'gpt'")):
        benchmark("pure_pursuit", tmp_path, paper="gpt", **FAST)
    with pytest.raises(AgentError, match="label 'Pure Pursuit' is a baseline's label"):
        benchmark("follow_the_gap", tmp_path, label="Pure Pursuit", **FAST)
    with pytest.raises(TypeError, match="tables cannot be set"):
        benchmark("pure_pursuit", tmp_path, tables=("timed_trials",), **FAST)


def test_baselines_are_built_in_agents_and_the_expert_has_paper_numbers():
    from f1tenth_h2h.agents import list_agents

    assert set(BASELINES.values()) <= set(list_agents())
    assert set(BASELINE_PAPER_KEYS) <= set(BASELINES)
