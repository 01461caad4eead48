"""The expert-demonstration dataset: its on-disk format, atomic writes, and the loader.

A dataset is one folder::

    index.json        what the folder holds (see below); rewritten after every shard
    README.md         this format, written for whoever finds the folder
    shard_00000.npz   one chunk of scenarios, simulated together
    shard_00001.npz   ...

Each shard is a deflate-compressed ``.npz`` (``np.load`` with
``allow_pickle=False`` reads it) holding the steps of its episodes concatenated along
axis 0, ``S`` steps in all, episode ``j`` being rows ``offsets[j]:offsets[j+1]``:

=========  ==========  =======  ====================================================
key        shape       dtype    meaning
=========  ==========  =======  ====================================================
scan       (S, B)      float16  ego LiDAR ranges seen at step t (m), the simulator's
                                beam view: beams 0, k, 2k, … of 1440 (k = beam_stride;
                                B = 180 for k = 8, beam B/2 straight ahead)
speed      (S,)        float32  ego longitudinal speed at step t (m/s)
action     (S, 2)      float32  the expert's command at step t: steer (rad), speed (m/s)
pose       (S, 2, 3)   float32  x, y, yaw of (ego, opponent) at step t (m, rad)
car_speed  (S, 2)      float32  speed of (ego, opponent) (m/s)
frenet     (S, 2, 2)   float32  centerline s, d of (ego, opponent) (m, d left-positive)
time       (S,)        float32  seconds since the episode start (t · control_dt)
offsets    (E + 1,)    int64    episode boundaries
meta       ()          str      JSON: format, version, fingerprint, scenario ids, outcomes
=========  ==========  =======  ====================================================

Step t pairs the observation *before* the step with the action taken from it, so an
8 s episode at 40 Hz has 320 pairs; one that ends in a collision stops at the step
that collided. Scans are float16: ranges lie in ``[0, 10]`` m, where float16 is
exact to under 4 mm (finer than LiDAR noise, and the End2Race sigmoid normalisation
flattens long ranges anyway), and they are 90 % of the bytes, so this halves the size.

``index.json`` holds the format name and version, the package version, the dataset
config (expert spec, simulator config, beam stride, chunk size, scenario-set name)
and its fingerprint, the shard list (file, scenario ids, steps, bytes, wall time)
and one outcome record per episode (the scenario's fields, ``outcome`` = overtake /
follow / collision / opponent_fault, ``collision_kind``, ``gap``, ``progress``, …).
Seeds: each scenario's ``seed`` resets the agents; a shard's simulator noise is
seeded by its first scenario's seed (``sim_seed`` in the shard list).
"""
from __future__ import annotations

import json
import os
import warnings
import zipfile
import zlib
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np

from f1tenth_h2h.atomic import atomic_write, write_json  # noqa: F401 (re-exported)
from f1tenth_h2h.errors import DatasetError
from f1tenth_h2h.observations import flat_observation, in_ego_frame

FORMAT_NAME = "f1tenth_h2h.demonstrations"
FORMAT_VERSION = 1
INDEX_FILE = "index.json"
README_FILE = "README.md"
STEP_KEYS = ("scan", "speed", "action", "pose", "car_speed", "frenet", "time")
STEP_DTYPES = {"scan": np.float16, "speed": np.float32, "action": np.float32, "pose": np.float32,
               "car_speed": np.float32, "frenet": np.float32, "time": np.float32}


def shard_name(i: int) -> str:
    return f"shard_{i:05d}.npz"


def write_shard(path: str | os.PathLike, steps: dict[str, np.ndarray], offsets: np.ndarray, meta: dict) -> Path:
    """Write one shard atomically (arrays as in the module docstring)."""
    missing = [k for k in STEP_KEYS if k not in steps]
    if missing:
        raise DatasetError(f"shard {path}: missing step arrays {missing}")
    arrays = {k: np.ascontiguousarray(steps[k], dtype=STEP_DTYPES[k]) for k in STEP_KEYS}
    arrays["offsets"] = np.asarray(offsets, dtype=np.int64)
    arrays["meta"] = np.array(json.dumps(meta))
    return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


SHARD_READ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error)
"""What reading a damaged (e.g. truncated) ``.npz`` can raise; turned into `DatasetError`."""


def read_shard_meta(path: str | os.PathLike) -> dict:
    """The JSON metadata of a shard, without reading its step arrays."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"]))
    except SHARD_READ_ERRORS as err:
        raise DatasetError(f"{path}: not a readable demonstration shard ({type(err).__name__}: {err})") from err


def read_shard(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """All arrays of a shard (``meta`` decoded to a dict)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in (*STEP_KEYS, "offsets")}
            out["meta"] = json.loads(str(z["meta"]))
    except SHARD_READ_ERRORS as err:
        raise DatasetError(f"{path}: not a readable demonstration shard ({type(err).__name__}: {err})") from err
    return out


def read_index(path: str | os.PathLike) -> dict:
    """``index.json`` of a dataset folder, checked for format name and version."""
    file = Path(path) / INDEX_FILE
    try:
        doc = json.loads(file.read_text())
    except FileNotFoundError as err:
        raise DatasetError(f"{path}: no {INDEX_FILE}; not a demonstration dataset (or not started)") from err
    except json.JSONDecodeError as err:
        raise DatasetError(f"{file}: malformed JSON: {err}") from err
    if doc.get("format") != FORMAT_NAME:
        raise DatasetError(f"{file}: format is {doc.get('format')!r}, expected {FORMAT_NAME!r}")
    if doc.get("version") != FORMAT_VERSION:
        raise DatasetError(f"{file}: format version {doc.get('version')!r}; this package reads {FORMAT_VERSION}")
    return doc


def dir_size(path: str | os.PathLike) -> int:
    """Bytes of the dataset's files (shards, index, README)."""
    return sum(p.stat().st_size for p in Path(path).iterdir()
               if p.is_file() and not p.name.startswith("."))


# ------------------------------------------------------------------ loader
class DemonstrationDataset:
    """Read a demonstration folder written by `collect_demonstrations`.

    Episodes are numbered in scenario order. Shards are read on first use and kept.

    Args:
        path: the dataset folder.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.index = read_index(self.path)
        self._episodes: list[dict] = self.index["episodes"]
        self._shards: dict[str, dict[str, np.ndarray]] = {}
        if not self.index.get("complete", False):
            warnings.warn(f"{self.path}: dataset is incomplete ({len(self)} of {self.index.get('n_scenarios')} "
                          "episodes); rerun the collection to finish it", stacklevel=2)

    def __len__(self) -> int:
        return len(self._episodes)

    def __repr__(self) -> str:
        s = self.summary()
        return (f"DemonstrationDataset({str(self.path)!r}, episodes={s['episodes']}, overtake={s['overtake']}, "
                f"follow={s['follow']}, collision={s['collision']})")

    @property
    def complete(self) -> bool:
        return bool(self.index.get("complete", False))

    @property
    def config(self) -> dict:
        return self.index["config"]

    @property
    def size_bytes(self) -> int:
        """Size on disk of the dataset's files."""
        return dir_size(self.path)

    def outcomes(self) -> list[dict]:
        """One record per episode (scenario fields, outcome, collision kind, gap, steps, …)."""
        return [dict(e) for e in self._episodes]

    def summary(self) -> dict[str, int]:
        """Counts of episodes by outcome, total steps and bytes on disk."""
        counts = {k: 0 for k in ("overtake", "follow", "collision", "opponent_fault")}
        for e in self._episodes:
            counts[e["outcome"]] = counts.get(e["outcome"], 0) + 1
        return {"episodes": len(self), **counts, "steps": sum(int(e["steps"]) for e in self._episodes),
                "size_bytes": self.size_bytes}

    def _shard(self, name: str) -> dict[str, np.ndarray]:
        if name not in self._shards:
            self._shards[name] = read_shard(self.path / name)
        return self._shards[name]

    def episode(self, i: int, keys: Sequence[str] = STEP_KEYS) -> dict[str, np.ndarray]:
        """Arrays ``keys`` of episode ``i``, each ``(T, ...)``; scans upcast to float32."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"episode {i} out of range for a dataset of {len(self)} episodes")
        e = self._episodes[i]
        shard = self._shard(e["shard"])
        j = e["shard_episode"]
        lo, hi = int(shard["offsets"][j]), int(shard["offsets"][j + 1])
        return {k: shard[k][lo:hi].astype(np.float32) for k in keys}

    def _tail_steps(self, collided_tail: float | None) -> int | None:
        if collided_tail is None:
            return None
        return int(round(float(collided_tail) / float(self.config["sim_config"]["control_dt"])))

    def kept(self, drop_collisions: bool = True, collided_tail: float | None = None) -> list[int]:
        """Episode numbers used for training: all, or those without a collision or fault.

        ``collided_tail`` (seconds) keeps collided episodes too, when they are longer than
        that tail: `as_padded_arrays` then leaves the tail out of the mask. The teacher's
        labels before a collision are the most informative ones of a DAgger round (it is
        steering away from the learner's mistake); only its last moments are hopeless.
        """
        if not drop_collisions:
            return list(range(len(self)))
        tail = self._tail_steps(collided_tail)
        return [i for i, e in enumerate(self._episodes) if e["outcome"] in ("overtake", "follow")
                or (tail is not None and e["outcome"] == "collision" and int(e["steps"]) > tail)]

    def sequences(self, drop_collisions: bool = True) -> Iterator[dict[str, np.ndarray]]:
        """Whole episodes in order; by default without collided ones (excluded from BC in the paper)."""
        for i in self.kept(drop_collisions):
            yield self.episode(i)

    def as_padded_arrays(self, drop_collisions: bool = True,
                         collided_tail: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """BC tensors: ``inputs (E, T_max, B + 1)`` = scan beams then own speed (the
        End2Race flat observation), ``targets (E, T_max, 2)`` = (steer, speed) and a
        bool ``mask (E, T_max)`` that is True on real steps; padding is zero. With
        ``collided_tail`` (see `kept`), a collided episode's last seconds are masked out.
        """
        keep = self.kept(drop_collisions, collided_tail)
        tail = self._tail_steps(collided_tail) or 0
        if not keep:
            raise DatasetError(f"{self.path}: no episodes left (drop_collisions={drop_collisions})")
        lengths = [int(self._episodes[i]["steps"]) for i in keep]
        t_max, n_feat = max(lengths), int(self.config["n_beams"]) + 1
        inputs = np.zeros((len(keep), t_max, n_feat), np.float32)
        targets = np.zeros((len(keep), t_max, 2), np.float32)
        mask = np.zeros((len(keep), t_max), bool)
        for row, i in enumerate(keep):
            ep = self.episode(i, ("scan", "speed", "action"))
            t = len(ep["action"])
            inputs[row, :t] = flat_observation({"scan": ep["scan"], "speed": ep["speed"]})
            targets[row, :t] = ep["action"]
            collided = drop_collisions and self._episodes[i]["outcome"] == "collision"
            mask[row, :t - tail if collided else t] = True
        return inputs, targets, mask

    def near_opponent_weights(self, distance: float, weight: float, drop_collisions: bool = True,
                              collided_tail: float | None = None) -> np.ndarray:
        """``(E, T_max)`` float32 loss weights in `as_padded_arrays`' layout: ``weight`` on the
        steps where the two cars' centres are within ``distance`` metres, 1 elsewhere.

        Passing is a small share of the steps but where a student fails; weighting those
        steps up tells BC what matters. Padding gets 1 (the mask zeroes it anyway).
        """
        def per_step(pose: np.ndarray) -> np.ndarray:
            return np.where(np.hypot(*(pose[:, 0, :2] - pose[:, 1, :2]).T) < distance, weight, 1.0)

        return self._per_step_of_poses(per_step, 1.0, drop_collisions, collided_tail)

    def near_opponent_sides(self, distance: float, drop_collisions: bool = True,
                            collided_tail: float | None = None, min_offset: float = 0.1) -> np.ndarray:
        """``(E, T_max)`` float32 in `as_padded_arrays`' layout: on the steps where the cars'
        centres are within ``distance`` metres, the side the other car is on in the ego's
        frame (+1 left, −1 right; 0 when it is within ``min_offset`` of straight ahead or
        behind); 0 elsewhere and on padding. What `BCConfig.toward_weight` weighs errors by."""
        def per_step(pose: np.ndarray) -> np.ndarray:
            ahead, left = in_ego_frame(pose[:, 0], pose[:, 1, :2])
            side = np.where(np.abs(left) > min_offset, np.sign(left), 0.0)
            return np.where(np.hypot(ahead, left) < distance, side, 0.0)

        return self._per_step_of_poses(per_step, 0.0, drop_collisions, collided_tail)

    def _per_step_of_poses(self, per_step: Callable[[np.ndarray], np.ndarray], fill: float, drop_collisions: bool,
                           collided_tail: float | None) -> np.ndarray:
        """``(E, T_max)`` float32 of ``per_step(pose (T, 2, 3)) → (T,)`` over the kept episodes, in
        `as_padded_arrays`' layout, ``fill`` on padding (the poses are read without the scans)."""
        keep = self.kept(drop_collisions, collided_tail)
        t_max = max(int(self._episodes[i]["steps"]) for i in keep)
        out = np.full((len(keep), t_max), fill, np.float32)
        for row, i in enumerate(keep):
            values = per_step(self.episode(i, ("pose",))["pose"])
            out[row, :len(values)] = values
        return out


def _stack_padded(arrays: list[np.ndarray], fill: float = 0.0) -> np.ndarray:
    """Concatenate ``(E_i, T_i, ...)`` arrays along episodes, padding time to the longest with ``fill``."""
    t_max = max(a.shape[1] for a in arrays)
    return np.concatenate([np.pad(a, [(0, 0), (0, t_max - a.shape[1])] + [(0, 0)] * (a.ndim - 2), constant_values=fill)
                           for a in arrays])


README_TEMPLATE = """# Expert demonstrations ({set_name})

Written by `f1tenth_h2h.training.collect_demonstrations` (f1tenth_h2h {package_version}),
format `{format}` version {version}. Load it with

```python
from f1tenth_h2h.training import DemonstrationDataset
ds = DemonstrationDataset("{path_hint}")
inputs, targets, mask = ds.as_padded_arrays()   # collided episodes dropped
```

* expert: `{expert}` driving the ego; opponents as each scenario says
* {n_scenarios} scenarios, {n_done} recorded so far (complete: {complete})
* control rate {rate:g} Hz; scan beams: {n_beams} (every {beam_stride}th of {n_beams_full})
* outcomes so far: {counts}

## Files
{format_doc}
"""


def write_readme(path: str | os.PathLike, index: dict) -> Path:
    """Write the folder's README.md from its index (atomically)."""
    cfg = index["config"]
    counts: dict[str, int] = {}
    for e in index["episodes"]:
        counts[e["outcome"]] = counts.get(e["outcome"], 0) + 1
    doc = (__doc__ or "").split("\n", 2)[-1]
    text = README_TEMPLATE.format(
        set_name=cfg.get("scenario_set") or "scenarios", package_version=index["package_version"],
        format=FORMAT_NAME, version=FORMAT_VERSION, path_hint=Path(path).name, expert=cfg["expert"],
        n_scenarios=index["n_scenarios"], n_done=len(index["episodes"]), complete=index["complete"],
        rate=1.0 / cfg["sim_config"]["control_dt"], n_beams=cfg["n_beams"], beam_stride=cfg["beam_stride"],
        n_beams_full=cfg["sim_config"]["lidar"]["n_beams"],
        counts=", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "none yet", format_doc=doc,
    )
    return atomic_write(Path(path) / README_FILE, lambda f: f.write(text), mode="w")


class CombinedDataset:
    """Several demonstration folders read as one (e.g. the demonstrations plus a DAgger round).

    Episodes are numbered folder after folder. It offers what behaviour cloning reads of a
    `DemonstrationDataset`: ``kept``, ``as_padded_arrays``, ``outcomes``, ``config``,
    ``index["fingerprint"]`` (a digest of the parts'), ``complete``, ``path`` (the first).

    Args:
        parts: `DemonstrationDataset` objects or folders, all with the same beam count.
    """

    def __init__(self, parts) -> None:
        import hashlib

        self.parts = [p if isinstance(p, DemonstrationDataset) else DemonstrationDataset(p) for p in parts]
        if not self.parts:
            raise DatasetError("CombinedDataset needs at least one dataset")
        beams = {int(p.config["n_beams"]) for p in self.parts}
        if len(beams) != 1:
            raise DatasetError(f"cannot combine datasets of different beam counts {sorted(beams)}: "
                               + ", ".join(f"{p.path} ({p.config['n_beams']})" for p in self.parts))
        self.path = self.parts[0].path
        digest = hashlib.sha256("|".join(str(p.index.get("fingerprint")) for p in self.parts).encode()).hexdigest()
        self.index = {"fingerprint": digest[:16], "parts": [str(p.path) for p in self.parts]}

    def __len__(self) -> int:
        return sum(len(p) for p in self.parts)

    def __repr__(self) -> str:
        return f"CombinedDataset({[str(p.path) for p in self.parts]!r}, episodes={len(self)})"

    @property
    def config(self) -> dict:
        return self.parts[0].config

    @property
    def complete(self) -> bool:
        return all(p.complete for p in self.parts)

    def outcomes(self) -> list[dict]:
        return [e for p in self.parts for e in p.outcomes()]

    def kept(self, drop_collisions: bool = True, collided_tail: float | None = None) -> list[int]:
        out, offset = [], 0
        for p in self.parts:
            out += [offset + i for i in p.kept(drop_collisions, collided_tail)]
            offset += len(p)
        return out

    def as_padded_arrays(self, drop_collisions: bool = True,
                         collided_tail: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The parts' `DemonstrationDataset.as_padded_arrays`, stacked and padded to the longest episode."""
        parts = self._parts_with_episodes(drop_collisions, collided_tail)
        if not parts:
            raise DatasetError(f"{self!r}: no episodes left (drop_collisions={drop_collisions})")
        arrays = [p.as_padded_arrays(drop_collisions, collided_tail) for p in parts]
        return tuple(_stack_padded([a[k] for a in arrays]) for k in range(3))  # type: ignore[return-value]

    def _parts_with_episodes(self, drop_collisions: bool, collided_tail: float | None) -> list[DemonstrationDataset]:
        return [p for p in self.parts if p.kept(drop_collisions, collided_tail)]

    def near_opponent_weights(self, distance: float, weight: float, drop_collisions: bool = True,
                              collided_tail: float | None = None) -> np.ndarray:
        """The parts' `DemonstrationDataset.near_opponent_weights`, stacked like `as_padded_arrays`."""
        return _stack_padded([p.near_opponent_weights(distance, weight, drop_collisions, collided_tail)
                              for p in self._parts_with_episodes(drop_collisions, collided_tail)], fill=1.0)

    def near_opponent_sides(self, distance: float, drop_collisions: bool = True,
                            collided_tail: float | None = None, min_offset: float = 0.1) -> np.ndarray:
        """The parts' `DemonstrationDataset.near_opponent_sides`, stacked like `as_padded_arrays`."""
        return _stack_padded([p.near_opponent_sides(distance, drop_collisions, collided_tail, min_offset)
                              for p in self._parts_with_episodes(drop_collisions, collided_tail)])
