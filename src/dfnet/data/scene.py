"""The one ``Scene`` type every dataset parser returns."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from dfnet.data.normalization import Normalization
from dfnet.errors import DataError

OUTDOOR_FORMATS: frozenset[str] = frozenset({"cambridge", "dsacstar"})
"""Formats of outdoor scenes (Cambridge Landmarks in its own or in DSAC*'s layout): the one list behind
:attr:`Scene.outdoor` (outdoor accuracy thresholds, Cambridge presets, the 'paper' protocol's skip)."""

SceneKind = Literal["7scenes", "cambridge", "synthetic", "other"]
"""What ``--preset auto`` looks at: 7-Scenes, Cambridge (either layout), a ``dfnet make-scene`` folder, or
anything else (a COLMAP / nerfstudio / LLFF capture)."""


def scene_kind(format: str, root: str | Path) -> SceneKind:
    """The kind of the dataset at ``root`` read by the parser ``format`` (see :data:`SceneKind`)."""
    if (Path(root) / "scene.json").is_file():
        return "synthetic"
    if format in OUTDOOR_FORMATS:
        return "cambridge"
    return "7scenes" if format == "7scenes" else "other"


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Scene:
    """A dataset: images, ground-truth poses, per-frame intrinsics, splits and the frame normalisation.

    Arrays are read-only. Poses are in the dataset's raw metric frame with OpenCV camera axes (see
    :mod:`dfnet.geometry`); use ``normalization.to_frame`` for the APR or NeRF frame.

    Shape: world_from_cam_raw (N, 3, 4) float64; intrinsics (N, 4) as (fx, fy, cx, cy) in pixels of the
    full-size image; image_hw (N, 2) as (H, W).
    """

    root: Path
    format: str
    """Parser that read it: '7scenes', 'cambridge', 'dsacstar', 'nerfstudio', 'colmap', 'llff'."""
    names: tuple[str, ...]
    """Image paths relative to ``root`` (the key for matching pose files)."""
    world_from_cam_raw: np.ndarray
    """Camera-to-world in the dataset's raw metric frame (OpenCV axes)."""
    intrinsics: np.ndarray
    image_hw: np.ndarray
    splits: dict[str, np.ndarray]
    """Split name -> frame indices. Always has 'all'."""
    normalization: Normalization
    camera_model: str = "PINHOLE"
    distortion: np.ndarray | None = None
    """(N, k) distortion coefficients in the camera model's order (kept, not applied)."""
    points: np.ndarray | None = None
    """(P, 3) sparse 3-D points in the raw frame, when the format has them."""
    sequence: tuple[str, ...] = field(default=())
    """Per-frame sequence name, when the format has sequences."""

    def __post_init__(self):
        n = len(self.names)
        for name, arr, shape in [
            ("world_from_cam_raw", self.world_from_cam_raw, (n, 3, 4)),
            ("intrinsics", self.intrinsics, (n, 4)),
            ("image_hw", self.image_hw, (n, 2)),
        ]:
            if arr.shape != shape:
                raise ValueError(f"Scene.{name} has shape {arr.shape}, expected {shape}")
        object.__setattr__(self, "world_from_cam_raw", _frozen(np.asarray(self.world_from_cam_raw, np.float64)))
        object.__setattr__(self, "intrinsics", _frozen(np.asarray(self.intrinsics, np.float64)))
        object.__setattr__(self, "image_hw", _frozen(np.asarray(self.image_hw, np.int64)))
        object.__setattr__(self, "distortion", _frozen(self.distortion))
        object.__setattr__(self, "points", _frozen(self.points))
        splits = {k: _frozen(np.asarray(v, np.int64)) for k, v in self.splits.items()}
        splits.setdefault("all", _frozen(np.arange(n)))
        object.__setattr__(self, "splits", splits)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def outdoor(self) -> bool:
        """An outdoor scene (:data:`OUTDOOR_FORMATS`): evaluated with the outdoor thresholds too."""
        return self.format in OUTDOOR_FORMATS

    @property
    def kind(self) -> SceneKind:
        return scene_kind(self.format, self.root)

    def image_path(self, i: int) -> Path:
        return self.root / self.names[i]

    def split(self, name: str) -> np.ndarray:
        """Frame indices of a split; a clear error lists the splits there are."""
        if name not in self.splits:
            raise DataError(self.root, f"no split {name!r}; this scene has {sorted(self.splits)}")
        return self.splits[name]

    def poses(self, split: str = "all", frame: str = "raw") -> np.ndarray:
        """Camera-to-world (n, 3, 4) of a split in the 'raw', 'apr' or 'nerf' frame."""
        return self.normalization.to_frame(self.world_from_cam_raw[self.split(split)], frame)

    def with_normalization(self, normalization: Normalization) -> Scene:
        return replace(self, normalization=normalization)
