"""The registry (make_agent, register_agent) and check_agent on every built-in agent."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
from agent_helpers import Scripted, agent_obs

from f1tenth_h2h.agents import make_agent, register_agent
from f1tenth_h2h.agents.checks import check_agent
from f1tenth_h2h.agents.follow_the_gap import FollowTheGap
from f1tenth_h2h.agents.pure_pursuit import PurePursuit
from f1tenth_h2h.errors import AgentError
from f1tenth_h2h.track import load_track


class _Lidar:
    n_beams, fov, layout = 1440, 2 * math.pi, "circle"


def test_make_agent_builtins_pass_only_accepted_context(circle):
    context = dict(track=None, lidar=_Lidar(), control_dt=0.025, line="left", speed_scale=0.5, seed=1)
    ftg = make_agent("follow_the_gap", **context)
    assert isinstance(ftg, FollowTheGap) and ftg.speed_scale == 0.5
    pp = make_agent("pure_pursuit", **{**context, "reference": circle})
    assert isinstance(pp, PurePursuit) and pp.speed_scale == 0.5
    assert make_agent(ftg) is ftg
    assert isinstance(make_agent(FollowTheGap, speed_cap=2.0), FollowTheGap)
    assert isinstance(make_agent("f1tenth_h2h.agents.follow_the_gap:FollowTheGap"), FollowTheGap)


def test_make_agent_errors():
    with pytest.raises(AgentError, match=re.escape("unknown agent 'follow_the_gapp'. Did you mean 'follow_the_gap'?")):
        make_agent("follow_the_gapp")
    with pytest.raises(AgentError, match="cannot import module 'no_such_pkg.mod'") as info:
        make_agent("no_such_pkg.mod:Agent")
    assert isinstance(info.value.__cause__, ImportError)
    with pytest.raises(AgentError, match="has no attribute 'Nope'"):
        make_agent("f1tenth_h2h.agents.base:Nope")
    with pytest.raises(AgentError, match="lacks reset"):
        make_agent(dict)
    with pytest.raises(AgentError, match="PurePursuit needs a track"):
        make_agent("pure_pursuit")


def test_register_agent():
    register_agent("test_constant", lambda speed_scale=1.0: Scripted([(0.0, 2.0 * speed_scale)]))
    assert make_agent("test_constant", speed_scale=0.5, track=None).act(agent_obs(180)) == (0.0, 1.0)
    with pytest.raises(AgentError, match="already registered"):
        register_agent("test_constant", dict)


def test_check_agent_accepts_builtins_and_catches_bad_agents(circle):
    check_agent("follow_the_gap", n_steps=20)
    check_agent("pure_pursuit", n_steps=20, reference=circle)
    with pytest.raises(AgentError, match=r"agent Scripted with 1440 beams \(step 2\) returned steer=nan"):
        check_agent(Scripted([(0.0, 1.0), (0.0, 1.0), (float("nan"), 1.0)]), n_steps=5)

    class Noisy:
        def reset(self, seed=None):
            pass

        def act(self, obs):
            return (float(np.random.uniform(-0.1, 0.1)), 1.0)

    with pytest.raises(AgentError, match="not deterministic under seed 0"):
        check_agent(Noisy(), n_steps=5)


def test_check_agent_on_a_track_uses_its_walls():
    track = load_track("procedural:0")
    check_agent("pure_pursuit", n_steps=10, track=track, line="left", speed_scale=0.8)
    check_agent("follow_the_gap", n_steps=10, track=track)


def test_check_agent_accepts_the_lattice_planner(circle):
    check_agent("lattice", n_steps=10, reference=circle)
    track = load_track("procedural:0")
    check_agent("lattice", n_steps=10, track=track, keep_pace=0.7, side_bias=0.01)
    check_agent("lattice", n_steps=10, track=track, clearance=0.4, car_clearance=0.6)


def test_check_agent_accepts_learned_agents():
    pytest.importorskip("torch")
    from f1tenth_h2h.agents.end2race import WEIGHTS

    check_agent("learned", n_steps=10, path=WEIGHTS)
    check_agent("end2race", n_steps=10)
