"""Drive with a trained policy file: an End2Race ``.ckpt``, an SB3 model zip, a TorchScript module, or an ONNX graph.

Policy input conventions (``K`` = batch of worlds):

* **Flat vector** (End2Race checkpoints, TorchScript, ONNX, and SB3 models with a 1-D
  ``Box`` observation space): :func:`~f1tenth_h2h.observations.obs_to_vector`,
  i.e. ``n_beams`` ranges in metres (default 180 = every 8th of 1440) then the own
  speed in m/s, float32 ``(K, n_beams + 1)``. ``n_beams`` is taken from the
  checkpoint's network config, the SB3 observation space, else a TorchScript module's
  integer attribute ``n_beams``, else the ONNX input width, else the ``n_beams``
  argument (default 180).
* **SB3 with a ``Dict`` observation space**: the observation dict's keys named by the
  space, reshaped to the space's shapes.
* **Output**: ``(K, 2)`` = ``(steer [rad], speed [m/s])`` in physical units.

End2Race ``.ckpt`` files (:mod:`f1tenth_h2h.policies.checkpoint`) run the network
eagerly (:class:`~f1tenth_h2h.policies.runner.PolicyRunner`), one state row per world.
:mod:`f1tenth_h2h.policies.export` writes them as TorchScript or ONNX in the
conventions below.

TorchScript modules: ``forward(obs) -> action`` (stateless), or recurrent
``forward(obs, h: Optional[Tensor]) -> Tuple[action, h]`` where ``h = None`` means
the zero initial state; a module may instead export ``initial_state(batch: int)``,
used to make the first ``h``. ONNX graphs: one input (``obs``) or two (``obs``, ``h``;
the state starts at zeros of the input's declared shape, symbolic dims set to ``K``)
and the same outputs. SB3: ``PPO`` by default, ``sb3_contrib.RecurrentPPO`` for
recurrent policies (its LSTM state is kept and ``episode_start`` set after ``reset``).
SB3 zips are read without unpickling unless ``trust=True`` (see `LearnedAgent`).

torch, stable-baselines3 and onnxruntime are imported only when a file is loaded.
"""
from __future__ import annotations

import json
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from f1tenth_h2h.observations import VECTOR_BEAMS, obs_to_vector
from f1tenth_h2h.errors import AgentError

def _need(module: str, what: str, extra: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise AgentError(f"{what} needs {module!r}, which is not installed; "
                         f"pip install {extra} (or pip install -e \".[{'onnx' if 'onnx' in extra else 'train'}]\" in the checkout)") from err


class _SB3Runner:
    """An SB3 (or sb3-contrib) policy; keeps the recurrent state of the last batch size.

    By default the zip is read without unpickling (`f1tenth_h2h.policies.sb3_zip`);
    ``trust=True`` uses SB3's own ``load``, which unpickles and so runs code from the file.
    """

    def __init__(self, path: Path, device: str = "cpu", deterministic: bool = True, algo: Any = None,
                 trust: bool = False, **_: Any):
        _need("stable_baselines3", f"loading SB3 model {path}", "stable-baselines3 sb3-contrib")
        if trust:
            cls = _algo_class(path, algo)
            try:
                self.policy = cls.load(str(path), device=device).policy
            except Exception as err:
                raise AgentError(f"cannot load SB3 model {path} with {cls.__name__}: {err} "
                                 "(pass algo='SAC', 'TD3', … if it is another algorithm)") from err
        else:
            from f1tenth_h2h.policies.sb3_zip import read_sb3_policy

            self.policy = read_sb3_policy(path, device=device)
        self.deterministic = deterministic
        self.recurrent = _is_recurrent(type(self.policy))
        space = self.policy.observation_space
        self._keys = list(space.spaces) if hasattr(space, "spaces") else None
        if self._keys is None and len(space.shape) != 1:
            raise AgentError(f"SB3 model {path}: observation space {space} is neither a flat Box nor a Dict")
        self.reset()

    def reset(self) -> None:
        self._state = None
        self._start: np.ndarray | None = None

    def _inputs(self, obs: dict) -> Any:
        space = self.policy.observation_space
        if self._keys is None:
            return obs_to_vector(obs, space.shape[0] - 1)
        k = len(obs["scan"])
        try:
            return {key: np.asarray(obs[key], dtype=np.float32).reshape((k,) + space[key].shape) for key in self._keys}
        except KeyError as err:
            raise AgentError(f"SB3 model wants observation key {err.args[0]!r}; the env gives {sorted(obs)}") from err

    def act(self, obs: dict) -> np.ndarray:
        x = self._inputs(obs)
        if not self.recurrent:
            action, _ = self.policy.predict(x, deterministic=self.deterministic)
            return np.asarray(action, dtype=np.float64).reshape(-1, 2)
        k = len(obs["scan"])
        if self._start is None or len(self._start) != k:
            self._state, self._start = None, np.ones(k, dtype=bool)
        action, self._state = self.policy.predict(
            x, state=self._state, episode_start=self._start, deterministic=self.deterministic
        )
        self._start = np.zeros(k, dtype=bool)
        return np.asarray(action, dtype=np.float64).reshape(-1, 2)


def _is_recurrent(policy_class: Any) -> bool:
    """Whether ``policy_class`` is an sb3-contrib recurrent policy (False if sb3-contrib is missing)."""
    try:
        from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
    except ImportError:
        return False
    return isinstance(policy_class, type) and issubclass(policy_class, RecurrentActorCriticPolicy)


def _algo_class(path: Path, algo: Any) -> type:
    """The algorithm class to load a trusted ``path`` with: ``algo`` if given, else from its policy class.

    Only for ``trust=True``: it unpickles the policy class stored in the file.
    """
    import stable_baselines3 as sb3

    if isinstance(algo, type):
        return algo
    if isinstance(algo, str):
        cls = getattr(sb3, algo, None)
        if cls is None:
            cls = getattr(_need("sb3_contrib", f"SB3 algorithm {algo!r}", "sb3-contrib"), algo, None)
        if not isinstance(cls, type):
            raise AgentError(f"unknown SB3 algorithm {algo!r}")
        return cls
    from stable_baselines3.common.save_util import json_to_data

    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as err:
        raise AgentError(f"{path} is not an SB3 model zip: {err}") from err
    policy_class = json_to_data(json.dumps({"policy_class": data.get("policy_class")})).get("policy_class")
    if _is_recurrent(policy_class):
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    if isinstance(policy_class, type) and issubclass(policy_class, SACPolicy):
        return sb3.SAC
    if isinstance(policy_class, type) and issubclass(policy_class, TD3Policy):
        return sb3.TD3
    return sb3.PPO


class _TorchScriptRunner:
    """A TorchScript module on the flat vector; optionally recurrent (see module docstring)."""

    def __init__(self, path: Path, device: str = "cpu", n_beams: int | None = None, **_: Any):
        torch = _need("torch", f"loading TorchScript model {path}", "torch")
        try:
            with warnings.catch_warnings():  # torch >= 2.9 deprecates TorchScript; it still loads
                warnings.simplefilter("ignore", DeprecationWarning)
                self.module = torch.jit.load(str(path), map_location=device)
        except Exception as err:
            raise AgentError(f"cannot load {path} as TorchScript (torch.jit.load): {err}") from err
        self.module.eval()
        self.torch, self.device = torch, device
        n_args = len(self.module.forward.schema.arguments) - 1  # minus self
        if n_args not in (1, 2):
            raise AgentError(f"TorchScript model {path}: forward takes {n_args} inputs; expected (obs) or (obs, h)")
        self.recurrent = n_args == 2
        self.n_beams = n_beams or int(getattr(self.module, "n_beams", VECTOR_BEAMS))
        self.reset()

    def reset(self) -> None:
        self._h: Any = None
        self._k: int | None = None

    def act(self, obs: dict) -> np.ndarray:
        torch = self.torch
        x = torch.as_tensor(obs_to_vector(obs, self.n_beams), device=self.device)
        with torch.inference_mode():
            if not self.recurrent:
                out = self.module(x)
            else:
                if self._k != len(x):
                    self._k = len(x)
                    self._h = self.module.initial_state(len(x)) if hasattr(self.module, "initial_state") else None
                out, self._h = self.module(x, self._h)
        return out.detach().cpu().numpy().astype(np.float64).reshape(-1, 2)


class _OnnxRunner:
    """An ONNX graph run with onnxruntime on the flat vector."""

    def __init__(self, path: Path, n_beams: int | None = None, **_: Any):
        ort = _need("onnxruntime", f"loading ONNX model {path}", "onnxruntime")
        try:
            self.session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as err:
            raise AgentError(f"cannot load ONNX model {path}: {err}") from err
        self.inputs = self.session.get_inputs()
        if len(self.inputs) not in (1, 2):
            raise AgentError(f"ONNX model {path} has {len(self.inputs)} inputs; expected (obs) or (obs, h)")
        self.recurrent = len(self.inputs) == 2
        width = self.inputs[0].shape[-1]
        self.n_beams = n_beams or (width - 1 if isinstance(width, int) else VECTOR_BEAMS)
        self.reset()

    def reset(self) -> None:
        self._h: np.ndarray | None = None
        self._k: int | None = None

    def act(self, obs: dict) -> np.ndarray:
        x = obs_to_vector(obs, self.n_beams)
        feed = {self.inputs[0].name: x}
        if len(self.inputs) == 2:
            k = len(x)
            if self._k != k:
                self._k = k
                shape = [d if isinstance(d, int) else k for d in self.inputs[1].shape]
                self._h = np.zeros(shape, dtype=np.float32)
            feed[self.inputs[1].name] = self._h
        outputs = self.session.run(None, feed)
        if len(self.inputs) == 2:
            self._h = outputs[1]
        return np.asarray(outputs[0], dtype=np.float64).reshape(-1, 2)


def _checkpoint_runner(path: Path, **kwargs: Any) -> Any:
    """An End2Race ``.ckpt`` (imports torch only now)."""
    _need("torch", f"loading End2Race checkpoint {path}", "torch")
    from f1tenth_h2h.policies.runner import load_runner

    return load_runner(path, **kwargs)


_BUILTIN = {".zip": _SB3Runner, ".onnx": _OnnxRunner, ".ckpt": _checkpoint_runner}
_TORCHSCRIPT_SUFFIXES = (".pt", ".pth", ".ts", ".jit", ".torchscript")


class LearnedAgent:
    """An agent driven by a trained policy file (see the module docstring for conventions).

    Args:
        path: ``.ckpt`` (End2Race checkpoint), ``.zip`` (SB3), ``.onnx``, or a
            TorchScript file (``.pt``, ``.ts``, ``.jit``, …).
        device: torch device for checkpoints, SB3 and TorchScript.
        deterministic: SB3 only: the distribution's mode instead of a sample.
        algo: SB3 with ``trust=True`` only: algorithm name or class when it is not
            PPO/RecurrentPPO/SAC/TD3.
        n_beams: override the number of beams in the flat vector.
        trust: SB3 only. ``False`` (default): read the zip without unpickling (the End2Race,
            PPO ``MlpPolicy`` and RecurrentPPO ``MlpLstmPolicy`` policies with JSON
            ``policy_kwargs``); a zip that cannot be read so raises `AgentError` saying why.
            ``True``: SB3's own loader, which runs Python code stored in the file; only
            for files you trust.
        speed_scale: multiplies the policy's speed command, so as a grid opponent it drives
            at the scenario's ``α_opp`` of its own pace, as every grid opponent does (the
            env passes the scenario's value; 1 = as trained).

    Every other format is read without unpickling: ``.ckpt`` with
    ``torch.load(weights_only=True)``, TorchScript with ``torch.jit.load``, ONNX with onnxruntime.
    """

    batched = True

    def __init__(self, path: str | Path, *, device: str = "cpu", deterministic: bool = True,
                 algo: Any = None, n_beams: int | None = None, trust: bool = False,
                 speed_scale: float = 1.0) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise AgentError(f"LearnedAgent: policy file {self.path} does not exist")
        if isinstance(speed_scale, bool) or not (isinstance(speed_scale, (int, float)) and 0.0 < speed_scale <= 1.5):
            raise AgentError(f"LearnedAgent: speed_scale must be in (0, 1.5], got {speed_scale!r}")
        self.speed_scale = float(speed_scale)
        suffix = self.path.suffix.lower()
        self.name = f"LearnedAgent({self.path.name})"
        if not isinstance(trust, bool):
            raise AgentError(f"LearnedAgent: trust must be True or False, got {trust!r}")
        kwargs = dict(device=device, deterministic=deterministic, algo=algo, n_beams=n_beams, trust=trust)
        if suffix in _BUILTIN:
            self.runner = _BUILTIN[suffix](self.path, **kwargs)
        elif suffix in _TORCHSCRIPT_SUFFIXES:
            self.runner = _TorchScriptRunner(self.path, **kwargs)
        else:
            known = sorted({*_BUILTIN, *_TORCHSCRIPT_SUFFIXES})
            raise AgentError(f"LearnedAgent: cannot tell the format of {self.path}; known suffixes: {', '.join(known)}")

    @property
    def recurrent(self) -> bool:
        """Whether the policy keeps state between steps (then one instance serves one set of episodes)."""
        return bool(getattr(self.runner, "recurrent", False))

    def reset(self, seed: int | None = None) -> None:
        """Clear the recurrent state (the next step is an episode start)."""
        self.runner.reset()

    def act_batch(self, obs: dict) -> np.ndarray:
        """``(K, 2)`` actions for a batched observation; state is kept per world between calls."""
        actions = self.runner.act(obs)
        if self.speed_scale == 1.0:
            return actions
        actions = np.array(actions, dtype=np.float64)
        actions[:, 1] *= self.speed_scale
        return actions  # act goes through act_batch, so one car is scaled too

    def act(self, obs: dict) -> np.ndarray:
        """``(steer, speed)`` for one car."""
        return self.act_batch({key: np.asarray(value)[None] for key, value in obs.items()})[0]
