"""What every agent is built with: the track and the car's sensing and control rates."""
from __future__ import annotations

from typing import Any


def agent_context(track: Any, sim_config: Any, **extra: Any) -> dict[str, Any]:
    """Constructor arguments `make_agent` passes to every agent of an env or an evaluation.

    ``track``, ``lidar`` (``sim_config.lidar``), ``beam_stride`` and ``control_dt`` of the
    simulator the agent drives in, plus ``extra`` (``line``, ``speed_scale``, ``seed``, ...).
    One helper, so the ego and the opponent of every runner see the same car.
    """
    return dict(track=track, lidar=sim_config.lidar, beam_stride=sim_config.beam_stride,
                control_dt=sim_config.control_dt, **extra)
