"""An SB3 `VecEnv` whose worlds are split over shards, each a batched `H2HVecEnv` elsewhere.

`H2HVecEnv` already advances all its worlds in one simulator call, so one process is
the unit of scale on a machine; sharding adds processes (``backend="process"``:
spawned workers over pipes, like SB3's `SubprocVecEnv` but one batched env per worker)
or Ray actors (``backend="ray"``: beyond one machine). ``backend="local"`` keeps the
shards in this process, for debugging.

What is identical to what: for the same arguments and seed, every backend gives
bit-identical observations, rewards, dones and infos, because shard ``j`` is exactly
``H2HVecEnv(track, sizes[j], shard_scenarios(...)[j], seed=seed + j)`` wherever it
runs. It is *not* the same as one `H2HVecEnv` of ``n_envs`` worlds: each shard cycles
its own share of the scenarios and draws its own noise seeds.
"""
from __future__ import annotations

import multiprocessing
import os
import traceback
import warnings
from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from f1tenth_h2h.errors import ShardError, SimulationError
from f1tenth_h2h.workers import init_ray  # the one place that knows how to join Ray

SHARD_BACKENDS = ("process", "ray", "local")


def shard_sizes(n_envs: int, n_shards: int) -> list[int]:
    """Worlds per shard: as equal as possible, the first shards one larger."""
    return [n_envs // n_shards + (j < n_envs % n_shards) for j in range(n_shards)]


def shard_scenarios(scenarios: Sequence | None, sizes: Sequence[int]) -> list[list | None]:
    """Split a scenario list so the shards together hand out the whole list once per round.

    Scenario ``i`` goes to the shard holding world ``i mod n_envs``, which is the world a
    single `H2HVecEnv` would start it in; a list shorter than ``n_envs`` is repeated as a
    single env repeats it, so no shard is left empty. ``None`` (random scenarios) stays
    ``None`` for every shard.
    """
    if scenarios is None:
        return [None] * len(sizes)
    if hasattr(scenarios, "s0"):  # one scenario
        scenarios = [scenarios]
    scenarios = list(scenarios)
    if not scenarios:
        raise ValueError("scenarios is empty; pass None for random scenarios")
    n = sum(sizes)
    owner = np.repeat(np.arange(len(sizes)), sizes)  # world -> shard
    out: list[list] = [[] for _ in sizes]
    for i in range(max(len(scenarios), n)):
        out[owner[i % n]].append(scenarios[i % len(scenarios)])
    return out


class _Shard:
    """One shard's `H2HVecEnv` and the calls the parent makes on it (same code everywhere)."""

    def __init__(self, env_kwargs: dict[str, Any], threads: int | None, scenario_set: Any = None) -> None:
        from f1tenth_h2h.envs.vec_env import H2HVecEnv

        if threads:
            import numba

            numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
        self.env = H2HVecEnv(**env_kwargs)
        if scenario_set is not None:  # the split lost the ScenarioSet; check its lap lengths here
            scenario_set.check_track_lengths({self.env.track.name: self.env.track.length})

    def spaces(self):
        return self.env.observation_space, self.env.action_space

    def reset(self, seed: int | None):
        if seed is not None:
            self.env.seed(seed)
        return self.env.reset(), list(self.env.reset_infos)

    def step(self, actions: np.ndarray):
        obs, rew, dones, infos = self.env.step(actions)
        return obs, rew, dones, infos, {int(i): self.env.reset_infos[i] for i in np.flatnonzero(dones)}

    def get_attr(self, name: str, indices: list[int]):
        return self.env.get_attr(name, indices)

    def set_attr(self, name: str, value: Any, indices: list[int]):
        return self.env.set_attr(name, value, indices)

    def env_method(self, name: str, args: tuple, kwargs: dict, indices: list[int]):
        return self.env.env_method(name, *args, indices=indices, **kwargs)

    def env_is_wrapped(self, wrapper_class, indices: list[int]):
        return self.env.env_is_wrapped(wrapper_class, indices)

    def close(self) -> None:
        self.env.close()


def _shard_worker(conn, env_kwargs: dict, threads: int, scenario_set: Any) -> None:
    """A worker process: build the shard, then answer ``(method, args)`` until "close"."""
    try:
        shard = _Shard(env_kwargs, threads, scenario_set)
        conn.send(("ok", None))
    except Exception:  # noqa: BLE001 - sent to the parent, which raises it with the shard named
        conn.send(("error", traceback.format_exc()))
        conn.close()
        return
    while True:
        try:
            method, args = conn.recv()
        except (EOFError, KeyboardInterrupt):
            break
        try:
            conn.send(("ok", getattr(shard, method)(*args)))
        except Exception:  # noqa: BLE001
            conn.send(("error", traceback.format_exc()))
        if method == "close":
            break
    conn.close()


class _Handle:
    """The parent's end of one shard: `post` a call, then `result` collects it."""

    def __init__(self, index: int, worlds: range) -> None:
        self.index = index
        self.worlds = worlds

    def error(self, method: str, text: str) -> ShardError:
        last = (text.strip().splitlines() or ["?"])[-1]
        return ShardError(
            f"shard {self.index} (worlds {self.worlds.start}..{self.worlds.stop - 1}) failed in {method}: "
            f"{last}\n--- shard traceback ---\n{text}"
        )


class _LocalHandle(_Handle):
    def __init__(self, index, worlds, env_kwargs, threads, scenario_set) -> None:
        super().__init__(index, worlds)
        self._reply: tuple = ("ok", None, "__init__")
        try:
            self.shard = _Shard(env_kwargs, None, scenario_set)
        except Exception:  # noqa: BLE001
            raise self.error("__init__", traceback.format_exc()) from None

    def post(self, method: str, *args) -> None:
        try:
            self._reply = ("ok", getattr(self.shard, method)(*args), method)
        except Exception:  # noqa: BLE001
            self._reply = ("error", traceback.format_exc(), method)

    def result(self) -> Any:
        status, payload, method = self._reply
        if status == "error":
            raise self.error(method, payload)
        return payload

    def close(self) -> None:
        self.shard.close()


class _ProcessHandle(_Handle):
    def __init__(self, index, worlds, env_kwargs, threads, scenario_set) -> None:
        super().__init__(index, worlds)
        ctx = multiprocessing.get_context("spawn")  # never fork: numba's OpenMP layer aborts
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_shard_worker, args=(child, env_kwargs, threads, scenario_set),
                                   daemon=True, name=f"ShardedVecEnv-shard-{index}")
        self.process.start()
        child.close()
        self._method = "__init__"  # the worker's first message answers its construction

    def post(self, method: str, *args) -> None:
        self._method = method
        try:
            self.conn.send((method, args))
        except (BrokenPipeError, OSError):
            pass  # the worker is gone; result() says so

    def result(self) -> Any:
        try:
            status, payload = self.conn.recv()
        except (EOFError, OSError):
            self.process.join(timeout=1.0)
            raise self.error(self._method, f"the worker process exited (exit code {self.process.exitcode})") from None
        if status == "error":
            raise self.error(self._method, payload)
        return payload

    def close(self) -> None:
        if self.process.is_alive():
            try:
                self.post("close")
                self.result()
            except ShardError:
                pass
            self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=1.0)
        self.conn.close()


class _RayHandle(_Handle):
    def __init__(self, index, worlds, env_kwargs, threads, scenario_set, actor_class) -> None:
        super().__init__(index, worlds)
        self.actor = actor_class.remote(env_kwargs, 1, scenario_set)  # one CPU, one numba thread
        self._ref = self.actor.spaces.remote()  # surfaces a construction error at the first result()
        self._method = "__init__"

    def post(self, method: str, *args) -> None:
        self._method = method
        self._ref = getattr(self.actor, method).remote(*args)

    def result(self) -> Any:
        import ray

        try:
            out = ray.get(self._ref)
        except ray.exceptions.RayError as err:
            raise self.error(self._method, str(err)) from None
        return None if self._method == "__init__" else out

    def close(self) -> None:
        import ray

        try:
            ray.get(self.actor.close.remote(), timeout=10)
        except Exception:  # noqa: BLE001 - closing: the actor may be dead already
            pass
        ray.kill(self.actor)


class ShardedVecEnv(VecEnv):
    """``n_envs`` head-to-head worlds over ``n_shards`` batched `H2HVecEnv` shards.

    Args:
        track: track name (or `Track`) for every shard.
        n_envs: worlds in total; shard ``j`` holds ``shard_sizes(n_envs, n_shards)[j]``
            consecutive worlds.
        scenarios: a `ScenarioSet` / list split by `shard_scenarios` (together the
            shards cover the list once per ``n_envs`` resets), or ``None`` for random ones.
        n_shards: number of shards (worker processes or Ray actors).
        backend: ``"process"`` (spawned workers, numba threads = cores // n_shards),
            ``"ray"`` (actors of one CPU each; `ray.init` at ``ray_address`` /
            ``$RAY_ADDRESS``, an initialised Ray, or a new local one) or ``"local"``.
        seed: shard ``j`` is seeded with ``seed + j`` (also by `seed`).
        ray_address: the Ray cluster to join (``backend="ray"`` only).
        **env_kwargs: passed to every `H2HVecEnv` (``view``, ``beam_stride``, ``shuffle``,
            ``sim_config``, ``reward``; ``params`` of shape ``(n_envs, 2, P)`` is split).

    Observations, rewards, dones and infos are the shards' concatenated in world order.
    A worker's exception is raised here as `ShardError` naming the shard; after one the
    env's state is undefined, so close it. Process shards are spawned, so a script that
    makes one needs the usual ``if __name__ == "__main__":`` guard. Local shards share
    this process's numba threads.
    """

    def __init__(
        self,
        track: Any = "procedural:0",
        n_envs: int = 16,
        scenarios: Any = None,
        *,
        n_shards: int = 2,
        backend: str = "process",
        seed: int | None = None,
        ray_address: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        if backend not in SHARD_BACKENDS:
            raise ValueError(f"backend must be one of {SHARD_BACKENDS}, got {backend!r}")
        if isinstance(n_shards, bool) or not isinstance(n_shards, int) or not 1 <= n_shards <= n_envs:
            raise ValueError(f"n_shards must be an integer in [1, n_envs={n_envs}], got {n_shards!r}")
        self.backend = backend
        self.n_shards = n_shards
        self.sizes = shard_sizes(n_envs, n_shards)
        bounds = np.concatenate([[0], np.cumsum(self.sizes)])
        self.shard_worlds = [range(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        self._owner = np.repeat(np.arange(n_shards), self.sizes)
        self._pending_seed: int | None = None
        self._waiting = False
        self.closed = False
        scenario_set = scenarios if hasattr(scenarios, "check_track_lengths") else None
        parts = shard_scenarios(scenarios, self.sizes)
        params = env_kwargs.pop("params", None)
        threads = max(1, (os.cpu_count() or 1) // n_shards)
        actor_class = _ray_shard_class(ray_address, n_shards) if backend == "ray" else None
        self._handles: list[_Handle] = []
        try:
            for j, worlds in enumerate(self.shard_worlds):
                kwargs = dict(env_kwargs, track=track, n_envs=len(worlds), scenarios=parts[j],
                              seed=None if seed is None else seed + j, params=_split_params(params, n_envs, worlds))
                if backend == "process":
                    self._handles.append(_ProcessHandle(j, worlds, kwargs, threads, scenario_set))
                elif backend == "ray":
                    self._handles.append(_RayHandle(j, worlds, kwargs, 1, scenario_set, actor_class))
                else:
                    self._handles.append(_LocalHandle(j, worlds, kwargs, None, scenario_set))
            self._collect()  # every shard built?
            spaces = self._call("spaces", [()] * n_shards)
        except BaseException:
            self.close()
            raise
        super().__init__(n_envs, *spaces[0])

    # ------------------------------------------------------------------ API
    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next `reset`: shard ``j`` gets ``seed + j``."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._pending_seed = int(seed)
        return [int(seed) + int(j) for j in self._owner]

    def reset(self):
        seed, self._pending_seed = self._pending_seed, None
        out = self._call("reset", [(None if seed is None else seed + j,) for j in range(self.n_shards)])
        self.reset_infos = [info for _, infos in out for info in infos]
        self._reset_seeds()
        self._reset_options()
        return _concat([obs for obs, _ in out])

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2) = (steer, speed) per env, got {actions.shape}")
        if not np.all(np.isfinite(actions)):
            i, k = np.argwhere(~np.isfinite(actions))[0]
            raise SimulationError(f"non-finite action: env {i}, {('steer', 'speed')[k]} = {actions[i, k]}")
        for h in self._handles:
            h.post("step", actions[h.worlds.start:h.worlds.stop])
        self._waiting = True

    def step_wait(self):
        self._waiting = False
        out = self._collect()
        infos: list[dict] = []
        for h, (_, _, _, shard_infos, reset_infos) in zip(self._handles, out):
            infos += shard_infos
            for i, info in reset_infos.items():
                self.reset_infos[h.worlds.start + i] = info
        obs = _concat([o[0] for o in out])
        rewards = np.concatenate([o[1] for o in out])
        dones = np.concatenate([o[2] for o in out])
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Shut every shard's worker down (idempotent)."""
        if self.closed:
            return
        if self._waiting:
            try:
                self._collect()
            except ShardError:
                pass
        for h in getattr(self, "_handles", []):
            h.close()
        self.closed = True

    # --------------------------------------------------- attribute plumbing
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return self._per_world("get_attr", (attr_name,), indices)

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._per_world("set_attr", (attr_name, value), indices)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return self._per_world("env_method", (method_name, method_args, method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return self._per_world("env_is_wrapped", (wrapper_class,), indices)

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

    # ---------------------------------------------------------------- internals
    def _collect(self, shards: list[int] | None = None) -> list:
        """Pending results of the given shards (default all); the first failure is raised after all are read."""
        results, first = [], None
        for j in range(self.n_shards) if shards is None else shards:
            try:
                results.append(self._handles[j].result())
            except ShardError as err:
                first = first or err
                results.append(None)
        if first is not None:
            raise first
        return results

    def _call(self, method: str, per_shard_args: list[tuple]) -> list:
        for h, args in zip(self._handles, per_shard_args):
            h.post(method, *args)
        return self._collect()

    def _per_world(self, method: str, args: tuple, indices) -> list:
        """Call ``method`` on the shards owning ``indices``; results in the order asked."""
        idx = list(self._get_indices(indices))
        wanted = sorted({int(self._owner[i]) for i in idx})
        for j in wanted:
            h = self._handles[j]
            h.post(method, *args, [i - h.worlds.start for i in idx if self._owner[i] == j])
        per_shard = dict(zip(wanted, self._collect(wanted)))
        cursor = {j: iter(per_shard[j] or []) for j in wanted}
        return [next(cursor[int(self._owner[i])], None) for i in idx]


def _concat(parts: list):
    """Concatenate batched observations (arrays or dicts of arrays) along worlds."""
    if isinstance(parts[0], dict):
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return np.concatenate(parts)


def _split_params(params: Any, n_envs: int, worlds: range) -> Any:
    """Per-world ``(n_envs, 2, P)`` parameters split by shard; anything else is shared."""
    if isinstance(params, np.ndarray) and params.ndim == 3 and params.shape[0] == n_envs:
        return params[worlds.start:worlds.stop]
    return params


def _ray_shard_class(address: str | None, n_shards: int):
    """The Ray actor class for shards, after connecting to Ray."""
    ray = init_ray(address)
    _warn_if_short_of_cpus(n_shards)
    return ray.remote(num_cpus=1, max_restarts=0)(_Shard)


def _warn_if_short_of_cpus(n_shards: int) -> None:
    import ray

    cpus = ray.cluster_resources().get("CPU", 0)
    if n_shards > cpus:
        warnings.warn(f"{n_shards} Ray shards need one CPU each but the cluster has {cpus:g}; "
                      "the extra actors wait until CPUs free up", stacklevel=3)
