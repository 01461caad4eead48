"""Action limits exposed to agents (SPEC §1): one definition for the simulator, envs and agents."""
from __future__ import annotations

import numpy as np

STEER_LIMIT = 0.4189
"""Steering-angle command limit, rad (the car's steering lock)."""
SPEED_MIN = -5.0
"""Lowest speed command, m/s (reverse)."""
SPEED_MAX = 17.9
"""Highest speed command, m/s (the real car's top speed)."""
ACTION_LOW = np.array([-STEER_LIMIT, SPEED_MIN])
ACTION_HIGH = np.array([STEER_LIMIT, SPEED_MAX])
