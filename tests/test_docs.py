"""Every README Python block runs as a user runs it: pasted into a fresh file, in a fresh
interpreter, from an empty folder (``python block.py``), not exec'd in this process,
which has imported the package already."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)

CHECKPOINT = "runs/end2race_quick/ppo/gru/policy.ckpt"
"""The recipe's PPO policy, which blocks load; an untrained one stands in for it."""

MY_PKG = '''
class MyAgent:
    """The README's third-party agent: Pure Pursuit speed on a fixed steering angle."""

    def __init__(self, track=None):
        self.track = track

    def reset(self, seed=None):
        pass

    def act(self, obs):
        return (0.0, 2.0)
'''


def prepare(block: str, folder: Path) -> None:
    """What the user has beside the script when the block is run: the recipe's output, their package."""
    if CHECKPOINT in block:
        from f1tenth_h2h.policies.checkpoint import save_policy
        from f1tenth_h2h.policies.network import End2RaceNet, variant_config

        save_policy(folder / CHECKPOINT, End2RaceNet(variant_config("gru")))
    if "my_pkg.agents" in block:
        (folder / "my_pkg").mkdir()
        (folder / "my_pkg" / "__init__.py").write_text("")
        (folder / "my_pkg" / "agents.py").write_text(MY_PKG)


def test_readme_has_python_blocks():
    assert len(BLOCKS) >= 6


SLOW = ("register_agent",)
"""Blocks over a minute (a learned opponent per world on a paper track): run with ``-m slow``."""

PARAMS = [pytest.param(i, marks=([pytest.mark.slow] if any(k in b for k in SLOW) else [])
                       + ([pytest.mark.paper_tracks] if "Austin" in b else []), id=f"block{i}")
          for i, b in enumerate(BLOCKS)]


@pytest.mark.parametrize("index", PARAMS)
def test_readme_block_runs_in_a_fresh_interpreter(index, tmp_path):
    block = BLOCKS[index]
    prepare(block, tmp_path)
    script = tmp_path / f"readme_block{index}.py"
    script.write_text(block)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([sys.executable, script.name], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"README block {index} failed:\n{block}\n--- stderr ---\n{proc.stderr[-3000:]}"
