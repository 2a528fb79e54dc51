"""Typed run folders: what a stage saved in ``RUN/config.json``, read back by every later stage and report.

One frozen dataclass per stage (:class:`NerfRun`, :class:`DfnetRun` (the PoseNet-style baseline is a DFNet
run too), :class:`FinetuneRun`), written by :func:`write_run` and read by :func:`load_run`; nothing else
opens ``config.json``. Each holds the stage's resolved options (``config``, the stage config's ``to_dict()``),
the dataset it was trained on, the runs it came from, and the sizes and split rule later stages need.

``config.json`` layout (one key per thing; every run written by this code loads)::

    {"stage": "nerf",     "config": {...}, "data": DATA, "hw": [H, W]}
    {"stage": "dfnet",    "config": {...}, "data": DATA, "nerf": NERF_RUN | null}
    {"stage": "finetune", "config": {...}, "data": DATA, "nerf": NERF_RUN, "dfnet_run": DFNET_RUN,
     "dfnet": {the DFNet run's own config.json}, "protocol": P, "unlabeled": {...}, "input_hw": [H, W]}

plus an optional ``"label"`` (the method name reports show). Older fine-tuning runs also saved the NeRF-H
run a second time under another key; it is ignored.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from dfnet.atomic import atomic_write_json
from dfnet.errors import ConfigError

__all__ = [
    "STAGES",
    "DfnetRun",
    "FinetuneRun",
    "NerfRun",
    "RetrievalRun",
    "Run",
    "load_run",
    "run_from_json",
    "write_run",
]

STAGES = ("nerf", "dfnet", "finetune", "retrieval")
"""Stage names as written in ``config.json``."""


def _hw(value: Any, where: str, key: str) -> tuple[int, int]:
    if not (isinstance(value, list | tuple) and len(value) == 2):
        raise ConfigError(f"{where}: {key!r} must be [H, W], found {value!r}")
    return int(value[0]), int(value[1])


def _path(value: Any) -> Path | None:
    return None if value is None else Path(value)


PAPER_PROTOCOL_SUFFIX = " (paper protocol)"
"""Appended to the method name of a fine-tuning that trained on test frames (every 5th, unlabeled)."""


@dataclass(frozen=True, kw_only=True)
class Run:
    """What every run folder records. Each stage's class adds ``input_hw`` (the (H, W) of the images it
    trained on) and ``render_hw`` (the size NeRF-H renders at for it)."""

    stage: ClassVar[str] = ""
    path: Path
    """The run folder."""
    config: Mapping[str, Any]
    """The stage's resolved options (its config's ``to_dict()``)."""
    data: Path | None
    """The dataset the run was trained on."""
    label: str | None = None
    """Explicit method name for reports (None: from the stage and its options, see :attr:`method`)."""

    @property
    def file(self) -> Path:
        return self.path / "config.json"

    def option(self, key: str) -> Any:
        """A required option of ``config``; a clear error naming the file when it is missing."""
        if self.config.get(key) is None:
            raise ConfigError(f"{self.file}: no {key!r} in its 'config' (a {self.stage} run written by older code?)")
        return self.config[key]

    @property
    def split_rule(self) -> str:
        """How the dataset's frames were split into train and test ('files' unless the run chose another)."""
        return str(self.config.get("split_rule") or "files")

    @property
    def method(self) -> str:
        """The method name of the run in reports."""
        return self.label or self._default_method()

    def _default_method(self) -> str:
        raise NotImplementedError

    def _common_json(self) -> dict[str, Any]:
        return {"stage": self.stage, "config": dict(self.config), "data": None if self.data is None else str(self.data)}

    def to_json(self) -> dict[str, Any]:
        out = self._common_json() | self._stage_json()
        if self.label is not None:
            out["label"] = self.label
        return out

    def _stage_json(self) -> dict[str, Any]:
        return {}


@dataclass(frozen=True, kw_only=True)
class NerfRun(Run):
    """A NeRF-H (or NeRF-W) run: ``model.pt`` is what :func:`dfnet.models.nerfh.load_nerf` reads."""

    stage: ClassVar[str] = "nerf"
    hw: tuple[int, int]
    """(H, W) the field was trained at."""

    @property
    def input_hw(self) -> tuple[int, int]:
        return self.hw

    @property
    def render_hw(self) -> tuple[int, int]:
        return self.hw

    def _default_method(self) -> str:
        return "NeRF-W (frame codes)" if self.config.get("appearance") == "frame" else "NeRF-H"

    def _stage_json(self) -> dict[str, Any]:
        return {"hw": list(self.hw)}

    @classmethod
    def _from_json(cls, path: Path, d: Mapping[str, Any], where: str) -> NerfRun:
        return cls(
            path=path,
            config=d["config"],
            data=_path(d.get("data")),
            label=d.get("label"),
            hw=_hw(_required(d, "hw", where), where, "hw"),
        )


@dataclass(frozen=True, kw_only=True)
class DfnetRun(Run):
    """A DFNet run, or the PoseNet-style baseline (no render pairs, no RVS)."""

    stage: ClassVar[str] = "dfnet"
    nerf: Path | None = None
    """The NeRF-H run it rendered with (None: neither render pairs nor RVS)."""

    @property
    def input_hw(self) -> tuple[int, int]:
        return _hw(self.option("input_hw"), str(self.file), "input_hw")

    @property
    def render_hw(self) -> tuple[int, int]:
        return _hw(self.option("render_hw"), str(self.file), "render_hw")

    @property
    def baseline(self) -> bool:
        """Trained on real images alone (the PoseNet-style baseline)."""
        return self.config.get("render_pairs") is False and self.config.get("rvs") is False

    def _default_method(self) -> str:
        return "PoseNet-style baseline" if self.baseline else "DFNet"

    def _stage_json(self) -> dict[str, Any]:
        return {"nerf": None if self.nerf is None else str(self.nerf)}

    @classmethod
    def _from_json(cls, path: Path, d: Mapping[str, Any], where: str) -> DfnetRun:
        return cls(
            path=path, config=d["config"], data=_path(d.get("data")), label=d.get("label"), nerf=_path(d.get("nerf"))
        )


@dataclass(frozen=True, kw_only=True)
class FinetuneRun(Run):
    """A DFNet_dm run: a DFNet run fine-tuned by direct matching (loadable like a DFNet run)."""

    stage: ClassVar[str] = "finetune"
    nerf: Path
    """The NeRF-H run it matched against."""
    dfnet_run: Path
    """The run it was fine-tuned from."""
    source: DfnetRun | FinetuneRun
    """That run's record, as it was when fine-tuning started."""
    protocol: str
    """'clean' or 'paper' (where the unlabeled images came from)."""
    unlabeled: Mapping[str, Any] = field(default_factory=dict)
    """Which unlabeled frames were used (``UnlabeledSet.describe()``)."""
    input_hw: tuple[int, int]
    """(H, W) of the images the model takes (its source run's)."""
    extractor_run: Path | None = None
    """The DFNet run whose model was the frozen feature extractor G, when it was not ``dfnet_run``'s own."""

    @property
    def render_hw(self) -> tuple[int, int]:
        scale = float(self.option("render_scale"))
        return max(1, round(self.input_hw[0] * scale)), max(1, round(self.input_hw[1] * scale))

    @property
    def split_rule(self) -> str:
        return str(self.config.get("split_rule") or self.source.split_rule)

    def _default_method(self) -> str:
        name = "Direct-PN+U-style (photometric)" if self.config.get("matching") == "photometric" else "DFNet_dm"
        return name + (PAPER_PROTOCOL_SUFFIX if self.protocol == "paper" else "")

    def _stage_json(self) -> dict[str, Any]:
        return {
            "nerf": str(self.nerf),
            "dfnet_run": str(self.dfnet_run),
            "dfnet": self.source.to_json(),
            "protocol": self.protocol,
            "unlabeled": dict(self.unlabeled),
            "input_hw": list(self.input_hw),
            **({"extractor_run": str(self.extractor_run)} if self.extractor_run else {}),
        }

    @classmethod
    def _from_json(cls, path: Path, d: Mapping[str, Any], where: str) -> FinetuneRun:
        src_path = Path(_required(d, "dfnet_run", where))
        source = run_from_json(src_path, _required(d, "dfnet", where), f"{where} ('dfnet')")
        if not isinstance(source, DfnetRun | FinetuneRun):
            raise ConfigError(f"{where}: 'dfnet' must describe a DFNet run, found a {source.stage!r} run")
        return cls(
            path=path,
            config=d["config"],
            data=_path(d.get("data")),
            label=d.get("label"),
            nerf=Path(_required(d, "nerf", where)),
            dfnet_run=src_path,
            source=source,
            protocol=str(_required(d, "protocol", where)),
            unlabeled=d.get("unlabeled") or {},
            input_hw=_hw(_required(d, "input_hw", where), where, "input_hw"),
            extractor_run=_path(d.get("extractor_run")),
        )


@dataclass(frozen=True, kw_only=True)
class RetrievalRun(Run):
    """An image-retrieval baseline (:mod:`dfnet.evaluation.retrieval`): ``bank.pt`` holds the training
    descriptors and poses; ``config`` its ``RetrievalConfig`` (with the ``input_hw`` it described images at)."""

    stage: ClassVar[str] = "retrieval"

    @property
    def input_hw(self) -> tuple[int, int]:
        return _hw(self.option("input_hw"), str(self.file), "input_hw")

    @property
    def render_hw(self) -> tuple[int, int]:
        return self.input_hw

    def _default_method(self) -> str:
        return f"retrieval ({self.config.get('descriptor', 'imagenet')} descriptor)"

    @classmethod
    def _from_json(cls, path: Path, d: Mapping[str, Any], where: str) -> RetrievalRun:
        return cls(path=path, config=d["config"], data=_path(d.get("data")), label=d.get("label"))


_CLASSES: dict[str, type[NerfRun | DfnetRun | FinetuneRun | RetrievalRun]] = {
    c.stage: c for c in (NerfRun, DfnetRun, FinetuneRun, RetrievalRun)
}


def _required(d: Mapping[str, Any], key: str, where: str) -> Any:
    if d.get(key) is None:
        raise ConfigError(f"{where}: no {key!r} entry (a {d.get('stage')} run written by older code?)")
    return d[key]


def run_from_json(path: str | Path, d: Any, where: str | None = None) -> NerfRun | DfnetRun | FinetuneRun:
    """The run record of folder ``path`` from its parsed ``config.json`` ``d`` (``where`` names it in errors)."""
    path = Path(path)
    where = where or str(path / "config.json")
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: expected a JSON object, found {type(d).__name__}")
    cls = _CLASSES.get(d.get("stage"))  # type: ignore[arg-type]
    if cls is None:
        raise ConfigError(f"{where}: unknown stage {d.get('stage')!r}; expected one of {list(STAGES)}")
    if not isinstance(d.get("config"), Mapping):
        raise ConfigError(f"{where}: no 'config' object (the stage's resolved options)")
    run = cls._from_json(path, d, where)
    try:  # fail here, naming the file, rather than in a later reader
        run.input_hw, run.render_hw  # noqa: B018
    except ConfigError as e:
        if where == str(run.file):
            raise
        raise ConfigError(f"{where}: {e}") from None
    return run


def load_run(path: str | Path, *stages: str) -> NerfRun | DfnetRun | FinetuneRun:
    """Read run folder ``path``; with ``stages``, check it is a run of one of them."""
    path = Path(path)
    file = path / "config.json"
    if not file.is_file():
        raise ConfigError(f"{path}: not a run folder (no config.json)")
    try:
        d = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ConfigError(f"{file}: not valid JSON: {e}") from None
    run = run_from_json(path, d)
    if stages and run.stage not in stages:
        raise ConfigError(f"{path}: expected a {' or '.join(repr(s) for s in stages)} run, found a {run.stage!r} run")
    return run


def write_run(run: Run) -> Path:
    """Save ``run`` as ``RUN/config.json`` (atomically; creates the folder). Returns the folder."""
    run.path.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run.file, run.to_json())
    return run.path
