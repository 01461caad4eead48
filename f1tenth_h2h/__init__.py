"""f1tenth_h2h: head-to-head F1TENTH racing.

A fast batched simulator, PettingZoo / gymnasium / Stable-Baselines3 environments,
scenario sets, pluggable opponents, and the End2Race training recipe.

Heavy submodules (numba kernels, torch) load on first use, so ``import f1tenth_h2h``
stays cheap.
"""
from __future__ import annotations

from f1tenth_h2h._lazy import lazy_attributes

__version__ = "0.1.0"

_LAZY = {
    "load_track": "f1tenth_h2h.track.lookup",
    "list_tracks": "f1tenth_h2h.track.lookup",
    "Track": "f1tenth_h2h.track.track",
    "Simulator": "f1tenth_h2h.sim.simulator",
    "SimConfig": "f1tenth_h2h.sim.simulator",
    "Scenario": "f1tenth_h2h.scenarios",
    "load_scenario_set": "f1tenth_h2h.scenarios",
    "parallel_env": "f1tenth_h2h.envs",
    "make_agent": "f1tenth_h2h.agents",
    "evaluate": "f1tenth_h2h.evaluation",
}

__all__ = ["__version__", *_LAZY]


def _register_gymnasium_env() -> None:
    """Register ``f1tenth_h2h/H2H-v0`` by string, so nothing heavy is imported here."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    if "f1tenth_h2h/H2H-v0" not in gymnasium.registry:
        gymnasium.register(id="f1tenth_h2h/H2H-v0", entry_point="f1tenth_h2h.envs.single:H2HEnv")


_register_gymnasium_env()


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY)
