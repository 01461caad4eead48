"""Drive with an End2Race network: the ``.ckpt`` runner behind ``LearnedAgent("x.ckpt")``.

The runner keeps one flat recurrent state row per world (zeros = episode start, see
`End2RaceNet`), so a batched env steps ``K`` episodes with one call. The state starts
over on `PolicyRunner.reset`, and whenever the batch size changes (a new set of worlds).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from f1tenth_h2h.observations import obs_to_vector
from f1tenth_h2h.errors import AgentError, PolicyError
from f1tenth_h2h.policies.checkpoint import load_policy
from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig


class PolicyRunner:
    """Batched inference with an `End2RaceNet`: observation dicts in, ``(K, 2)`` actions out.

    Args:
        net: the network (put in eval mode; not copied).
        device: torch device to run on (default: where the network's weights are).
        info: what made the network (the checkpoint's ``info``), kept for reference.
    """

    def __init__(self, net: End2RaceNet, device: Any = None, info: dict[str, Any] | None = None) -> None:
        if not isinstance(net, End2RaceNet):
            raise PolicyError(f"PolicyRunner wants an End2RaceNet, got {type(net).__name__}")
        self.device = torch.device(device) if device is not None else next(net.parameters()).device
        self.net = net.to(self.device).eval()
        self.info = dict(info or {})
        self.n_beams = net.config.n_beams
        self.recurrent = net.state_size > 0
        self._state: torch.Tensor | None = None

    def reset(self, worlds: Sequence[int] | np.ndarray | None = None) -> None:
        """Start new episodes: in every world, or only in ``worlds`` (indices or a bool mask)."""
        if worlds is None or self._state is None:
            self._state = None
            return
        worlds = np.asarray(worlds)
        idx = np.flatnonzero(worlds) if worlds.dtype == bool else worlds.astype(np.int64).ravel()
        with torch.inference_mode():
            self._state[torch.as_tensor(idx, device=self.device)] = 0.0

    def act(self, obs: dict) -> np.ndarray:
        """``(K, 2)`` float64 ``(steer [rad], speed [m/s])`` for a batched observation dict."""
        x = np.atleast_2d(obs_to_vector(obs, self.n_beams))
        with torch.inference_mode():
            x = torch.as_tensor(x, device=self.device)
            if self._state is None or self._state.shape[0] != x.shape[0]:
                self._state = self.net.initial_state(x.shape[0], self.device)
            action, self._state = self.net.step(x, self._state)
        return action.cpu().numpy().astype(np.float64)


def load_runner(path: str | os.PathLike, device: Any = "cpu", n_beams: int | None = None,
                expect: str | NetworkConfig | None = None, **_: Any) -> PolicyRunner:
    """A `PolicyRunner` for the ``.ckpt`` at ``path`` (the `LearnedAgent` loader for ``.ckpt``).

    Args:
        path: a checkpoint written by `save_policy`.
        device: torch device.
        n_beams: if given, the beam count the caller feeds; it must match the network's.
        expect: a variant name or config the checkpoint must match (see `load_policy`).
        **_: the other `LearnedAgent` options (``deterministic``, ``algo``), unused: the
            network is deterministic.

    Raises:
        AgentError: the file is not an End2Race checkpoint, holds another architecture
            than ``expect``, or its network reads another number of beams.
    """
    path = Path(path)
    try:
        net, info = load_policy(path, expect=expect, map_location=device)
    except PolicyError as err:
        raise AgentError(f"cannot load End2Race checkpoint {path}: {err}") from err
    if n_beams is not None and int(n_beams) != net.config.n_beams:
        raise AgentError(f"End2Race checkpoint {path} reads {net.config.n_beams} beams; n_beams={n_beams} was asked for")
    return PolicyRunner(net, device=device, info=info)
