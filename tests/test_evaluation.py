"""Evaluation API: head-to-head runs, metrics, timed trials, episode export."""
from __future__ import annotations

import csv
import time

import numpy as np
import pytest

from f1tenth_h2h.evaluation import aggregate, evaluate, run_episode, timed_trial, trajectory_figure
from f1tenth_h2h.evaluation.metrics import markdown_table
from f1tenth_h2h.scenarios import Scenario

TRACK = "procedural:3"


def scenarios(n: int = 4, duration: float = 1.5, **kw):
    return [Scenario(track=TRACK, s0=10.0 * i, delta_s0=3.0, r_opp=("left", "center", "right")[i % 3],
                     alpha_opp=0.4, duration=duration, seed=i, scenario_id=f"t/{i}", **kw) for i in range(n)]


def test_aggregate_known_answer():
    recs = [dict(outcome=o, mean_speed=s, peak_lat_acc=a, collision_kind=k)
            for o, s, a, k in [("overtake", 6.0, 5.0, None), ("follow", 4.0, 3.0, None),
                               ("collision", 5.0, 9.0, "car"), ("opponent_fault", 1.0, 1.0, None)]]
    agg = aggregate(recs)
    assert agg["episodes"] == 3 and agg["opponent_faults"] == 1
    assert agg["safety_pct"] == pytest.approx(200 / 3)
    assert agg["overtake_pct"] == pytest.approx(100 / 3)
    assert agg["mean_speed"] == pytest.approx(5.0) and agg["peak_lat_acc_max"] == 9.0
    assert agg["car_collisions"] == 1
    assert "| 3 |" in markdown_table([agg], ["episodes"])


def test_evaluate_pure_pursuit_records_and_csv(tmp_path):
    res = evaluate("pure_pursuit", scenarios(), workers=1, batch_size=3, progress=False)
    assert [r["scenario_id"] for r in res.records] == ["t/0", "t/1", "t/2", "t/3"]
    for r in res.records:
        assert r["outcome"] in ("overtake", "follow", "collision")
        assert r["progress"] > 0 and r["mean_speed"] > 0
    # a full-speed ego against a 40 % opponent 3 m ahead gains on it
    assert all(r["gap"] > -3.0 for r in res.records if r["outcome"] != "collision")
    path = res.to_csv(tmp_path / "out" / "records.csv")
    rows = list(csv.DictReader(open(path)))
    assert len(rows) == 4 and rows[0]["scenario_id"] == "t/0"
    assert set(res.summary) >= {"safety_pct", "overtake_pct", "follow_pct", "mean_speed", "peak_lat_acc_max"}


def test_evaluate_in_parallel_workers_matches_serial():
    a = evaluate("pure_pursuit", scenarios(4), workers=1, batch_size=2, progress=False)
    b = evaluate("pure_pursuit", scenarios(4), workers=2, batch_size=2, progress=False)
    assert a.records == b.records


class _MisbehavesAfter:
    """An opponent that drives for ``steps`` steps, then calls ``misbehave`` at every step."""

    steps = 3

    def __init__(self):
        self.n = 0

    def reset(self, seed=None):
        self.n = 0

    def act(self, obs):
        self.n += 1
        if self.n > self.steps:
            self.misbehave()
        return (0.0, 1.0)


class Exploding(_MisbehavesAfter):
    """An opponent that raises after a few steps."""

    def misbehave(self):
        raise RuntimeError("sensor fusion exploded")


class Sleepy(_MisbehavesAfter):
    """An opponent whose steps after the first take 0.3 s."""

    steps = 1

    def misbehave(self):
        time.sleep(0.3)


class Hanging(_MisbehavesAfter):
    """An opponent whose second step does not return within a test."""

    steps = 1

    def misbehave(self):
        time.sleep(600)


def test_faulty_opponent_does_not_kill_the_run():
    from f1tenth_h2h.agents.registry import register_agent

    register_agent("exploding_test_agent", Exploding, overwrite=True)
    scs = scenarios(2) + scenarios(1, opponent="exploding_test_agent")
    res = evaluate("pure_pursuit", scs, workers=1, progress=False)
    outcomes = [r["outcome"] for r in res.records]
    assert outcomes[2] == "opponent_fault" and "exploded" in res.records[2]["opponent_fault"]
    assert all(o != "opponent_fault" for o in outcomes[:2])
    assert res.summary["opponent_faults"] == 1 and res.summary["episodes"] == 2


def test_timed_trial_pure_pursuit_laps_a_procedural_track():
    out = timed_trial("pure_pursuit", TRACK, max_time=60.0)
    assert out["completed"] and not out["crashed"]
    assert 0 < out["lap_time"] < 60 and out["mean_speed"] > 3.0
    # lap time is consistent with the mean speed over the lap length (±5 %)
    from f1tenth_h2h.track.lookup import load_track

    length = load_track(TRACK).length
    assert out["lap_time"] * out["mean_speed"] == pytest.approx(length, rel=0.05)


def test_timed_trial_reports_a_crash():
    from f1tenth_h2h.agents.registry import register_agent

    class Straight:
        def reset(self, seed=None):
            pass

        def act(self, obs):
            return (0.0, 5.0)

    register_agent("straight_test_agent", Straight, overwrite=True)
    out = timed_trial("straight_test_agent", TRACK, max_time=30.0)
    assert out["crashed"] and not out["completed"] and np.isnan(out["lap_time"])


def test_episode_export_gif_and_figure(tmp_path):
    from f1tenth_h2h.envs.rendering import save_animation

    ep = run_episode("pure_pursuit", scenarios(1, duration=0.5)[0], render=True, frame_every=5)
    assert ep["ego"].shape[1] == 7 and len(ep["ego"]) == len(ep["opponent"]) == 21
    gif = save_animation(ep["frames"], tmp_path / "ep.gif", fps=10)
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == len(ep["frames"])
    fig_path = tmp_path / "fig.png"
    trajectory_figure(ep["track"], ep["ego"], ep["opponent"], fig_path, title="test")
    assert fig_path.stat().st_size > 1000


class Unbuildable:
    """An opponent whose constructor raises."""

    def __init__(self):
        raise RuntimeError("licence check failed")

    def reset(self, seed=None):
        pass

    def act(self, obs):
        return (0.0, 1.0)


@pytest.mark.parametrize("workers", [1, 2])
def test_opponent_that_cannot_be_built_faults_only_its_own_scenarios(workers):
    innocent = scenarios(3)
    spec = f"{__name__}:Unbuildable"  # a spawned worker imports it by name, too
    scs = innocent[:1] + scenarios(1, opponent=spec) + innocent[1:]
    res = evaluate("pure_pursuit", scs, workers=workers, batch_size=4, progress=False)  # one chunk
    alone = evaluate("pure_pursuit", innocent, workers=1, batch_size=4, progress=False)
    assert [r["scenario_id"] for r in res.records] == ["t/0", "t/0", "t/1", "t/2"]
    broken = res.records[1]
    assert broken["outcome"] == "opponent_fault" and broken["steps"] == 1
    assert broken["opponent_fault"].startswith(f"opponent agent {spec!r} could not be built")
    assert "RuntimeError: licence check failed" in broken["opponent_fault"]
    assert [res.records[i] for i in (0, 2, 3)] == alone.records


def test_slow_opponent_step_ends_its_episode_as_a_timeout():
    innocent = scenarios(2)
    scs = innocent[:1] + scenarios(1, opponent=f"{__name__}:Sleepy") + innocent[1:]
    res = evaluate("pure_pursuit", scs, batch_size=3, progress=False, opponent_step_timeout=0.1)
    slow = res.records[1]
    assert slow["outcome"] == "opponent_fault" and slow["steps"] == 2  # the first (warm-up) call is not timed
    assert slow["opponent_fault"].startswith("timeout: opponent agent Sleepy took 0.3")
    assert slow["opponent_fault"].endswith("s for one step; the limit is 0.1 s")
    assert [res.records[i] for i in (0, 2)] == evaluate("pure_pursuit", innocent, batch_size=3, progress=False).records
    with pytest.raises(Exception, match=r"opponent_step_timeout must be a positive number of seconds or None, got 0"):
        evaluate("pure_pursuit", innocent, progress=False, opponent_step_timeout=0)


class Grumpy:
    """An ego that fails mid-run with a two-line message."""

    def reset(self, seed=None):
        pass

    def act(self, obs):
        raise ValueError("wheel odometry lost\nsee the driver log for details")


def test_failed_chunks_report_the_first_line_of_the_real_error():
    import re

    from f1tenth_h2h.errors import EvaluationError

    with pytest.raises(EvaluationError, match=re.escape("First error: ValueError: wheel odometry lost.")) as info:
        evaluate(Grumpy, scenarios(2), workers=1, progress=False)
    assert "driver log" not in str(info.value)


def test_unbuildable_agents_fail_before_any_chunk_runs(capsys):
    from f1tenth_h2h.errors import AgentError

    with pytest.raises(AgentError, match="unknown agent 'pure_persuit'. Did you mean 'pure_pursuit'"):
        evaluate("pure_persuit", scenarios(2), workers=2)
    with pytest.raises(AgentError, match="unknown agent 'no_such_opponent'"):
        evaluate("pure_pursuit", scenarios(1, opponent="no_such_opponent"), workers=1)
    with pytest.raises(AgentError, match="unknown agent 'gapfollow'"):
        evaluate("pure_pursuit", scenarios(1), workers=1, opponent="gapfollow")
    assert "%|" not in capsys.readouterr().err  # no progress bar was drawn


def test_opponent_override_replaces_every_scenarios_opponent():
    from f1tenth_h2h.evaluation.head_to_head import agent_label
    from f1tenth_h2h.evaluation.report import AgentSpec

    own = evaluate("pure_pursuit", scenarios(2), workers=1, progress=False)
    ftg = evaluate("pure_pursuit", scenarios(2), workers=1, progress=False, opponent="follow_the_gap")
    assert [r["opponent"] for r in ftg.records] == ["follow_the_gap"] * 2 and ftg.opponents == ["follow_the_gap"]
    assert [r["opponent_progress"] for r in ftg.records] != [r["opponent_progress"] for r in own.records]
    # opponent_kwargs win over the scenario's speed scale
    slow = evaluate("pure_pursuit", scenarios(2), workers=1, progress=False, opponent="pure_pursuit",
                    opponent_kwargs={"speed_scale": 0.1})
    assert all(s["opponent_mean_speed"] < o["opponent_mean_speed"] for s, o in zip(slow.records, own.records))
    assert agent_label(AgentSpec("learned", {"path": "runs/x/policy.ckpt"})) == "policy.ckpt"
    assert agent_label("pkg.mod:Agent") == "Agent" and agent_label(Grumpy) == "Grumpy"


def test_summary_table_has_units_and_names_the_opponent():
    res = evaluate("pure_pursuit", scenarios(2), workers=1, progress=False)
    header = res.summary_markdown().splitlines()[0]
    assert header.startswith("| opponent | scenarios | safety [%] | overtake [%]")
    assert "mean speed [m/s]" in header and "peak lat. acc. [m/s²]" in header
    assert res.summary_markdown().splitlines()[2].startswith("| pure_pursuit | 2 |")


def test_records_csv_has_the_usual_file_mode(tmp_path):
    import os

    from f1tenth_h2h.evaluation.metrics import write_csv

    umask = os.umask(0)
    os.umask(umask)
    path = write_csv([{"a": 1}], tmp_path / "r.csv")
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask and path.read_text().splitlines() == ["a", "1"]
