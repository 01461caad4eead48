"""Left-right mirror images of demonstrations: the same driving on the mirrored track.

Austin, the only training track, turns mostly left: 4.5 % of its length curves left more
sharply than 0.3 1/m, 1.3 % right, and its sharpest right-hander (0.70 1/m) is far gentler
than Hockenheim's hairpin (1.2 1/m), where a quick BC student can crash its timed lap
(docs/results.md). The single-track model is symmetric and the LiDAR sits on the car's
axis, so a demonstration reflected about the car's heading (the scan reversed, the
steering negated, the other car on the other side) is a demonstration too.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import torch

from f1tenth_h2h.errors import TrainingError


def mirror_beam_order(n_beams: int) -> np.ndarray:
    """Where each beam of a mirrored scan comes from, for a full-circle scan whose beam ``i``
    looks at ``-π + i·2π/n`` (the simulator's ``circle`` layout): ``i -> (n - i) mod n``."""
    if isinstance(n_beams, bool) or not isinstance(n_beams, int) or n_beams < 1:
        raise TrainingError(f"mirror_beam_order needs a positive number of beams, got {n_beams!r}")
    return (-np.arange(n_beams)) % n_beams


def check_mirrorable(sim_config: Mapping[str, Any]) -> None:
    """Raise `TrainingError` unless demonstrations recorded with ``sim_config`` (a dataset's
    ``config["sim_config"]``) can be mirrored: a full-circle ``circle`` scan, kept every
    ``beam_stride``-th beam with the stride dividing the beam count."""
    lidar = dict(sim_config.get("lidar", {}))
    stride = int(sim_config.get("beam_stride", 1))
    n, fov, layout = lidar.get("n_beams"), lidar.get("fov"), lidar.get("layout", "circle")
    if layout != "circle" or fov is None or not math.isclose(float(fov), 2 * math.pi, rel_tol=1e-9):
        raise TrainingError("BCConfig.mirror needs demonstrations with a full-circle LiDAR in the 'circle' "
                            f"layout; these were recorded with layout={layout!r}, fov={fov!r}")
    if not isinstance(n, int) or n % stride:
        raise TrainingError(f"BCConfig.mirror: a beam stride of {stride} does not divide the {n} beams, "
                            "so the kept beams are not symmetric about the heading")


def mirror_inputs(x: torch.Tensor, flip: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    """``x`` (``(B, T, n_beams + 1)``: the ranges, then the speed) with the sequences where
    ``flip`` (``(B,)`` bools) is true reflected about the car's heading; ``order`` is
    `mirror_beam_order` of the ranges. Each sequence is mirrored whole: a recurrent network
    must see one consistent track."""
    if not bool(flip.any()):
        return x
    n = order.numel()
    x = x.clone()
    x[flip, :, :n] = x[flip][:, :, order]
    return x


def mirror_targets(y: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
    """``y`` (``(B, T, 2)``: steer, speed; or ``(B, T, 3)`` with the near car's side) with the
    steering, and the side, of the sequences where ``flip`` is true negated."""
    if not bool(flip.any()):
        return y
    y = y.clone()
    y[flip, :, 0] = -y[flip, :, 0]
    if y.shape[-1] > 2:
        y[flip, :, 2] = -y[flip, :, 2]
    return y
