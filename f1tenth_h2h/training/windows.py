"""Truncated backpropagation through time for BC: episodes cut into short windows with a burn-in.

A GRU on a CPU runs its time steps one after another, so a batch of 8 whole 320-step
episodes keeps the matrix products 8 rows tall. Cutting the episodes into ``chunk``-step
windows and training 4× as many of them side by side gives the same steps per optimiser
step at about twice the throughput. Each window starts from the recurrent state its
episode had there, approximated by running the ``burn_in`` steps before it without
gradients (R2D2's burn-in); a window at an episode's start begins from the zero state, as
the policy does when it races. Every real step is in the loss of exactly one window.
"""
from __future__ import annotations

import numpy as np
import torch

from f1tenth_h2h.policies.network import End2RaceNet


def episode_windows(lengths: np.ndarray, rows: np.ndarray, chunk: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(row, start)`` of every window of the episodes ``rows``, in a seeded random order.

    Args:
        lengths: real steps of each episode row (its mask's count).
        rows: the episode rows to cut.
        chunk: steps per window (the last window of an episode may be shorter).
        seed: the shuffle's seed (a new one each epoch).
    """
    rows = np.asarray(rows, dtype=np.int64)
    counts = -(-np.asarray(lengths, dtype=np.int64)[rows] // chunk)  # ceil: windows per episode
    win_rows = np.repeat(rows, counts)
    starts = chunk * (np.arange(len(win_rows)) - np.repeat(np.cumsum(counts) - counts, counts))
    order = np.random.default_rng([seed, 0xC4]).permutation(len(win_rows))
    return win_rows[order], starts[order]


def gather_windows(arrays: tuple[torch.Tensor, ...], rows: np.ndarray, starts: np.ndarray, chunk: int,
                   burn_in: int, device: torch.device) -> tuple[torch.Tensor, ...]:
    """One batch of windows: ``(burn (B, burn_in, D), x (B, chunk, D), y, mask, at_start (B,))``.

    ``burn`` holds the ``burn_in`` inputs before each window (repeats of step 0 where the
    window starts its episode: ``at_start`` says which, and their state is reset to zeros).
    """
    x, y, m = arrays
    t_max = x.shape[1]
    r = torch.from_numpy(rows)[:, None]
    t = torch.from_numpy(starts)[:, None] + torch.arange(-burn_in, chunk)[None]
    inside = t < t_max
    t = t.clamp(0, t_max - 1)
    xs, ys = x[r, t], y[r, t[:, burn_in:]]
    ms = m[r, t[:, burn_in:]] * inside[:, burn_in:].to(m.dtype)
    at_start = torch.from_numpy(starts == 0)
    return (xs[:, :burn_in].to(device), xs[:, burn_in:].to(device), ys.to(device), ms.to(device),
            at_start.to(device))


def window_forward(net: End2RaceNet, burn: torch.Tensor, x: torch.Tensor, at_start: torch.Tensor) -> torch.Tensor:
    """The network's core features on the windows ``x`` (its head turns them into actions), each from
    its burnt-in state (zeros at an episode start)."""
    state = None
    if burn.shape[1] > 0:
        with torch.no_grad():
            _, state = net.features(burn)
        state = torch.where(at_start[:, None], torch.zeros_like(state), state)
    features, _ = net.features(x, state)
    return features
