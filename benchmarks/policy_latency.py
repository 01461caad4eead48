"""End2Race policy latency: per-step inference time, batch 1, one CPU thread.

Usage::

    .venv/bin/python benchmarks/policy_latency.py [--checkpoint policy.ckpt] [--steps 2000] [--all]

Times one control step (flat observation in, action and new recurrent state out) for
eager torch (``End2RaceNet.step`` under ``torch.inference_mode``), the TorchScript
export and the ONNX export run in onnxruntime (``intra_op_num_threads=1``), after a
warm-up. Each step feeds the state of the previous one, as a driving policy does; the
observation-dict → vector conversion is not included (it is the same for all three).
Default network: a freshly initialised paper GRU (850,556 parameters); ``--all`` adds
the ablation cores. The last row per network, one float32 matrix-vector product
with as many weights as the network, is the memory-bound floor of this machine.
Target (issue): median ≤ 0.2 ms per step (wall clock). Wall
times include whatever else the machine runs; the thread-CPU columns do not (the
cost on an idle core, less cache effects): on a shared machine read those and medians.
"""
from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from f1tenth_h2h.policies.checkpoint import load_policy
from f1tenth_h2h.policies.export import export_onnx, export_torchscript
from f1tenth_h2h.policies.network import End2RaceNet, count_parameters, variant_config

TARGET_MS = 0.2


def _time_steps(step: Callable[[np.ndarray], None], obs: np.ndarray, steps: int,
                warmup: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-call wall and thread-CPU times (ms) of ``step(obs[i])`` after ``warmup`` untimed calls.

    With one intra-op thread torch and onnxruntime compute on the calling thread, so its
    CPU time is the step's cost without the time other processes held the core.
    """
    for i in range(warmup):
        step(obs[i % len(obs)])
    wall, cpu = np.empty(steps), np.empty(steps)
    for i in range(steps):
        t, c = time.perf_counter_ns(), time.thread_time_ns()
        step(obs[i % len(obs)])
        cpu[i], wall[i] = time.thread_time_ns() - c, time.perf_counter_ns() - t
    return wall * 1e-6, cpu * 1e-6


def _runners(net: End2RaceNet, folder: Path) -> dict[str, Callable[[np.ndarray], None]]:
    """One stateful ``step(obs (1, B+1) float32)`` per backend."""
    import onnxruntime as ort

    runners: dict[str, Callable[[np.ndarray], None]] = {}
    state = {"eager": net.initial_state(1), "torchscript": net.initial_state(1),
             "onnx": np.zeros((1, net.state_size), np.float32)}

    def eager(x: np.ndarray) -> None:
        with torch.inference_mode():
            _, state["eager"] = net.step(torch.from_numpy(x), state["eager"])

    ts = torch.jit.load(str(export_torchscript(net, folder / "policy.pt")))

    def torchscript(x: np.ndarray) -> None:
        with torch.inference_mode():
            if net.state_size:
                _, state["torchscript"] = ts(torch.from_numpy(x), state["torchscript"])
            else:
                ts(torch.from_numpy(x))

    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    session = ort.InferenceSession(str(export_onnx(net, folder / "policy.onnx")), options,
                                   providers=["CPUExecutionProvider"])

    def onnx(x: np.ndarray) -> None:
        if net.state_size:
            state["onnx"] = session.run(None, {"obs": x, "h": state["onnx"]})[1]
        else:
            session.run(None, {"obs": x})

    runners.update(eager=eager, torchscript=torchscript, onnx=onnx)
    # what this machine needs just to stream every weight once (batch 1 is memory-bound): the floor
    width = 630
    weights = torch.rand(-(-count_parameters(net) // width), width)
    vector = torch.rand(width)
    runners["floor: one matvec over all weights"] = lambda x: torch.mv(weights, vector)
    return runners


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="End2Race .ckpt to time (default: a freshly initialised paper network)")
    parser.add_argument("--steps", type=int, default=2000, help="timed steps per backend")
    parser.add_argument("--warmup", type=int, default=200, help="untimed steps before timing")
    parser.add_argument("--all", action="store_true", help="also time the lstm, mlp and transformer variants")
    args = parser.parse_args()

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    if args.checkpoint is not None:
        nets = {args.checkpoint.name: load_policy(args.checkpoint)[0]}
    else:
        torch.manual_seed(0)
        names = ("gru", "lstm", "mlp", "transformer") if args.all else ("gru",)
        nets = {name: End2RaceNet(variant_config(name)).eval() for name in names}

    import onnxruntime

    print(f"torch {torch.__version__}, onnxruntime {onnxruntime.__version__}, {platform.processor() or platform.machine()}, "
          f"1 thread, batch 1, {args.steps} steps after {args.warmup} warm-up (wall clock; shared machine: noisy)")
    print(f"| network | parameters | backend | median ms | p90 ms | median CPU ms | p90 CPU ms | median ≤ {TARGET_MS} ms |")
    print("|---|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for name, net in nets.items():
        n = net.config.n_beams
        obs = np.concatenate([rng.uniform(0.2, 12.0, (256, 1, n)), rng.uniform(0.0, 8.0, (256, 1, 1))], -1).astype(np.float32)
        with tempfile.TemporaryDirectory() as folder:
            for backend, step in _runners(net, Path(folder)).items():
                wall, cpu = _time_steps(step, obs, args.steps, args.warmup)
                median, p90 = np.median(wall), np.percentile(wall, 90)
                print(f"| {name} | {count_parameters(net):,} | {backend} | {median:.4f} | {p90:.4f} | "
                      f"{np.median(cpu):.4f} | {np.percentile(cpu, 90):.4f} | {'yes' if median <= TARGET_MS else 'no'} |",
                      flush=True)


if __name__ == "__main__":
    main()
