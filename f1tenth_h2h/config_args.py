"""Command-line flags built from a config dataclass, one per field (CleanRL's way).

A recipe's CLI then reaches every field of its config, and a new field gets its flag,
type and help text (from the class docstring's ``Args:`` section) without recipe edits.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from typing import Any, Callable, Mapping, Sequence, TypeVar

from f1tenth_h2h.errors import F1TenthH2HError

C = TypeVar("C")
_NONE_WORDS = ("none", "null")


def field_help(cls: type) -> dict[str, str]:
    """Field name -> its text in the class docstring's ``Args:`` section (``a, b: text`` documents both)."""
    doc = cls.__doc__ or ""
    if "Args:" not in doc:
        return {}
    entries: list[str] = []
    base = None
    for line in doc.split("Args:", 1)[1].splitlines():
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        base = indent if base is None else base
        if indent < base:  # the section ended
            break
        if indent == base:
            entries.append(line.strip())
        else:
            entries[-1] += " " + line.strip()
    helps: dict[str, str] = {}
    for entry in entries:
        head, sep, text = entry.partition(":")
        names = [n.strip() for n in head.split(",")]
        if sep and all(n.isidentifier() for n in names):
            helps.update(dict.fromkeys(names, text.strip()))
    return helps


def _optional(kind: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        return None if text.lower() in _NONE_WORDS else kind(text)

    parse.__name__ = getattr(kind, "__name__", "value")
    return parse


def _json_object(text: str) -> dict:
    value = json.loads(text)
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def _flag_options(name: str, hint: Any) -> dict[str, Any]:
    """argparse options for a field of type ``hint``: scalars, ``X | None``, bools, dicts, fixed tuples."""
    args = typing.get_args(hint)
    optional = type(None) in args and (typing.get_origin(hint) in (typing.Union, types.UnionType))
    if optional:
        rest = [a for a in args if a is not type(None)]
        hint = rest[0] if len(rest) == 1 else str
    if hint is bool:
        return {"action": argparse.BooleanOptionalAction}
    origin = typing.get_origin(hint)
    if hint is dict or origin is dict:
        return {"type": _json_object, "metavar": "JSON"}
    if origin is tuple:
        items = typing.get_args(hint)
        if not items or Ellipsis in items or len(set(items)) != 1:
            raise F1TenthH2HError(f"config field {name}: no flag for a tuple of type {hint!r}")
        return {"type": items[0], "nargs": len(items)}
    if hint not in (int, float, str):
        raise F1TenthH2HError(f"config field {name}: no flag for type {hint!r}")
    if optional:
        return {"type": _optional(hint), "metavar": f"{hint.__name__.upper()}|none"}
    return {"type": hint}


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, *, skip: Sequence[str] = (),
                         aliases: Mapping[str, Sequence[str]] | None = None) -> None:
    """One ``--field-name`` flag per field of the dataclass ``cls`` (except ``skip``), defaulting
    to the dataclass's own default; ``aliases`` adds older flag spellings for a field."""
    hints = typing.get_type_hints(cls)
    helps = field_help(cls)
    group = parser.add_argument_group(f"{cls.__name__} (every field; defaults are the dataclass's)")
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        text = f.metadata.get("help") or helps.get(f.name, "")
        flags = [f"--{f.name.replace('_', '-')}", *(aliases or {}).get(f.name, ())]
        group.add_argument(*flags, dest=f.name, default=argparse.SUPPRESS,
                           help=f"{text} (default: {default!r})".strip(), **_flag_options(f.name, hints[f.name]))


def config_from_arguments(cls: type[C], namespace: argparse.Namespace, **fixed: Any) -> C:
    """``cls`` from the flags given on the command line (the others keep their defaults) and ``fixed``."""
    names = {f.name for f in dataclasses.fields(cls)}
    given = {k: v for k, v in vars(namespace).items() if k in names}
    return cls(**{**given, **fixed})


def parse_config(cls: type[C], description: str, argv: Sequence[str] | None = None, *,
                 required: Mapping[str, str] | None = None,
                 aliases: Mapping[str, Sequence[str]] | None = None) -> tuple[argparse.Namespace, C]:
    """A recipe's command line: the ``required`` flags (name -> help), then one flag per field of
    ``cls``; returns the parsed flags and the config they give."""
    parser = argparse.ArgumentParser(description=description)
    for name, text in (required or {}).items():
        parser.add_argument(f"--{name}", required=True, help=text)
    add_config_arguments(parser, cls, aliases=aliases)
    args = parser.parse_args(argv)
    return args, config_from_arguments(cls, args)
