"""The End2Race racer the recipe trained, shipped with the package: a strong learned agent, no training needed.

``make_agent("end2race")`` drives with the weights in ``f1tenth_h2h/policies/weights/``
(`WEIGHTS`): the final policy of ``python recipes/end2race.py --preset quick`` (the exact
command, seed and its measured tables are in the model card, `MODEL_CARD`). It reads
only the LiDAR scan and its own speed, so it races as ego or as opponent on any track:
a learned opponent for benchmarking third-party agents out of the box. Needs torch
(``pip install -e ".[train]"``).
"""
from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Any

from f1tenth_h2h.errors import AgentError

WEIGHTS_DIR = Path(str(files("f1tenth_h2h.policies") / "weights"))
WEIGHTS = WEIGHTS_DIR / "end2race_quick.ckpt"
"""The shipped End2Race checkpoint (an End2Race ``.ckpt``, loaded with ``weights_only=True``)."""
MODEL_CARD = WEIGHTS_DIR / "MODEL_CARD.md"
"""How the shipped weights were made (command, seed, versions) and what they score."""


def End2RaceAgent(*, device: str = "cpu", speed_scale: float = 1.0, **_: Any) -> Any:
    """The shipped End2Race policy as a batched `LearnedAgent`.

    Args:
        device: torch device.
        speed_scale: multiplies the policy's speed command, so as an opponent it drives
            at the scenario's ``α_opp`` of its own pace, as every grid opponent does
            (1 = as trained). The env passes the scenario's value.
    """
    from f1tenth_h2h.agents.learned import LearnedAgent

    if not WEIGHTS.is_file():
        raise AgentError(f"the shipped End2Race weights are missing ({WEIGHTS}); reinstall f1tenth_h2h, or "
                         "train your own with `python recipes/end2race.py` and use "
                         "make_agent('learned', path='runs/end2race_quick/ppo/gru/policy.ckpt')")
    agent = LearnedAgent(WEIGHTS, device=device, speed_scale=speed_scale)
    agent.name = "end2race"
    return agent
