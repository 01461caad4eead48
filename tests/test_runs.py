"""RunFolder's resume check, config_from_dict and the curve reader shared by the training stages."""
from __future__ import annotations

import pytest

from f1tenth_h2h.errors import DatasetError, TrainingError
from f1tenth_h2h.training.bc import BCConfig
from f1tenth_h2h.training.runs import RunFolder, config_from_dict, read_curve_rows, write_curve


def _diff(old, new):
    return [f"lr: {old['lr']} there vs {new['lr']} now"] if old["lr"] != new["lr"] else []


def test_run_folder_refuses_another_run_and_resumes_its_own(tmp_path):
    folder = RunFolder(tmp_path / "run", {"lr": 0.1}, "run.json", what="a test run with another config",
                       advice="use a new folder", differences=_diff, error=DatasetError)
    assert folder.stored_identity() is None
    folder.check_resume(None)
    folder.write_identity()
    assert folder.stored_identity() == {"lr": 0.1}
    folder.check_resume(folder.stored_identity())  # the same run: no error
    with pytest.raises(DatasetError, match=r"run holds a test run with another config \(lr: 0.2 there vs 0.1 now\); "
                                           "use a new folder"):
        folder.check_resume({"lr": 0.2})


def test_config_from_dict_names_unknown_fields():
    assert config_from_dict(BCConfig, {"epochs": 3}) == BCConfig(epochs=3)
    with pytest.raises(TrainingError, match=r"unknown BCConfig fields \['epoch', 'lrr'\]"):
        config_from_dict(BCConfig, {"epoch": 3, "lrr": 1.0})


def test_read_curve_rows_reads_back_what_write_curve_wrote(tmp_path):
    rows = [{"iteration": 1, "loss": 0.5}, {"iteration": 2, "loss": float("nan")}]
    write_curve(tmp_path / "c.csv", ("iteration", "loss"), rows)
    back = read_curve_rows(tmp_path / "c.csv", {"iteration"})
    assert [r["iteration"] for r in back] == [1, 2] and back[0]["loss"] == 0.5 and back[1]["loss"] != back[1]["loss"]
    assert read_curve_rows(tmp_path / "missing.csv", {"iteration"}) == []
