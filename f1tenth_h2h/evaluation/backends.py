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

import multiprocessing
import os
import pickle
import time
import traceback
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait
from typing import Any, Callable, Iterator, Sequence

from f1tenth_h2h.agents.base import set_call_clock
from f1tenth_h2h.errors import EvaluationError, F1TenthH2HError, WorkerError  # noqa: F401 (re-exported: raised by evaluate)
from f1tenth_h2h.workers import (  # noqa: F401
    MAIN_GUARD_HINT, RAY_INSTALL_HINT, import_ray, init_ray, process_pool, share_cores)

BACKENDS = ("local", "process", "ray")


@dataclass
class ChunkOutcome:
    """One finished call: its position in the argument list, and its result or error."""

    index: int
    result: Any = None
    error: BaseException | None = None
    traceback: str = ""


class WorkerTimeout(F1TenthH2HError):
    """A process-backend worker was killed: an opponent call in it ran past ``stuck_after`` seconds."""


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
    """A pool of ``workers`` spawned processes, each with its share of the cores for numba.

    Args:
        workers: processes.
        stuck_after: seconds an opponent call may run before its worker is killed (the call
            cannot be interrupted in the worker); that call's chunk yields a `WorkerTimeout`
            and a fresh worker takes the remaining chunks. ``None`` = never kill.
            `evaluate` sets it from its ``opponent_step_timeout`` when left ``None``.

    Workers exit by themselves if this process dies (`f1tenth_h2h.workers.exit_with_parent`).
    """

    name = "process"
    POLL_SECONDS = 0.1

    def __init__(self, workers: int = 2, stuck_after: float | None = None) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        if stuck_after is not None and not (isinstance(stuck_after, (int, float)) and stuck_after > 0):
            raise ValueError(f"stuck_after must be a positive number of seconds or None, got {stuck_after!r}")
        self.workers = workers
        self.stuck_after = stuck_after

    def __repr__(self) -> str:
        return f"ProcessBackend(workers={self.workers}, stuck_after={self.stuck_after})"

    def map(self, fn: Callable, args_list: Sequence[tuple]) -> Iterator[ChunkOutcome]:
        todo = deque(enumerate(args_list))
        threads = max(1, (os.cpu_count() or 1) // self.workers)
        pool = [_Worker(threads) for _ in range(min(self.workers, len(todo)))]
        try:
            while todo or any(w.task is not None for w in pool):
                for w in pool:
                    if w.task is None and todo:
                        w.submit(fn, *todo.popleft())
                busy = [w for w in pool if w.task is not None]
                ready = wait([w.conn for w in busy] + [w.process.sentinel for w in busy], self.POLL_SECONDS)
                for k, w in enumerate(pool):
                    if w.task is None:
                        continue
                    outcome = None
                    if w.conn in ready:
                        outcome = w.receive()
                    elif w.process.sentinel in ready:
                        outcome = w.died()
                    elif self.stuck_after is not None and w.stuck_for() > self.stuck_after:
                        outcome = w.kill_stuck(self.stuck_after)
                    if outcome is None:
                        continue
                    if not w.process.is_alive():  # a dead or killed worker: replace it if work is left
                        w.close()
                        if todo:
                            pool[k] = _Worker(threads)
                    yield outcome
        finally:
            for w in pool:
                w.close()


class _Worker:
    """One spawned worker process of `ProcessBackend`, its pipe, and its opponent-call clock."""

    def __init__(self, threads: int) -> None:
        ctx = multiprocessing.get_context("spawn")  # never fork: numba's OpenMP layer aborts
        self.clock = ctx.Value("d", 0.0, lock=False)
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, self.clock, threads, os.getpid()))
        self.process.start()
        child.close()
        self.task: int | None = None

    def submit(self, fn: Callable, index: int, args: tuple) -> None:
        self.clock.value = 0.0
        self.conn.send((index, fn, args))
        self.task = index

    def stuck_for(self) -> float:
        """Seconds the timed opponent call in progress has run (0 when none)."""
        started = self.clock.value
        return time.monotonic() - started if started > 0 else 0.0

    def receive(self) -> ChunkOutcome:
        index, self.task = self.task, None
        try:
            _, result, error, text = self.conn.recv()
        except (EOFError, OSError) as err:  # the worker died mid-task (a script without a main guard, memory)

            dead = WorkerError(f"{MAIN_GUARD_HINT} (worker pid {self.process.pid} died: {err!r})")
            dead.__cause__ = err
            return ChunkOutcome(index, error=dead, traceback=f"worker pid {self.process.pid} died: {err!r}")
        return ChunkOutcome(index, result, error, text)

    def died(self) -> ChunkOutcome:
        index, self.task = self.task, None
        self.process.join(1.0)
        text = f"worker pid {self.process.pid} died with exit code {self.process.exitcode} while running it"

        return ChunkOutcome(index, error=WorkerError(f"{MAIN_GUARD_HINT} ({text})"), traceback=text)

    def kill_stuck(self, limit: float) -> ChunkOutcome:
        index, self.task = self.task, None
        took = self.stuck_for()
        self.process.kill()
        self.process.join(5.0)
        text = (f"timeout: an opponent call ran {took:.3g} s (stuck_after={limit:g} s); "
                f"its worker (pid {self.process.pid}) was killed")
        return ChunkOutcome(index, error=WorkerTimeout(text), traceback=text)

    def close(self) -> None:
        if self.process.is_alive():
            try:
                self.conn.send(None)
            except (OSError, ValueError):
                pass
            self.process.join(0.5 if self.task is None else 0.0)
            if self.process.is_alive():
                self.process.kill()
                self.process.join(5.0)
        self.conn.close()


def _worker_main(conn, clock, threads: int, parent_pid: int) -> None:
    """A `ProcessBackend` worker: run ``(index, fn, args)`` tasks from ``conn`` until ``None``."""
    share_cores(threads, parent_pid)
    set_call_clock(clock)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        index, fn, args = task
        try:
            reply = (index, fn(*args), None, "")
        except Exception as err:  # noqa: BLE001 - reported per chunk by the caller
            reply = (index, None, err, traceback.format_exc())
        try:
            pickle.dumps(reply)
        except Exception as err:  # noqa: BLE001 - an unpicklable result or exception: send its text
            reply = (index, None, RuntimeError(f"the chunk's {'error' if reply[2] else 'result'} cannot be sent "
                                               f"back: {err}"), reply[3] or traceback.format_exc())
        conn.send(reply)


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
