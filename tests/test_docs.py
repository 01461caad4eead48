"""The README's offline examples run as written."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
OFFLINE = [b for b in BLOCKS if "procedural:" in b]


def test_readme_has_offline_examples():
    assert len(OFFLINE) >= 2


@pytest.mark.parametrize("block", OFFLINE, ids=[f"block{i}" for i in range(len(OFFLINE))])
def test_readme_example_runs(block):
    exec(compile(block, str(README), "exec"), {})
