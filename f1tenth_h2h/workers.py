"""Worker processes for evaluation and data collection.

Numba's OpenMP threading layer makes ``fork()`` unsafe (the child aborts with
"fork() called from a process already using GNU OpenMP"), so workers are spawned.
Spawned workers re-import the package; numba's on-disk cache keeps that cheap. Each
worker gets its share of the cores for numba's threads, so N workers do not run
N × cores threads.
"""
from __future__ import annotations

import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

from f1tenth_h2h.errors import WorkerError

PARENT_POLL_SECONDS = 0.5
"""How often a worker checks that the process that started it is still alive."""


def exit_with_parent(parent_pid: int, interval: float = PARENT_POLL_SECONDS) -> threading.Thread:
    """End this process as soon as ``parent_pid`` is no longer its parent (it died).

    A SIGKILLed parent cannot shut its pool down, and spawned workers would otherwise run
    on for minutes, adopted by PID 1. A daemon thread polls ``os.getppid()``; when the parent
    is gone the worker exits at once (``os._exit``: nothing waits on a dead parent's queues).
    """
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(interval)
        os._exit(1)

    thread = threading.Thread(target=watch, name="f1tenth_h2h-parent-watchdog", daemon=True)
    thread.start()
    return thread


def share_cores(threads: int, parent_pid: int | None = None) -> None:
    """Worker initializer: exit with the parent, and limit numba and torch to this worker's share of the cores.

    Without the torch limit every worker's OpenMP pool spans all cores: 2 workers on 2 cores
    ran a learned policy's 720-scenario grid in 115 s instead of seconds (spinning threads).
    """
    if parent_pid is not None:
        exit_with_parent(parent_pid)
    os.environ["OMP_NUM_THREADS"] = str(max(1, threads))  # before torch is imported in this worker
    import sys

    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(max(1, threads))
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` spawned processes, each with ``cores // workers`` numba threads.

    The workers exit by themselves if this process dies (`exit_with_parent`).
    """
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    threads = max(1, (os.cpu_count() or 1) // int(workers))
    return ProcessPoolExecutor(
        max_workers=int(workers),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=share_cores,
        initargs=(threads, os.getpid()),
    )


RAY_INSTALL_HINT = 'pip install -e ".[ray]" (in the f1tenth_h2h checkout)'

MAIN_GUARD_HINT = (
    "a worker process exited before it could report. Workers are spawned and re-import the script "
    "that started them, so a script calling this with workers > 1 must keep that call under "
    "`if __name__ == \"__main__\":` (see the README's evaluation example); else a worker may have "
    "run out of memory."
)


def explain_broken_pool(err: BaseException) -> BaseException:
    """``err`` itself, or a `WorkerError` with `MAIN_GUARD_HINT` when it is a `BrokenProcessPool`."""
    from concurrent.futures.process import BrokenProcessPool


    if isinstance(err, BrokenProcessPool):
        hint = WorkerError(f"{MAIN_GUARD_HINT} ({type(err).__name__}: {err})")
        hint.__cause__ = err
        return hint
    return err


def import_ray():
    """The ``ray`` module, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as err:
        raise ImportError(f"the 'ray' backend needs Ray, which is not installed: {RAY_INSTALL_HINT}") from err
    return ray


def init_ray(address: str | None = None):
    """Connect to Ray once: ``address`` / ``$RAY_ADDRESS``, an initialised Ray, or a new local one."""
    ray = import_ray()
    address = address or os.environ.get("RAY_ADDRESS") or None
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(include_dashboard=False, log_to_driver=False)
    return ray
