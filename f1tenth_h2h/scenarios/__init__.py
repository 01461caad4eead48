"""Head-to-head scenarios: the `Scenario` type, grids, a random sampler and JSON scenario sets."""
from __future__ import annotations

from f1tenth_h2h.scenarios.grids import grid, paper_grid, start_positions, unseen_opponent_grid
from f1tenth_h2h.scenarios.sampler import ScenarioSampler
from f1tenth_h2h.scenarios.scenario import Scenario, initial_frenet
from f1tenth_h2h.scenarios.scenario_set import (
    ScenarioSet,
    list_scenario_sets,
    load_scenario_set,
    save_scenario_set,
)
from f1tenth_h2h.scenarios.schema import LINES

__all__ = [
    "LINES",
    "Scenario",
    "ScenarioSampler",
    "ScenarioSet",
    "grid",
    "initial_frenet",
    "list_scenario_sets",
    "load_scenario_set",
    "paper_grid",
    "save_scenario_set",
    "start_positions",
    "unseen_opponent_grid",
]
