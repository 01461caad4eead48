"""Action limits and the physical constants every layer shares (SPEC §1).

One definition for the track's speed profiles, the simulator, the scenario grids, envs and
agents; this module imports nothing of the package, so the lowest layer (``track``) can use it.
"""
from __future__ import annotations

import numpy as np

STEER_LIMIT = 0.4189
"""Steering-angle command limit, rad (the car's steering lock)."""
SPEED_MIN = -5.0
"""Lowest speed command, m/s (reverse)."""
SPEED_MAX = 17.9
"""Highest speed command, m/s (the real car's top speed)."""
MU = 1.0489
"""Tyre–road friction coefficient of the F1TENTH gym car (`VehicleParams.mu`, the speed profiles' μ)."""
G = 9.81
"""Gravity, m/s² (the gym's value)."""
PAPER_V_MAX = 7.5
"""The paper's top speed, m/s: the cap of the reference lines' speed profiles, ``v_max`` of
the lattice cost, and the Follow-the-Gap opponent's cap in the paper's scenario grids."""
ACTION_LOW = np.array([-STEER_LIMIT, SPEED_MIN])
ACTION_HIGH = np.array([STEER_LIMIT, SPEED_MAX])
