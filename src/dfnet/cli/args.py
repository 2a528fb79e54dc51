"""A small dataclass -> argparse bridge: each subcommand is a frozen dataclass of its options.

Field rules: ``name`` becomes ``--name`` (underscores -> hyphens); a ``bool`` becomes the pair
``--name/--no-name``; a ``Literal`` becomes a choice; ``X | None`` means optional; a field made with
``arg(positional=True)`` is positional, and a ``tuple[X, ...]`` positional takes one or more values.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin


def arg(default: Any = dataclasses.MISSING, *, help: str = "", positional: bool = False) -> Any:
    """A dataclass field with CLI help text (and optionally positional)."""
    meta = {"help": help, "positional": positional}
    if isinstance(default, list | dict | set):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _unwrap_optional(tp):
    if get_origin(tp) in (typing.Union, types.UnionType):
        inner = [a for a in get_args(tp) if a is not type(None)]
        if len(inner) == 1:
            return inner[0], True
    return tp, False


def _scalar_type(tp):
    if get_origin(tp) is Literal:
        choices = get_args(tp)
        return type(choices[0]), list(choices)
    if tp in (int, float, str, Path):
        return tp, None
    raise TypeError(f"unsupported CLI field type {tp!r}")


def add_dataclass_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, _ = _unwrap_optional(hints[f.name])
        help_text = f.metadata.get("help", "")
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        if f.metadata.get("positional"):
            if get_origin(tp) is tuple:
                elem, choices = _scalar_type(get_args(tp)[0])
                parser.add_argument(f.name, type=elem, nargs="+", choices=choices, help=help_text)
            else:
                elem, choices = _scalar_type(tp)
                parser.add_argument(f.name, type=elem, choices=choices, help=help_text,
                                    nargs="?" if has_default else None, default=default)
            continue
        flag = "--" + f.name.replace("_", "-")
        if tp is bool:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                                default=default, help=help_text)
        elif get_origin(tp) is tuple:
            elem, choices = _scalar_type(get_args(tp)[0])
            parser.add_argument(flag, dest=f.name, type=elem, nargs="+", choices=choices,
                                default=default, required=not has_default, help=help_text)
        else:
            elem, choices = _scalar_type(tp)
            shown = f" (default: {default})" if default is not None and has_default else ""
            parser.add_argument(flag, dest=f.name, type=elem, choices=choices, default=default,
                                required=not has_default, help=help_text + shown)


def dataclass_from_namespace(cls: type, ns: argparse.Namespace):
    values = {}
    for f in dataclasses.fields(cls):
        v = getattr(ns, f.name)
        if isinstance(v, list):
            v = tuple(v)
        values[f.name] = v
    return cls(**values)
