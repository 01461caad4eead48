"""End2Race checkpoints: one ``.ckpt`` file = architecture + weights (+ what made them).

The file is a plain ``torch.save`` dict of tensors, strings and numbers, so it loads
with ``torch.load(weights_only=True)`` (no pickled code runs), and it is written
atomically. Loading checks the format and the architecture and says what differs,
instead of failing later with a shape error deep in ``load_state_dict``.
"""
from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import torch

from f1tenth_h2h.atomic import atomic_write
from f1tenth_h2h.errors import PolicyError
from f1tenth_h2h.fingerprints import sha256_file
from f1tenth_h2h.policies.network import End2RaceNet, NetworkConfig, average_networks, variant_config

FORMAT = "f1tenth_h2h.end2race"
VERSION = 1


def load_error_text(err: BaseException) -> str:
    """One line saying why ``torch.load(weights_only=True)`` refused a file.

    For a planted pickle that is the global it would have had to import, not torch's long
    advice to retry with ``weights_only=False`` (which would run the planted code).
    """
    text = str(err)
    marker = "WeightsUnpickler error:"
    if marker in text:
        text = text[text.index(marker):].splitlines()[0].split(". Please use")[0]
    return f"{type(err).__name__}: {text.strip()}"


def save_policy(path: str | os.PathLike, net: End2RaceNet, info: dict[str, Any] | None = None) -> Path:
    """Write ``net`` (config + weights on the CPU) and JSON-like ``info`` to ``path`` atomically."""
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "config": net.config.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "info": dict(info or {}),
    }
    buffer = io.BytesIO()
    torch.save(doc, buffer)
    return atomic_write(path, lambda f: f.write(buffer.getvalue()))


def read_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict[str, Any]:
    """The checkpoint dict, checked for format and version (safe load: ``weights_only=True``)."""
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"checkpoint {path} does not exist")
    try:
        doc = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:
        raise PolicyError(f"{path} is not a readable End2Race checkpoint ({load_error_text(err)})") from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise PolicyError(f"{path}: format {found!r}, expected an End2Race checkpoint ({FORMAT!r})")
    if doc.get("version") != VERSION:
        raise PolicyError(f"{path}: checkpoint version {doc.get('version')!r}; this package reads {VERSION}")
    return doc


def load_policy(path: str | os.PathLike, expect: str | NetworkConfig | None = None,
                map_location: Any = "cpu") -> tuple[End2RaceNet, dict[str, Any]]:
    """The network stored in ``path`` (in eval mode) and its ``info``.

    Args:
        path: a ``.ckpt`` written by `save_policy`.
        expect: a variant name or config the checkpoint must match; a checkpoint of
            another architecture raises `PolicyError` naming the fields that differ.
        map_location: device for the weights.
    """
    doc = read_checkpoint(path, map_location)
    try:
        config = NetworkConfig.from_dict(doc["config"])
    except (TypeError, ValueError, KeyError, AttributeError, PolicyError) as err:
        raise PolicyError(f"{path}: bad network config in checkpoint: {err}") from err
    if expect is not None:
        wanted = variant_config(expect).architecture()
        diff = {k: (v, getattr(wanted, k)) for k, v in config.architecture().to_dict().items()
                if v != getattr(wanted, k)}
        if diff:
            detail = ", ".join(f"{k}={a!r} (expected {b!r})" for k, (a, b) in diff.items())
            raise PolicyError(f"{path} holds another End2Race architecture: {detail}")
    net = End2RaceNet(config)
    own = net.state_dict()
    missing = sorted(set(own) - set(doc["state_dict"]))
    extra = sorted(set(doc["state_dict"]) - set(own))
    bad = sorted(k for k in set(own) & set(doc["state_dict"]) if own[k].shape != doc["state_dict"][k].shape)
    if missing or extra or bad:
        raise PolicyError(f"{path}: weights do not fit a {config.core} network "
                          f"(missing {missing[:3]}, unexpected {extra[:3]}, wrong shape {bad[:3]})")
    net.load_state_dict(doc["state_dict"])
    return net.to(map_location).eval(), dict(doc.get("info", {}))


def save_soup(path: str | os.PathLike, members: list[str | os.PathLike], info: dict[str, Any] | None = None) -> Path:
    """Write the mean of ``members``' weights (a model soup, `average_networks`) to ``path``.

    The checkpoint keeps the first member's ``info`` (updated with ``info``) and records every
    member's path and sha256 under ``"soup"``, so the average can be traced to its parts.
    """
    loaded = [load_policy(member) for member in members]
    net = average_networks([policy for policy, _ in loaded])
    record = [{"policy": str(member), "sha256": sha256_file(member)} for member in members]
    return save_policy(path, net, info={**loaded[0][1], **dict(info or {}), "soup": record})
