"""Worker processes for evaluation and data collection.

Numba's OpenMP threading layer makes ``fork()`` unsafe (the child aborts with
"fork() called from a process already using GNU OpenMP"), so workers are spawned.
Spawned workers re-import the package; numba's on-disk cache keeps that cheap.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool of ``workers`` spawned processes."""
    if int(workers) < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return ProcessPoolExecutor(max_workers=int(workers), mp_context=multiprocessing.get_context("spawn"))
