"""A small dataclass -> argparse bridge: each subcommand is a frozen dataclass of its options.

Field rules: ``name`` becomes ``--name`` (underscores -> hyphens); a ``bool`` becomes the pair
``--name/--no-name``; a ``Literal`` becomes a choice; ``X | None`` means optional; a field made with
``arg(positional=True)`` is positional, and a ``tuple[X, ...]`` positional takes one or more values.

Choices that a config module defines are not typed again here: ``arg(choices=Choices("module:Name"))``
names the ``Literal`` type, ``PRESETS`` dict or config field (``"module:Class.field"``) they come from. They
are resolved on first use (parsing or ``--help`` of that command), so ``dfnet --help`` imports no library.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, get_args, get_origin


class Choices(Sequence):
    """The allowed values of an option, read from the library when first needed.

    ``ref`` is ``"module:Name"`` (a ``Literal`` type alias, a dict such as ``PRESETS`` (its keys), or a
    sequence) or ``"module:Class.field"`` (the ``Literal`` of a dataclass field, ``X | None`` unwrapped).
    ``extra`` values come first (e.g. ``"auto"`` before a stage's presets)."""

    def __init__(self, ref: str, *extra: str):
        self.ref, self.extra = ref, tuple(extra)
        self._values: tuple | None = None

    def values(self) -> tuple:
        if self._values is None:
            module, _, path = self.ref.partition(":")
            obj: Any = importlib.import_module(module)
            for part in path.split("."):
                if isinstance(obj, type) and dataclasses.is_dataclass(obj):
                    obj = _unwrap_optional(typing.get_type_hints(obj)[part])[0]
                else:
                    obj = getattr(obj, part)
            if isinstance(obj, Mapping):
                found = tuple(obj)
            elif get_origin(obj) is Literal:
                found = get_args(obj)
            elif isinstance(obj, tuple | list):
                found = tuple(obj)
            else:
                raise TypeError(f"{self.ref}: not a Literal, a dict or a sequence of choices")
            self._values = self.extra + tuple(v for v in found if v not in self.extra)
        return self._values

    def __getitem__(self, i):
        return self.values()[i]

    def __len__(self) -> int:
        return len(self.values())

    def __iter__(self) -> Iterator:
        return iter(self.values())

    def __contains__(self, v: object) -> bool:
        return v in self.values()


def arg(
    default: Any = dataclasses.MISSING, *, help: str = "", positional: bool = False, choices: Choices | None = None
) -> Any:
    """A dataclass field with CLI help text (and optionally positional, or with lazily read ``choices``)."""
    meta = {"help": help, "positional": positional, "choices": choices}
    if isinstance(default, list | dict | set):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def refine_matching_arg() -> Any:
    """``--refine-matching`` of the commands that refine (``dfnet eval``, ``dfnet localize``)."""
    return arg(
        None,
        help="loss of the refinement (default: the run's own; photometric: RGB error against the render)",
        choices=Choices("dfnet.localization.matching:MatchingKind"),
    )


def refine_render_scale_arg() -> Any:
    """``--refine-render-scale`` of the commands that refine."""
    return arg(None, help="render size of the refinement, a fraction of the input size per side (default: the run's)")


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
                parser.add_argument(
                    f.name,
                    type=elem,
                    choices=choices,
                    help=help_text,
                    nargs="?" if has_default else None,
                    default=default,
                )
            continue
        flag = "--" + f.name.replace("_", "-")
        if tp is bool:
            parser.add_argument(
                flag, dest=f.name, action=argparse.BooleanOptionalAction, default=default, help=help_text
            )
        elif get_origin(tp) is tuple:
            elem, choices = _scalar_type(get_args(tp)[0])
            parser.add_argument(
                flag,
                dest=f.name,
                type=elem,
                nargs="+",
                choices=choices,
                default=default,
                required=not has_default,
                help=help_text,
            )
        else:
            elem, choices = _scalar_type(tp)
            extra = {}
            if f.metadata.get("choices") is not None:  # a metavar, so that adding the option reads no choices
                choices = f.metadata["choices"]
                extra = {"metavar": f.name.upper()}
                help_text += " (%(choices)s)"
            shown = f" (default: {default})" if default is not None and has_default else ""
            parser.add_argument(
                flag,
                dest=f.name,
                type=elem,
                choices=choices,
                default=default,
                required=not has_default,
                help=help_text + shown,
                **extra,
            )


def dataclass_from_namespace(cls: type, ns: argparse.Namespace):
    values = {}
    for f in dataclasses.fields(cls):
        v = getattr(ns, f.name)
        if isinstance(v, list):
            v = tuple(v)
        values[f.name] = v
    return cls(**values)


def check_numbers(option: str, values: tuple[float, ...] | None, names: tuple[str, ...]) -> None:
    """A multi-number option (``--size H W``, ``--intrinsics fx fy cx cy``) has one value per name when given."""
    if values is not None and len(values) != len(names):
        from dfnet.errors import ConfigError

        raise ConfigError(f"{option} takes {len(names)} numbers ({' '.join(names)}), got {list(values)}")


def chosen_preset(presets: Mapping[str, Any], name: str, data: str | Path, device: str | None) -> str:
    """``name``, or for 'auto' the preset :func:`dfnet.config.auto_preset` picks for the dataset at ``data``
    (its :func:`dfnet.data.scene.scene_kind`) on ``device`` (CUDA or not)."""
    if name != "auto":
        return name
    from dfnet.config import auto_preset
    from dfnet.data.loading import detect_format
    from dfnet.data.scene import scene_kind
    from dfnet.device import pick_device

    return auto_preset(presets, scene_kind(detect_format(Path(data)), data), pick_device(device).type == "cuda")
