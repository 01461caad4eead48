"""The shipped racer: `make_agent("end2race")` loads the package's weights and drives as its model card says."""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from f1tenth_h2h.agents import make_agent  # noqa: E402
from f1tenth_h2h.agents.end2race import MODEL_CARD, WEIGHTS  # noqa: E402
from f1tenth_h2h.errors import AgentError  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))
import ship_racer  # noqa: E402


def _card_outcomes() -> list[dict]:
    text = MODEL_CARD.read_text()
    return json.loads(re.search(r"```json\n(.*?)\n```", text, re.S).group(1))


def test_weights_and_card_ship_in_the_package():
    assert WEIGHTS.is_file() and WEIGHTS.stat().st_size < 5e6
    text = MODEL_CARD.read_text()
    assert "made by: `" in text and "recipes/end2race.py --preset quick" in text and "sha256" in text
    import hashlib

    assert hashlib.sha256(WEIGHTS.read_bytes()).hexdigest() in text


def test_shipped_weights_reproduce_the_card_on_its_check_subset():
    got = ship_racer.check_outcomes(WEIGHTS)
    want = _card_outcomes()
    assert [g["scenario_id"] for g in got] == [w["scenario_id"] for w in want]
    agree = sum(g["outcome"] == w["outcome"] for g, w in zip(got, want))
    assert agree >= len(want) - 1, (got, want)  # one borderline episode may flip on another CPU
    np.testing.assert_allclose([g["gap"] for g in got], [w["gap"] for w in want], atol=0.5)


def test_end2race_drives_as_ego_and_honours_speed_scale():
    from f1tenth_h2h.sim.simulator import SimConfig

    cfg = SimConfig()
    obs = {"scan": np.full((2, 1440), 3.0, np.float32), "speed": np.array([[5.0], [5.0]], np.float32),
           "pose": np.zeros((2, 3), np.float32)}
    fast = make_agent("end2race", lidar=cfg.lidar, beam_stride=1)
    slow = make_agent("end2race", lidar=cfg.lidar, beam_stride=1, speed_scale=0.5)
    a, b = fast.act_batch(obs), slow.act_batch(obs)
    assert a.shape == (2, 2) and np.isfinite(a).all()
    np.testing.assert_allclose(b[:, 1], 0.5 * a[:, 1], rtol=1e-5)
    with pytest.raises(AgentError, match="speed_scale"):
        make_agent("end2race", speed_scale=0.0)
