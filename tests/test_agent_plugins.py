"""Third-party agents load by "module:Class" string and by entry point, with no fork.

The plugin in tests/plugin_pkg is really installed with pip, but into a temporary
``--target`` folder put on ``sys.path``, so the shared interpreter is left untouched.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from f1tenth_h2h.agents import list_agents, make_agent
from f1tenth_h2h.agents.checks import check_agent, corridor_segments, synthetic_observation
from f1tenth_h2h.errors import AgentError

PLUGIN_SRC = Path(__file__).parent / "plugin_pkg"


@pytest.fixture(scope="module")
def installed_plugin(tmp_path_factory):
    """pip-install the plugin into a tmp target dir and put it on sys.path for this module."""
    tmp = tmp_path_factory.mktemp("plugin")
    src, target = tmp / "src", tmp / "site"
    shutil.copytree(PLUGIN_SRC, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    cmd = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
           "--disable-pip-version-check", "-q", "--target", str(target), str(src)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        pytest.fail(f"pip install of the test plugin failed:\n{done.stderr}")
    sys.path.insert(0, str(target))
    yield target
    sys.path.remove(str(target))
    for name in [m for m in sys.modules if m.startswith("h2h_test_plugin")]:
        del sys.modules[name]


def _obs() -> dict:
    return synthetic_observation(corridor_segments(), np.zeros(3), 2.0, 1440)


@pytest.mark.parametrize("spec", ["h2h_test_plugin.agent:ConstantAgent", "my_agent"])
def test_plugin_loads_and_drives(installed_plugin, spec):
    agent = make_agent(spec, track=None, speed_scale=0.5, line="left", seed=3)
    agent.reset(seed=3)
    assert type(agent).__name__ == "ConstantAgent"
    assert tuple(agent.act(_obs())) == (0.05, 1.0)  # speed 2.0 × the passed speed_scale 0.5
    check_agent(spec, n_steps=5, speed_scale=0.5)


def test_entry_point_is_listed(installed_plugin):
    assert "my_agent" in list_agents()
    assert {"pure_pursuit", "follow_the_gap", "learned"} <= set(list_agents())


def test_plugin_not_installed_is_unknown():
    with pytest.raises(AgentError, match="unknown agent 'my_agentt'"):
        make_agent("my_agentt")


def test_plugin_module_that_raises_at_import_is_an_agent_error(tmp_path, monkeypatch):
    (tmp_path / "h2h_broken_plugin.py").write_text("raise RuntimeError('no licence server')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(AgentError, match=r"h2h_broken_plugin.*RuntimeError: no licence server"):
        make_agent("h2h_broken_plugin:Agent")
    sys.modules.pop("h2h_broken_plugin", None)
