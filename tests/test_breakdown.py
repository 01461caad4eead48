"""The failure breakdown: known records land in the right cell and phase."""
from f1tenth_h2h.evaluation.breakdown import PHASES, breakdown, breakdown_markdown, collision_phase


def _rec(outcome="collision", kind="car", gap=0.0, time=3.0, r_opp="center", alpha=0.8):
    return {"outcome": outcome, "collision_kind": kind if outcome == "collision" else None, "gap": gap,
            "time": time, "r_opp": r_opp, "alpha_opp": alpha}


def test_collision_phases_from_known_records():
    assert collision_phase(_rec(outcome="overtake", gap=2.0)) is None
    assert collision_phase(_rec(time=0.5)) == "first_second"
    assert collision_phase(_rec(kind="wall", time=4.0)) == "wall"
    assert collision_phase(_rec(gap=-2.0)) == "behind"
    assert collision_phase(_rec(gap=0.2)) == "alongside"
    assert collision_phase(_rec(gap=-0.3)) == "alongside"
    assert collision_phase(_rec(gap=1.0)) == "ahead"
    assert collision_phase(_rec(kind="diverged", time=0.1)) == "diverged"


def test_breakdown_counts_per_cell_and_total():
    recs = [_rec(outcome="overtake", gap=3.0), _rec(gap=0.1), _rec(outcome="follow", gap=-1.0, r_opp="left", alpha=0.4),
            _rec(kind="wall", r_opp="left", alpha=0.4), {**_rec(), "outcome": "opponent_fault"}]
    rows = breakdown(recs)
    cells = {(r["r_opp"], r["alpha_opp"]): r for r in rows}
    center = cells["center", 0.8]
    assert center["episodes"] == 2 and center["alongside"] == 1
    assert center["safety_pct"] == 50.0 and center["overtake_pct"] == 50.0
    left = cells["left", 0.4]
    assert left["wall"] == 1 and left["safety_pct"] == 50.0 and left["overtake_pct"] == 0.0
    total = cells["all", "all"]
    assert total["episodes"] == 4 and sum(total[p] for p in PHASES) == 2
    md = breakdown_markdown(recs)
    assert md.count("\n") == 2 + len(rows) and "| center | 0.8 | 2 | 50.0 | 50.0 |" in md


def test_breakdown_report_reads_the_records_csvs(tmp_path):
    from f1tenth_h2h.evaluation.breakdown import write_breakdown_report
    from f1tenth_h2h.evaluation.metrics import write_csv

    write_csv([_rec(gap=0.1), _rec(outcome="overtake", gap=2.0), _rec(kind="wall", time=0.4)],
              tmp_path / "records" / "bc" / "austin_grid.csv")
    path = write_breakdown_report(tmp_path / "records", tmp_path / "breakdown.md")
    text = path.read_text()
    assert "## bc: austin_grid" in text
    # parsed back from strings: one alongside, one first-second collision, 1 of 3 safe
    assert "| center | 0.8 | 3 | 33.3 | 33.3 | 1 | 0 | 0 | 1 | 0 | 0 |" in text


def test_cells_below_names_the_cells_a_policy_loses_against_its_baseline():
    from f1tenth_h2h.evaluation.breakdown import cells_below

    ppo = [_rec(outcome="overtake", gap=3.0), _rec(outcome="follow", gap=-2.0),  # center 0.8: 100 % safe, 50 % passes
           _rec(gap=0.1, r_opp="left", alpha=0.4), _rec(outcome="overtake", gap=3.0, r_opp="left", alpha=0.4),
           _rec(outcome="overtake", gap=3.0, r_opp="right", alpha=0.6)]  # a cell the baseline lacks
    bc = [_rec(outcome="overtake", gap=3.0), _rec(outcome="overtake", gap=3.0),  # center 0.8: 100 / 100
          _rec(outcome="overtake", gap=3.0, r_opp="left", alpha=0.4), _rec(outcome="follow", r_opp="left", alpha=0.4)]
    safety = cells_below(ppo, bc)
    assert [(r["r_opp"], r["alpha_opp"]) for r in safety] == [("left", 0.4)]
    assert safety[0]["safety_pct"] == 50.0 and safety[0]["baseline_safety_pct"] == 100.0
    assert safety[0]["difference"] == -50.0 and safety[0]["episodes"] == 2
    passes = cells_below(ppo, bc, "overtake_pct")
    assert [(r["r_opp"], r["alpha_opp"], r["difference"]) for r in passes] == [("center", 0.8, -50.0)]
    assert cells_below(bc, bc) == [] and cells_below(bc, bc, "overtake_pct") == []
