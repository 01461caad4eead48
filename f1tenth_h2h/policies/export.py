"""Export an End2Race network to TorchScript or ONNX, for `LearnedAgent` and deployment.

Both formats follow the conventions `f1tenth_h2h.agents.learned` reads, on the flat
observation ``(K, n_beams + 1)`` (ranges in metres, then the speed in m/s):

* recurrent cores (``gru``, ``lstm``, ``transformer``): one control step
  ``(obs, h) -> (action (K, 2), h (K, state_size))`` with the flat state of
  `End2RaceNet` (zeros = episode start). TorchScript: ``forward(obs, h=None)``, plus
  ``initial_state(batch)`` and the integer attributes ``n_beams`` and ``state_size``.
  ONNX: inputs ``obs``, ``h``; outputs ``action``, ``h_out``; dynamic batch dim.
* ``mlp`` (state size 0): stateless, ``forward(obs) -> action``; ONNX input ``obs``,
  output ``action``.

The ONNX graph comes from torch's ``torch.export``-based exporter (needs
``onnxscript``); TorchScript from tracing one step (TorchScript is deprecated in
torch >= 2.9 but still loads everywhere libtorch does). Each export is checked
against the eager network over random sequences before it is written (atomically).

Command line: ``python -m f1tenth_h2h.policies.export policy.ckpt out.onnx`` (or ``out.pt``).
"""
from __future__ import annotations

import contextlib
import copy
import json
import logging
import os
import warnings
from pathlib import Path
from typing import Any, Callable, Iterator, Optional, Tuple

import numpy as np
import torch
from torch import nn

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.errors import PolicyError
from f1tenth_h2h.policies.checkpoint import load_policy
from f1tenth_h2h.policies.network import End2RaceNet

ONNX_INPUTS = ("obs", "h")
ONNX_OUTPUTS = ("action", "h_out")
VERIFY_ATOL = 1e-5
"""Largest allowed |export − eager| over a verification sequence, relative to max(1, |eager|)."""


# ------------------------------------------------------------------ modules that get exported
class _Step(nn.Module):
    """One recurrent control step ``(obs, h) -> (action, h)``."""

    def __init__(self, net: End2RaceNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net.step(obs, h)


class _StatelessStep(nn.Module):
    """One step of a memory-less network ``obs -> action``."""

    def __init__(self, net: End2RaceNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net.step(obs, None)[0]


class _ScriptedPolicy(nn.Module):
    """The scripted shell around a traced step: ``h=None`` start, ``initial_state``, metadata."""

    def __init__(self, step: Any, n_beams: int, state_size: int, config: str) -> None:
        super().__init__()
        self.step = step
        self.n_beams, self.state_size, self.config = n_beams, state_size, config
        self.register_buffer("anchor", torch.zeros(0))  # follows map_location, so new states land on the right device

    @torch.jit.export
    def initial_state(self, batch: int) -> torch.Tensor:
        return torch.zeros(batch, self.state_size, device=self.anchor.device)

    def forward(self, obs: torch.Tensor, h: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, torch.Tensor]:
        if h is None:
            h = torch.zeros(obs.shape[0], self.state_size, dtype=obs.dtype, device=obs.device)
        return self.step(obs, h)


class _ScriptedStateless(nn.Module):
    """The scripted shell around a traced stateless step, with the ``n_beams`` attribute."""

    def __init__(self, step: Any, n_beams: int, config: str) -> None:
        super().__init__()
        self.step = step
        self.n_beams, self.config = n_beams, config

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.step(obs)


# ------------------------------------------------------------------ helpers
def _as_net(net_or_ckpt: End2RaceNet | str | os.PathLike) -> End2RaceNet:
    """A CPU, eval-mode copy of the network (the caller's is left as it was)."""
    if isinstance(net_or_ckpt, End2RaceNet):
        return copy.deepcopy(net_or_ckpt).cpu().float().eval()
    if isinstance(net_or_ckpt, (str, os.PathLike)):
        return load_policy(net_or_ckpt, map_location="cpu")[0]
    raise PolicyError(f"export wants an End2RaceNet or a .ckpt path, got {type(net_or_ckpt).__name__}")


def _example(net: End2RaceNet, batch: int, steps: int, seed: int) -> torch.Tensor:
    """Random flat observations ``(batch, steps, B + 1)``: ranges 0–30 m, speeds 0–10 m/s."""
    g = torch.Generator().manual_seed(seed)
    n = net.config.n_beams
    ranges = torch.rand(batch, steps, n, generator=g) ** 2 * 30.0
    speed = torch.rand(batch, steps, 1, generator=g) * 10.0
    return torch.cat([ranges, speed], dim=-1)


def _verify(net: End2RaceNet, step: Callable[[np.ndarray, np.ndarray | None], tuple], what: str,
            atol: float = VERIFY_ATOL, batch: int = 3, seed: int = 1) -> float:
    """Run ``step`` over a random sequence from the zero state; raise if it strays from ``net``."""
    steps = max(25, net.config.history + 5) if net.config.core == "transformer" else 25
    seq = _example(net, batch, steps, seed)
    with torch.inference_mode():
        want = net(seq)[0].numpy()
    h = np.zeros((batch, net.state_size), np.float32) if net.state_size else None
    got = np.empty_like(want)
    for t in range(steps):
        got[:, t], h = step(seq[:, t].numpy(), h)
    err = float(np.max(np.abs(got - want)))
    scale = max(1.0, float(np.max(np.abs(want))))
    if not err <= atol * scale:
        raise PolicyError(f"{what} differs from the eager network by up to {err:.3g} over {steps} steps "
                          f"(allowed {atol * scale:.3g}); the export is wrong, nothing was written")
    return err


@contextlib.contextmanager
def _quiet_export() -> Iterator[None]:
    """Silence the known, harmless messages of torch's tracer and ONNX exporter (nothing else)."""
    log = logging.getLogger("torch.onnx._internal.exporter._registration")  # "torchvision is not installed"
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", r"`torch\.jit\.\w+` is deprecated", DeprecationWarning)
            # shape checks in End2RaceNet / nn.RNN / attention turn into constants; the export is verified instead
            warnings.filterwarnings("ignore", r"Converting a tensor to a Python boolean", torch.jit.TracerWarning)
            warnings.filterwarnings("ignore", r"_check_is_size will be removed", FutureWarning)
            warnings.filterwarnings("ignore", r"`isinstance\(treespec, LeafSpec\)` is deprecated", FutureWarning)
            warnings.filterwarnings("ignore", r"The tensor attributes self\.net\.core\.rnn\._flat_weights", UserWarning)
            yield
    finally:
        log.setLevel(level)


# ------------------------------------------------------------------ TorchScript
def torchscript_module(net_or_ckpt: End2RaceNet | str | os.PathLike, *, verify: bool = True,
                       atol: float = VERIFY_ATOL) -> torch.jit.ScriptModule:
    """The TorchScript module `export_torchscript` writes (see the module docstring)."""
    net = _as_net(net_or_ckpt)
    config = json.dumps(net.config.to_dict())
    example = _example(net, 2, 1, seed=0)[:, 0]
    with _quiet_export(), torch.no_grad():
        if net.state_size:
            traced = torch.jit.trace(_Step(net), (example, net.initial_state(2)), check_trace=False)
            module = torch.jit.script(_ScriptedPolicy(traced, net.config.n_beams, net.state_size, config))
        else:
            traced = torch.jit.trace(_StatelessStep(net), (example,), check_trace=False)
            module = torch.jit.script(_ScriptedStateless(traced, net.config.n_beams, config))
    module.eval()
    if verify:
        def step(obs: np.ndarray, h: np.ndarray | None) -> tuple:
            with torch.inference_mode():
                if h is None:
                    return module(torch.from_numpy(obs)).numpy(), None
                action, h = module(torch.from_numpy(obs), torch.from_numpy(h))
                return action.numpy(), h.numpy()

        _verify(net, step, f"TorchScript export of the {net.config.core} network", atol)
    return module


def export_torchscript(net_or_ckpt: End2RaceNet | str | os.PathLike, path: str | os.PathLike, *,
                       verify: bool = True, atol: float = VERIFY_ATOL) -> Path:
    """Write the network (or the ``.ckpt`` at that path) as a TorchScript file, atomically.

    Args:
        net_or_ckpt: an `End2RaceNet` (copied to the CPU in eval mode) or a ``.ckpt`` path.
        path: output file (``.pt``/``.ts`` so that `LearnedAgent` recognises it).
        verify: check the module against the eager network over a random 25-step
            sequence first (batch 3, from the zero state).
        atol: allowed max abs action error, relative to ``max(1, |action|)``.

    Raises:
        PolicyError: bad input, or the export does not reproduce the network.
    """
    module = torchscript_module(net_or_ckpt, verify=verify, atol=atol)
    with _quiet_export():
        return atomic_write(path, lambda f: torch.jit.save(module, f))


# ------------------------------------------------------------------ ONNX
def onnx_bytes(net_or_ckpt: End2RaceNet | str | os.PathLike, *, verify: bool = True,
               atol: float = VERIFY_ATOL, opset: int | None = None) -> bytes:
    """The serialised ONNX model `export_onnx` writes (see the module docstring)."""
    try:
        import onnx
        import onnxruntime as ort
    except ImportError as err:
        raise PolicyError(f"ONNX export needs onnx, onnxscript and onnxruntime ({err}); "
                          "pip install -e \".[onnx]\" in the f1tenth_h2h checkout") from err
    net = _as_net(net_or_ckpt)
    example = _example(net, 2, 1, seed=0)[:, 0]
    batch = torch.export.Dim("batch")
    if net.state_size:
        module, args = _Step(net), (example, net.initial_state(2))
        names_in, names_out = list(ONNX_INPUTS), list(ONNX_OUTPUTS)
        dynamic = {"obs": {0: batch}, "h": {0: batch}}
    else:
        module, args = _StatelessStep(net), (example,)
        names_in, names_out = list(ONNX_INPUTS[:1]), list(ONNX_OUTPUTS[:1])
        dynamic = {"obs": {0: batch}}
    try:
        with _quiet_export(), warnings.catch_warnings():
            warnings.filterwarnings("ignore", r"# The axis name: .* will not be used", UserWarning)
            program = torch.onnx.export(module.eval(), args, dynamo=True, dynamic_shapes=dynamic,
                                        input_names=names_in, output_names=names_out,
                                        opset_version=opset, verbose=False, optimize=True)
    except Exception as err:
        raise PolicyError(f"torch.onnx.export failed for the {net.config.core} network: {type(err).__name__}: {err}") from err
    model = program.model_proto
    onnx.helper.set_model_props(model, {"f1tenth_h2h.config": json.dumps(net.config.to_dict()),
                                        "n_beams": str(net.config.n_beams), "state_size": str(net.state_size)})
    data = model.SerializeToString()
    if verify:
        session = ort.InferenceSession(data, providers=["CPUExecutionProvider"])

        def step(obs: np.ndarray, h: np.ndarray | None) -> tuple:
            if h is None:
                return session.run(None, {"obs": obs})[0], None
            action, h = session.run(None, {"obs": obs, "h": h})
            return action, h

        _verify(net, step, f"ONNX export of the {net.config.core} network", atol)
    return data


def export_onnx(net_or_ckpt: End2RaceNet | str | os.PathLike, path: str | os.PathLike, *,
                verify: bool = True, atol: float = VERIFY_ATOL, opset: int | None = None) -> Path:
    """Write the network (or the ``.ckpt`` at that path) as one self-contained ONNX file, atomically.

    Args:
        net_or_ckpt: an `End2RaceNet` (copied to the CPU in eval mode) or a ``.ckpt`` path.
        path: output file (``.onnx``).
        verify: run the graph in onnxruntime against the eager network over a random
            25-step sequence first (batch 3, from the zero state).
        atol: allowed max abs action error, relative to ``max(1, |action|)``.
        opset: ONNX opset (default: the exporter's).

    Raises:
        PolicyError: onnx/onnxscript/onnxruntime missing, the exporter failed, or the
            graph does not reproduce the network.
    """
    data = onnx_bytes(net_or_ckpt, verify=verify, atol=atol, opset=opset)
    return atomic_write(path, lambda f: f.write(data))


def export_policy(net_or_ckpt: End2RaceNet | str | os.PathLike, path: str | os.PathLike, **kwargs: Any) -> Path:
    """`export_onnx` for a ``.onnx`` path, else `export_torchscript`."""
    if Path(path).suffix.lower() == ".onnx":
        return export_onnx(net_or_ckpt, path, **kwargs)
    return export_torchscript(net_or_ckpt, path, **kwargs)


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(description="Export an End2Race .ckpt to TorchScript (.pt) or ONNX (.onnx).")
    parser.add_argument("checkpoint", help="End2Race checkpoint (.ckpt)")
    parser.add_argument("output", nargs="+", help="output files; .onnx = ONNX, anything else = TorchScript")
    args = parser.parse_args(argv)
    for out in args.output:
        print(export_policy(args.checkpoint, out))


if __name__ == "__main__":
    main()
