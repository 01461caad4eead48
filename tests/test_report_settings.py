"""ReportSettings: the one settings object of comparison_tables / ablation_table, and where AgentSpec lives."""
from __future__ import annotations

import pytest

from f1tenth_h2h.evaluation.cells import ReportSettings
from f1tenth_h2h.evaluation.report import ablation_table, comparison_tables


def test_keywords_replace_the_fields_of_the_settings_given():
    base = ReportSettings(limit=3, workers=1, timed_kwargs={"max_time": 5.0})
    merged = ReportSettings.coerce(base, {"seed": 7}, "comparison_tables")
    assert (merged.limit, merged.workers, merged.seed, merged.timed_kwargs) == (3, 1, 7, {"max_time": 5.0})
    assert ReportSettings.coerce(None, {}, "x") == ReportSettings()
    assert ReportSettings.coerce(base, {}, "x") is base


def test_bad_settings_are_refused_naming_the_argument(tmp_path):
    with pytest.raises(TypeError, match=r"comparison_tables\(\) got unexpected keyword arguments \['wokers'\]"):
        comparison_tables({"PP": "pure_pursuit"}, tmp_path, wokers=1)
    with pytest.raises(ValueError, match="workers: expected an integer >= 1, got 0"):
        ablation_table({"PP": "pure_pursuit"}, tmp_path, workers=0)
    with pytest.raises(ValueError, match=r"limit: expected an integer >= 0 \(0 = every scenario\), got -1"):
        ReportSettings(limit=-1)
    with pytest.raises(TypeError, match="expected a ReportSettings, got dict"):
        ReportSettings.coerce({"limit": 1}, {}, "ablation_table")


def test_agent_spec_lives_with_the_agents_and_stays_importable_from_the_report():
    from f1tenth_h2h.agents.spec import AgentSpec
    from f1tenth_h2h.evaluation import report

    assert report.AgentSpec is AgentSpec and AgentSpec.__module__ == "f1tenth_h2h.agents.spec"
