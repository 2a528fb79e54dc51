"""LLFF ``poses_bounds.npy``: (N, 17) rows of a 3x5 matrix ``[R | t | (h, w, f)]`` then near, far.

LLFF's rotation columns are the camera axes [down, right, back]; they become OpenCV
[right, down, forward] = [col1, col0, -col2]; the world frame is kept. Intrinsics: ``f, f, w/2, h/2``
from the ``hwf`` column (scaled when ``images/`` holds images of another size: only the first image's
header is read). Images: the sorted files of ``images/``, one per row. The per-image near/far
bounds feed the automatic near/far (:func:`depth_samples`). Only the split ``all``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dfnet.data.formats._common import check_rotation
from dfnet.data.images import image_size
from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene
from dfnet.errors import DataError

NAME = "llff"
IMAGE_EXT = {".png", ".jpg", ".jpeg"}


def detect(root: Path) -> bool:
    return (root / "poses_bounds.npy").is_file()


def looked_for() -> str:
    return "LLFF: poses_bounds.npy"


def read_poses_bounds(path: Path) -> np.ndarray:
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            fmt = np.lib.format
            reader = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, _, dtype = reader(fh)
            left = path.stat().st_size - fh.tell()
        if dtype.hasobject or int(np.prod(shape, dtype=np.float64)) * dtype.itemsize > left:
            raise ValueError(f"header declares {dtype} {shape}, which does not fit the {left} bytes that follow")
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except Exception as e:  # noqa: BLE001 - the .npy header is parsed with ast; any failure means a corrupt file
        raise DataError(path, f"not a readable .npy array: {type(e).__name__}: {str(e)[:120]}") from None
    if arr.ndim != 2 or arr.shape[1] != 17 or arr.shape[0] == 0 or not np.issubdtype(arr.dtype, np.number):
        raise DataError(path, f"expected a numeric (N, 17) array, found {arr.dtype} {arr.shape}")
    arr = arr.astype(np.float64)
    bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
    if len(bad):
        raise DataError(path, f"row {bad[0]} (frame {bad[0]}) has non-finite values")
    return arr


def parse(root: Path, *, intrinsics=None, trainskip: int = 1, testskip: int = 1, skip_missing: bool = False) -> Scene:
    root = Path(root)
    path = root / "poses_bounds.npy"
    arr = read_poses_bounds(path)
    n = len(arr)
    m = arr[:, :15].reshape(n, 3, 5)
    poses = np.concatenate([m[:, :, 1:2], m[:, :, 0:1], -m[:, :, 2:3], m[:, :, 3:4]], axis=2)
    for i in range(n):
        check_rotation(path, poses[i, :, :3], what=f"frame {i} rotation")
    h, w, f = m[0, 0, 4], m[0, 1, 4], m[0, 2, 4]
    if not (h > 0 and w > 0 and f > 0):
        raise DataError(path, f"frame 0: expected positive h, w, f in column 5, found {h}, {w}, {f}")
    bounds = arr[:, 15:17]
    if np.any(bounds[:, 0] < 0) or np.any(bounds[:, 1] <= bounds[:, 0]):
        i = int(np.flatnonzero((bounds[:, 0] < 0) | (bounds[:, 1] <= bounds[:, 0]))[0])
        raise DataError(path, f"frame {i}: expected 0 <= near < far bounds, found {bounds[i]}")
    img_dir = root / "images"
    if not img_dir.is_dir():
        raise DataError(img_dir, "LLFF images folder not found (expected images/ beside poses_bounds.npy)")
    files = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_EXT)
    if len(files) != n:
        raise DataError(img_dir, f"expected {n} images (one per row of {path.name}), found {len(files)}")
    hw = (int(round(h)), int(round(w)))
    real = image_size(files[0])
    k = np.array([f, f, w / 2, h / 2])
    if real != hw:
        k = k * np.array([real[1] / w, real[0] / h, real[1] / w, real[0] / h])
        hw = real
    return Scene(
        root=root,
        format=NAME,
        names=tuple(p.relative_to(root).as_posix() for p in files),
        world_from_cam_raw=poses,
        intrinsics=np.tile(np.asarray(intrinsics if intrinsics is not None else k, dtype=np.float64), (n, 1)),
        image_hw=np.tile(np.asarray(hw), (n, 1)),
        splits={},
        normalization=Normalization.identity(),
    )


def depth_samples(scene: Scene, indices: np.ndarray) -> np.ndarray:
    """The near/far bounds of the given frames (metres, if the poses are), as depth samples."""
    arr = read_poses_bounds(scene.root / "poses_bounds.npy")
    return arr[np.asarray(indices), 15:17].ravel()
