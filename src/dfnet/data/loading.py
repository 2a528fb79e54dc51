"""``load_scene``: detect a dataset's on-disk format, parse it, attach the frame normalisation."""

from __future__ import annotations

import importlib
import logging
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np

from dfnet.data.auto_normalization import auto_normalization, depths_of_points
from dfnet.data.dfnet_setup import load_dfnet_setup
from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene
from dfnet.errors import DataError

log = logging.getLogger(__name__)

FORMATS: dict[str, str] = {
    "dsacstar": "dfnet.data.formats.cambridge_dsac",
    "cambridge": "dfnet.data.formats.cambridge",
    "nerfstudio": "dfnet.data.formats.nerfstudio",
    "colmap": "dfnet.data.formats.colmap",
    "llff": "dfnet.data.formats.llff",
    "7scenes": "dfnet.data.formats.sevenscenes",
}
"""Format name -> parser module, in auto-detection order (first whose ``detect`` says yes wins)."""


def _module(name: str) -> ModuleType | None:
    try:
        return importlib.import_module(FORMATS[name])
    except ModuleNotFoundError as e:
        if e.name == FORMATS[name]:
            return None
        raise


def detect_format(root: Path) -> str:
    """The format name of the dataset at ``root``; a DataError lists what was looked for."""
    root = Path(root)
    if not root.exists():
        raise DataError(root, "dataset folder not found")
    if root.is_file():
        raise DataError(root, "expected a dataset folder, found a file")
    looked = []
    for name in FORMATS:
        mod = _module(name)
        if mod is None:
            continue
        if mod.detect(root):
            return name
        looked.append(mod.looked_for())
    raise DataError(root, "unrecognised dataset layout; looked for: " + "; ".join(looked))


def load_scene(
    path: str | Path,
    *,
    format: str | None = None,
    dfnet_setup: str | Path | None = None,
    normalization: Normalization | None = None,
    skip_missing: bool = False,
    intrinsics: tuple[float, float, float, float] | None = None,
    trainskip: int = 1,
    testskip: int = 1,
) -> Scene:
    """Read a dataset in any supported format into a :class:`Scene`.

    ``format`` forces a parser (see :data:`FORMATS`); ``dfnet_setup`` is a folder with DFNet's
    ``pose_avg_stats.txt`` + ``world_setup.json``; ``normalization`` (e.g. a run's saved one) wins over
    both it and the automatic one (:mod:`dfnet.data.auto_normalization`). ``intrinsics`` overrides
    (fx, fy, cx, cy) in pixels of the full-size images and is kept in the scene's normalisation; without it a
    ``normalization`` that carries intrinsics applies them. ``trainskip``/``testskip`` subsample splits
    where the format has sequences. ``skip_missing`` drops frames whose image is missing (with a
    warning) instead of failing.
    """
    root = Path(path)
    if intrinsics is None and normalization is not None:
        intrinsics = normalization.intrinsics
    if trainskip < 1 or testskip < 1:
        raise ValueError("trainskip and testskip must be >= 1")
    if intrinsics is not None:
        intrinsics = tuple(float(v) for v in intrinsics)
        if len(intrinsics) != 4 or min(intrinsics[:2]) <= 0:
            raise ValueError(f"intrinsics must be (fx, fy, cx, cy) with positive focals, got {intrinsics}")
    name = format or detect_format(root)
    if name not in FORMATS:
        raise DataError(root, f"unknown format {name!r}; expected one of {sorted(FORMATS)}")
    mod = _module(name)
    if mod is None:
        raise DataError(root, f"format {name!r} is not available in this build")
    if not root.is_dir():
        raise DataError(root, "dataset folder not found")
    scene = mod.parse(root, intrinsics=intrinsics, trainskip=trainskip, testskip=testskip, skip_missing=skip_missing)
    if len(scene) == 0:
        raise DataError(root, f"no frames found ({name} layout)")
    _check_values(scene)
    if normalization is not None:
        norm = normalization
    elif dfnet_setup is not None:
        norm = load_dfnet_setup(dfnet_setup)
    else:
        train = scene.splits.get("train", scene.splits["all"])
        if len(train) == 0:
            train = scene.splits["all"]
        depths = None
        if hasattr(mod, "depth_samples"):
            depths = mod.depth_samples(scene, train)
        if depths is None and scene.points is not None and len(scene.points):
            depths = depths_of_points(scene.world_from_cam_raw[train], scene.points)
        norm = auto_normalization(scene.world_from_cam_raw[train], depths)
    if intrinsics is not None:
        norm = replace(norm, intrinsics=intrinsics)
    log.debug(
        "%s: %s scene, %d frames, splits %s, normalization %s",
        root,
        name,
        len(scene),
        {k: len(v) for k, v in scene.splits.items()},
        norm.source,
    )
    return scene.with_normalization(norm)


MAX_COORD_M = 1e7
"""Largest accepted |camera centre coordinate| (metres); beyond it a pose is corrupt, not a place."""


def _check_values(scene: Scene) -> None:
    """Every parser's output: finite poses with plausible centres, finite positive intrinsics."""
    t = scene.world_from_cam_raw[:, :, 3]
    bad = np.flatnonzero(~np.all(np.isfinite(scene.world_from_cam_raw), axis=(1, 2)) | (np.abs(t).max(1) > MAX_COORD_M))
    if len(bad):
        i = int(bad[0])
        raise DataError(
            scene.image_path(i), f"frame {i}: camera centre {t[i].tolist()} is not finite or beyond {MAX_COORD_M:g} m"
        )
    k = scene.intrinsics
    bad = np.flatnonzero(~np.all(np.isfinite(k), axis=1) | (k[:, 0] <= 0) | (k[:, 1] <= 0))
    if len(bad):
        i = int(bad[0])
        raise DataError(scene.image_path(i), f"frame {i}: intrinsics {k[i].tolist()} need finite positive focals")


def split_sizes(scene: Scene) -> dict[str, int]:
    return {k: int(len(v)) for k, v in scene.splits.items()}


def nearest_distances(a_centres: np.ndarray, b_centres: np.ndarray) -> np.ndarray:
    """For each centre in ``a`` (N, 3), the distance to its nearest centre in ``b`` (M, 3)."""
    a = np.asarray(a_centres, dtype=np.float64)
    b = np.asarray(b_centres, dtype=np.float64)
    out = np.empty(len(a))
    for i in range(0, len(a), 1024):
        d = np.linalg.norm(a[i : i + 1024, None, :] - b[None, :, :], axis=-1)
        out[i : i + 1024] = d.min(1)
    return out


_SPLIT_SOURCES = {
    "7scenes": "{root}/{Name}Split.txt",
    "cambridge": "{root}/dataset_{split}.txt",
    "dsacstar": "{root}/{split}/rgb and {root}/{split}/poses",
    "nerfstudio": "{root}/transforms_{split}.json or '{split}_filenames' in transforms.json",
}


def require_split(scene: Scene, split: str) -> np.ndarray:
    """Frame indices of ``split``; a DataError names the file that would define it and the splits there are."""
    if split in scene.splits:
        return scene.splits[split]
    where = _SPLIT_SOURCES.get(scene.format, "{root} (this format has only 'all')")
    expected = where.format(root=scene.root, split=split, Name=split.capitalize())
    hint = "; hold out every 8th frame with --split-rule llff" if split in ("train", "test") else ""
    raise DataError(
        scene.root, f"no split {split!r} (expected {expected}); this scene has {sorted(scene.splits)}{hint}"
    )
