"""One config dialect for every stage: ``to_dict`` / ``from_dict`` and named presets.

Every stage config (``NerfTrainConfig``, ``DfnetConfig``, ``FinetuneConfig``, ``DemoConfig``) is a frozen
dataclass that subclasses :class:`Config`, so all of them are written, read back and picked the same way:

- ``cfg.to_dict()``: JSON-ready values (nested configs become dicts; JSON writes tuples as lists).
- ``Cls.from_dict(d)``: the inverse. Lists come back as tuples, nested dataclass fields are rebuilt, a
  missing key takes the field's default, and an unknown key raises :class:`ConfigError` naming it. The
  only keys dropped silently are a class's ``RETIRED`` ones: options that older run folders saved and
  that no longer exist (each class lists its own). A class whose saved layout changed maps the old
  layout onto the new one in ``_upgrade``.
- ``cfg.override(**changes)``: the config with some fields replaced; ``None`` keeps the current value (so
  unset CLI flags pass straight through), an unknown name raises :class:`ConfigError`.
- ``preset(PRESETS, name, **changes)``: a named preset with overrides; an unknown name raises
  :class:`ConfigError` listing the choices.

Base layer: imports only :mod:`dfnet.errors` and the standard library.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

from dfnet.errors import ConfigError

C = TypeVar("C", bound="Config")


def _dataclass_in(tp: Any) -> type | None:
    """The dataclass type of a field annotation (``X`` or ``X | None``), else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        tp = inner[0] if len(inner) == 1 else None
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def _tuples(v: Any) -> Any:
    """JSON lists back to (nested) tuples."""
    return tuple(_tuples(x) for x in v) if isinstance(v, list | tuple) else v


def build(cls: type, d: Mapping[str, Any], *, what: str | None = None, retired: frozenset[str] = frozenset()) -> Any:
    """The dataclass ``cls`` from a dict: the rules of :meth:`Config.from_dict` for any dataclass."""
    if not isinstance(d, Mapping):
        raise ConfigError(f"{what or cls.__name__}: expected a dict of options, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names - retired)
    if unknown:
        raise ConfigError(f"unknown {what or cls.__name__} options {unknown}; expected some of {sorted(names)}")
    hints = typing.get_type_hints(cls)
    values = {}
    for k, v in d.items():
        if k not in names:
            continue
        sub = _dataclass_in(hints[k])
        if sub is not None and isinstance(v, Mapping):
            values[k] = sub.from_dict(v) if issubclass(sub, Config) else build(sub, v)
        else:
            values[k] = _tuples(v)
    return cls(**values)


class Config:
    """Mixin of every stage config (a frozen dataclass): ``to_dict``, ``from_dict``, ``override``."""

    LABEL: ClassVar[str] = ""
    """What the options are called in error messages, e.g. 'NeRF training'."""
    RETIRED: ClassVar[frozenset[str]] = frozenset()
    """Keys older run folders saved for options that no longer exist; ``from_dict`` drops them."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def _upgrade(cls, d: dict[str, Any]) -> dict[str, Any]:
        """Map an older saved layout onto the current fields (default: unchanged)."""
        return d

    @classmethod
    def from_dict(cls: type[C], d: Mapping[str, Any]) -> C:
        if not isinstance(d, Mapping):
            raise ConfigError(f"{cls._what()}: expected a dict of options, got {type(d).__name__}")
        return build(cls, cls._upgrade(dict(d)), what=cls._what(), retired=cls.RETIRED)

    def override(self: C, **changes: Any) -> C:
        changes = {k: v for k, v in changes.items() if v is not None}
        names = {f.name for f in dataclasses.fields(self)}  # type: ignore[arg-type]
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ConfigError(f"unknown {self._what()} options {unknown}; expected some of {sorted(names)}")
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    @classmethod
    def _what(cls) -> str:
        return cls.LABEL or cls.__name__


def preset(presets: Mapping[str, C], name: str, **changes: Any) -> C:
    """``presets[name]`` with ``changes`` applied (see :meth:`Config.override`; ``None`` values keep the preset's)."""
    if name not in presets:
        kind = next(iter(presets.values()))._what() if presets else "config"
        raise ConfigError(f"unknown {kind} preset {name!r}; expected one of {', '.join(sorted(presets))}")
    return presets[name].override(**changes)


def auto_preset(presets: Mapping[str, Any], kind: str, cuda: bool) -> str:
    """The preset ``--preset auto`` picks, for every stage: the one place that decides.

    ``kind`` is the dataset's :data:`dfnet.data.scene.SceneKind` ('7scenes', 'cambridge', 'synthetic',
    'other'), ``cuda`` whether the stage runs on a GPU. A ``dfnet make-scene`` folder gets 'synthetic' (or the
    stage's 'cpu' preset when it has no 'synthetic' one); real data without a GPU gets the stage's 'cpu'
    preset where it has one; otherwise 'cambridge' for Cambridge, '7scenes' for the rest (a stage without
    those, fine-tuning, gets 'paper').
    """
    if kind == "synthetic":
        wanted: tuple[str, ...] = ("synthetic", "cpu")
    elif not cuda and "cpu" in presets:
        wanted = ("cpu",)
    elif kind == "cambridge":
        wanted = ("cambridge", "7scenes", "paper")
    else:
        wanted = ("7scenes", "paper")
    for name in wanted:
        if name in presets:
            return name
    raise ConfigError(
        f"no preset for {kind!r} data (tried {', '.join(wanted)}); choose one of {', '.join(sorted(presets))}"
    )
