"""The DSAC*/ACE layout: ``{train,test}/{rgb,poses,calibration}/`` (what DFNet's Cambridge loader reads).

``rgb/<stem>.{png,jpg}``, ``poses/<stem>.txt`` (4x4 camera-to-world, OpenCV axes) and optionally
``calibration/<stem>.txt`` (one focal length in pixels, or a 3x3 K). Frames are paired by file stem
(an image without a pose, or a pose without an image, is an error). Without calibration files the
focal is DFNet's 744 px at 480 px height scaled to the image height; the principal point is the image
centre. Image size: the first image header of each split. ``trainskip``/``testskip``: ``[::k]``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dfnet.data.formats._common import pose_from_4x4, read_number_grid, scene_from_lists
from dfnet.data.images import image_size
from dfnet.data.scene import Scene
from dfnet.errors import DataError

NAME = "dsacstar"
IMAGE_EXT = {".png", ".jpg", ".jpeg"}
DEFAULT_FOCAL_AT_480 = 744.0


def detect(root: Path) -> bool:
    return any((root / s / "rgb").is_dir() and (root / s / "poses").is_dir() for s in ("train", "test"))


def looked_for() -> str:
    return "DSAC*/ACE: {train,test}/{rgb,poses}/"


def _pairs(split_dir: Path) -> list[tuple[str, Path, Path]]:
    rgb = {p.stem: p for p in (split_dir / "rgb").iterdir() if p.suffix.lower() in IMAGE_EXT}
    poses = {p.stem: p for p in (split_dir / "poses").iterdir() if p.suffix.lower() == ".txt"}
    for stem, p in sorted(rgb.items()):
        if stem not in poses:
            raise DataError(p, f"image without a pose: expected {split_dir / 'poses' / (stem + '.txt')}")
    for stem, p in sorted(poses.items()):
        if stem not in rgb:
            raise DataError(p, f"pose without an image: expected {split_dir / 'rgb' / stem}.png or .jpg")
    if not poses:
        raise DataError(split_dir, "no frames: expected rgb/<name>.png and poses/<name>.txt")
    return [(s, rgb[s], poses[s]) for s in sorted(poses)]


def _calibration(path: Path, hw: tuple[int, int]) -> tuple[float, float, float, float]:
    v = read_number_grid(path, (1, 9))
    if v.size == 1:
        f, fy, cx, cy = v[0], v[0], hw[1] / 2, hw[0] / 2
    else:
        k = v.reshape(3, 3)
        f, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if f <= 0 or fy <= 0:
        raise DataError(path, f"expected a positive focal length, found {f}")
    return float(f), float(fy), float(cx), float(cy)


def parse(root: Path, *, intrinsics=None, trainskip: int = 1, testskip: int = 1, skip_missing: bool = False) -> Scene:
    root = Path(root)
    names, poses, ks, hws, splits = [], [], [], [], {}
    for split, skip in (("train", trainskip), ("test", testskip)):
        d = root / split
        if not ((d / "rgb").is_dir() and (d / "poses").is_dir()):
            continue
        frames = _pairs(d)[::skip]
        hw = image_size(frames[0][1])
        splits[split] = np.arange(len(names), len(names) + len(frames))
        for stem, rgb, pose in frames:
            names.append(rgb.relative_to(root).as_posix())
            poses.append(pose_from_4x4(pose, read_number_grid(pose, (12, 16))))
            hws.append(hw)
            calib = d / "calibration" / f"{stem}.txt"
            if intrinsics is not None:
                ks.append(intrinsics)
            elif calib.is_file():
                ks.append(_calibration(calib, hw))
            else:
                f = DEFAULT_FOCAL_AT_480 * hw[0] / 480.0
                ks.append((f, f, hw[1] / 2, hw[0] / 2))
    return scene_from_lists(
        root,
        NAME,
        names,
        poses,
        ks,
        hws,
        splits,
        sequence=tuple(n.split("/")[-1].split("_")[0] if "_" in n.split("/")[-1] else "" for n in names),
    )
