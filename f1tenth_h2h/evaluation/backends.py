"""Where evaluation chunks run: in this process, in a local process pool, or as Ray tasks.

Every backend maps one function over a list of argument tuples and yields a
`ChunkOutcome` per call as calls finish, with the result or the exception it raised,
so `evaluate` collects results and failures the same way whichever backend ran them.
The simulator is deterministic given the scenario seeds and each chunk builds its own
worlds, so the records do not depend on the backend or on the number of workers.

Ray is an optional extra (``pip install -e ".[ray]"``). `RayBackend` joins the
cluster at ``address`` (or ``$RAY_ADDRESS``), else reuses a Ray already initialised in
this process, else starts a local one. Each task asks for one CPU and runs numba on one
thread, as a process-pool worker on a one-core share does.
"""
from __future__ import annotations

import traceback
from abc import ABC, abstractmethod
from concurrent.futures import as_completed
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from f1tenth_h2h.errors import EvaluationError  # noqa: F401 (re-exported: raised by evaluate)
from f1tenth_h2h.workers import RAY_INSTALL_HINT, explain_broken_pool, import_ray, init_ray, process_pool  # noqa: F401

BACKENDS = ("local", "process", "ray")


@dataclass
class ChunkOutcome:
    """One finished call: its position in the argument list, and its result or error."""

    index: int
    result: Any = None
    error: BaseException | None = None
    traceback: str = ""


class Backend(ABC):
    """Maps a picklable module-level function over argument tuples."""

    name: str = ""

    @abstractmethod
    def map(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator[ChunkOutcome]:
        """Run ``fn(*args)`` for every tuple; yield outcomes in completion order."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class LocalBackend(Backend):
    """Runs every call in this process, one after another."""

    name = "local"

    def map(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator[ChunkOutcome]:
        for i, args in enumerate(args_list):
            try:
                yield ChunkOutcome(i, fn(*args))
            except Exception as err:  # noqa: BLE001 - reported per chunk by the caller
                yield ChunkOutcome(i, error=err, traceback=traceback.format_exc())


class ProcessBackend(Backend):
    """A pool of ``workers`` spawned processes (`f1tenth_h2h.workers.process_pool`)."""

    name = "process"

    def __init__(self, workers: int = 2) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.workers = workers

    def __repr__(self) -> str:
        return f"ProcessBackend(workers={self.workers})"

    def map(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator[ChunkOutcome]:
        with process_pool(self.workers) as pool:
            futures = {pool.submit(fn, *args): i for i, args in enumerate(args_list)}
            try:
                for fut in as_completed(futures):
                    err = fut.exception()
                    if err is None:
                        yield ChunkOutcome(futures[fut], fut.result())
                    else:  # the worker's traceback travels as the exception's cause
                        err = explain_broken_pool(err)
                        text = "".join(traceback.format_exception(err))
                        yield ChunkOutcome(futures[fut], error=err, traceback=text)
            finally:
                for fut in futures:
                    fut.cancel()


class RayBackend(Backend):
    """Ray remote tasks, one CPU each; the cluster's free CPUs set the parallelism.

    Args:
        address: a Ray cluster to join (``"auto"``, ``"ray://host:10001"``, ...);
            ``None`` uses ``$RAY_ADDRESS``, else an initialised Ray, else starts a local one.
        num_cpus: CPUs Ray reserves per task.
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: float = 1) -> None:
        if not num_cpus > 0:
            raise ValueError(f"num_cpus must be > 0, got {num_cpus!r}")
        self.address = address
        self.num_cpus = num_cpus
        import_ray()  # fail here, with the install hint, not at the first chunk

    def __repr__(self) -> str:
        return f"RayBackend(address={self.address!r}, num_cpus={self.num_cpus})"

    def map(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator[ChunkOutcome]:
        ray = init_ray(self.address)
        remote = ray.remote(num_cpus=self.num_cpus, max_retries=0)(call_single_threaded)
        pending = {remote.remote(fn, args): i for i, args in enumerate(args_list)}
        try:
            while pending:
                [ref], _ = ray.wait(list(pending), num_returns=1)
                i = pending.pop(ref)
                try:
                    yield ChunkOutcome(i, ray.get(ref))
                except ray.exceptions.RayTaskError as err:  # the task raised: keep its own exception
                    cause = getattr(err, "cause", None)
                    yield ChunkOutcome(i, error=cause if isinstance(cause, BaseException) else err, traceback=str(err))
                except ray.exceptions.RayError as err:  # the worker died, or the task could not run
                    yield ChunkOutcome(i, error=err, traceback=str(err))
        finally:
            for ref in pending:
                ray.cancel(ref)


def call_single_threaded(fn: Callable, args: tuple) -> Any:
    """Run ``fn(*args)`` with numba on one thread (a Ray task owns one CPU)."""
    import numba

    numba.set_num_threads(1)
    return fn(*args)


def make_backend(backend: str | Backend | None = None, workers: int = 1) -> Backend:
    """A backend from its name; ``None`` keeps the old rule: 1 worker local, more a process pool.

    ``workers`` sizes the ``"process"`` pool; ``"ray"`` takes its parallelism from the
    cluster (pass a `RayBackend` to choose an address).
    """
    if isinstance(backend, Backend):
        return backend
    if backend is None:
        backend = "local" if workers <= 1 else "process"
    if backend == "local":
        return LocalBackend()
    if backend == "process":
        return ProcessBackend(max(1, int(workers)))
    if backend == "ray":
        return RayBackend()
    raise ValueError(f"backend must be one of {BACKENDS} or a Backend instance, got {backend!r}")
