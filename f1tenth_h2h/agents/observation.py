"""The observation helpers under the name agents (and plugins written for them) import.

They are defined in `f1tenth_h2h.observations`, the one home that agents, policies and
envs share; see there for the observation dict's keys, shapes and units.
"""
from __future__ import annotations

from f1tenth_h2h.observations import (  # noqa: F401 (re-exported)
    OBS_KEYS,
    VECTOR_BEAMS,
    beam_angles,
    obs_to_vector,
    reduce_beams,
    scan_angles,
)
