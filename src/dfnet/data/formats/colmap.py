"""COLMAP sparse models, text (``cameras.txt images.txt points3D.txt``) and binary (``.bin``).

The model folder is the first of ``sparse/0``, ``sparse``, the root that holds ``cameras.{txt,bin}``
(text preferred when both exist); images are looked up in ``images/`` beside ``sparse`` (names are
``images/<NAME>``). Camera models: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV; the
distortion parameters are kept in COLMAP's order (``k`` / ``k1 k2`` / ``k1 k2 p1 p2``), padded with
zeros to the scene's widest model, not applied. Poses are world-to-camera ``(q, t)``, converted to
camera-to-world (OpenCV axes, COLMAP's world frame). Points (``points3D``) are kept for near/far.
Frames are sorted by image name; only the split ``all``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dfnet.data.formats._colmap_io import read_binary_model, read_text_model
from dfnet.data.formats._common import scene_from_lists
from dfnet.data.scene import Scene

NAME = "colmap"
MODELS = {  # name -> (model id, focal/pp parameters, distortion count)
    "SIMPLE_PINHOLE": (0, 3, 0),
    "PINHOLE": (1, 4, 0),
    "SIMPLE_RADIAL": (2, 3, 1),
    "RADIAL": (3, 3, 2),
    "OPENCV": (4, 4, 4),
}


def model_dir(root: Path) -> Path | None:
    for d in (root / "sparse" / "0", root / "sparse", root):
        if (d / "cameras.txt").is_file() or (d / "cameras.bin").is_file():
            return d
    return None


def detect(root: Path) -> bool:
    return model_dir(root) is not None


def looked_for() -> str:
    return "COLMAP: sparse/0/, sparse/ or ./ with cameras.{txt,bin} images.{txt,bin}"


def pinhole(model: str, params: np.ndarray) -> tuple[tuple[float, float, float, float], np.ndarray]:
    """(fx, fy, cx, cy) and the distortion coefficients of a COLMAP camera."""
    if model in ("PINHOLE", "OPENCV"):
        fx, fy, cx, cy = params[:4]
        return (fx, fy, cx, cy), params[4:]
    f, cx, cy = params[:3]
    return (f, f, cx, cy), params[3:]


def parse(root: Path, *, intrinsics=None, trainskip: int = 1, testskip: int = 1, skip_missing: bool = False) -> Scene:
    root = Path(root)
    mdir = model_dir(root)
    assert mdir is not None
    text = (mdir / "cameras.txt").is_file()
    cameras, images, points = read_text_model(mdir, MODELS) if text else read_binary_model(mdir, MODELS)
    base = root / "images" if (root / "images").is_dir() else mdir.parent.parent / "images"
    prefix = base.relative_to(root).as_posix() + "/" if base.is_relative_to(root) else ""
    images = sorted(images, key=lambda im: im["name"])
    if skip_missing:
        images = [im for im in images if (base / im["name"]).is_file()]
    ks, dist, hws, poses, names = [], [], [], [], []
    model_names = set()
    for im in images:
        cam = cameras[im["camera_id"]]
        k, d = pinhole(cam["model"], cam["params"])
        model_names.add(cam["model"])
        ks.append(intrinsics if intrinsics is not None else k)
        dist.append(d)
        hws.append((cam["height"], cam["width"]))
        poses.append(im["world_from_cam"])
        names.append(prefix + im["name"])
    width = max((len(d) for d in dist), default=0)
    distortion = np.asarray([np.pad(d, (0, width - len(d))) for d in dist]).reshape(len(dist), width) if width else None
    model = model_names.pop() if len(model_names) == 1 else ("MIXED" if model_names else "PINHOLE")
    return scene_from_lists(
        root,
        NAME,
        names,
        poses,
        ks,
        hws,
        {},
        camera_model=model,
        distortion=distortion,
        points=points,
    )
