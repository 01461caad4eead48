"""What results depend on, as stable JSON and hashes: file digests, JSON-safe values, short fingerprints.

Datasets, training runs, report cells and track downloads all identify their inputs
through here, so one file or config hashes the same way everywhere.
"""
from __future__ import annotations

import hashlib
import json
import os
from typing import Any, Mapping

import numpy as np


def sha256_file(path: str | os.PathLike) -> str:
    """The hex SHA-256 of a file's bytes, read in 1 MiB blocks (large checkpoints stay out of memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def jsonable(x: Any) -> Any:
    """``x`` as plain JSON types: mappings and sequences recursively, numpy scalars and arrays as
    Python values, anything else as its ``repr`` (so a fingerprint never fails on an odd value)."""
    if isinstance(x, Mapping):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if x is None or isinstance(x, (str, int, float, bool)):
        return x
    return repr(x)


def short_hash(doc: Any, length: int = 16) -> str:
    """The first ``length`` hex digits of the SHA-256 of ``doc`` as sorted-key JSON."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:length]
