"""Cambridge Landmarks as downloaded: ``dataset_train.txt`` / ``dataset_test.txt``.

Each file: 3 header lines, then ``ImageFile X Y Z W P Q R`` per line, with ``XYZ`` the camera centre
in the world and ``WPQR`` the world-to-camera rotation quaternion (scalar first). Converted to
camera-to-world ``[R^T | c]`` (OpenCV axes). Rows with |c| > 10000 (the dataset's known outliers)
are dropped with a warning, as the DSAC* conversion does. Images are optional (the pose lists alone
load); they are never opened unless an image size is needed.

Intrinsics: per-image focal lengths from ``reconstruction.nvm`` (VisualSFM, pixels of the 1920x1080
originals, principal point at the centre) when present, which also gives 3-D points; otherwise
DFNet's 744 px at 480 px height scaled to the image height (1674 px at 1080), centre principal point.
Image size: the first existing image's header, else 1080x1920. ``trainskip``/``testskip``: plain
``[::k]`` over each list.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from dfnet.data.formats._common import (
    check_quaternion,
    content_lines,
    parse_floats,
    read_text,
    world_from_cam_from_w2c,
)
from dfnet.data.images import image_size
from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene
from dfnet.errors import DataError

log = logging.getLogger(__name__)

NAME = "cambridge"
DEFAULT_HW = (1080, 1920)
DEFAULT_FOCAL_AT_480 = 744.0
OUTLIER_M = 10000.0
HEADER_LINES = 3


def detect(root: Path) -> bool:
    return (root / "dataset_train.txt").is_file() or (root / "dataset_test.txt").is_file()


def looked_for() -> str:
    return "Cambridge: dataset_train.txt / dataset_test.txt"


def read_pose_list(path: Path) -> list[tuple[str, np.ndarray]]:
    """(image name, camera-to-world (3, 4)) per row; DataError with the line on a malformed row."""
    text = read_text(path)
    out = []
    for lineno, line in content_lines(text):
        if lineno <= HEADER_LINES:
            continue
        fields = line.split()
        if len(fields) != 8:
            raise DataError(path, f"expected 8 fields 'ImageFile X Y Z W P Q R', found {len(fields)}", line=lineno)
        c = np.asarray(parse_floats(path, fields[1:4], lineno, "a camera centre coordinate"))
        q = parse_floats(path, fields[4:8], lineno, "a quaternion component")
        r_cw = check_quaternion(path, q, lineno)
        if np.abs(c).max() > OUTLIER_M:
            log.warning("%s:%d: dropping outlier camera %s (|centre| > %g m)", path, lineno, fields[0], OUTLIER_M)
            continue
        pose = world_from_cam_from_w2c(r_cw, -r_cw @ c)
        pose[:, 3] = c  # exact centre, no round trip
        out.append((fields[0], pose))
    if not out:
        raise DataError(path, "no pose rows after the 3 header lines (expected 'ImageFile X Y Z W P Q R')")
    return out


def read_nvm(path: Path) -> tuple[dict[str, float], np.ndarray | None]:
    """Focal length per image stem, and the 3-D points, of a VisualSFM ``.nvm`` file."""
    lines = [ln for _, ln in content_lines(read_text(path))]
    if not lines or not lines[0].startswith("NVM_V3"):
        raise DataError(path, "expected an NVM_V3 file")
    try:
        n = int(lines[1])
        focals = {}
        for ln in lines[2 : 2 + n]:
            f = ln.split()
            focals[str(Path(f[0]).with_suffix(""))] = float(f[1])
        points = None
        if len(lines) > 2 + n:
            m = int(lines[2 + n])
            points = np.asarray([[float(v) for v in ln.split()[:3]] for ln in lines[3 + n : 3 + n + m]])
    except (ValueError, IndexError) as e:
        raise DataError(path, f"malformed NVM file: {e}") from None
    if len(focals) != n:
        raise DataError(path, f"expected {n} camera lines, found {len(focals)}")
    return focals, points


def parse(root: Path, *, intrinsics=None, trainskip: int = 1, testskip: int = 1, skip_missing: bool = False) -> Scene:
    root = Path(root)
    names, poses, splits, seqs = [], [], {}, []
    for split, skip in (("train", trainskip), ("test", testskip)):
        path = root / f"dataset_{split}.txt"
        if not path.exists():
            continue
        rows = read_pose_list(path)[::skip]
        splits[split] = np.arange(len(names), len(names) + len(rows))
        for name, pose in rows:
            names.append(name)
            poses.append(pose)
            seqs.append(name.split("/")[0] if "/" in name else "")
    existing = [n for n in names if (root / n).is_file()]
    if skip_missing and existing and len(existing) < len(names):
        log.warning("%s: %d of %d images missing; skipping them", root, len(names) - len(existing), len(names))
        keep = np.asarray([(root / n).is_file() for n in names])
        remap = np.cumsum(keep) - 1
        splits = {k: remap[v[keep[v]]] for k, v in splits.items()}
        names = [n for n, k in zip(names, keep, strict=True) if k]
        poses = [p for p, k in zip(poses, keep, strict=True) if k]
        seqs = [s for s, k in zip(seqs, keep, strict=True) if k]
    hw = image_size(root / existing[0]) if existing else DEFAULT_HW
    n = len(names)
    points = None
    if intrinsics is not None:
        k = np.tile(np.asarray(intrinsics, dtype=np.float64), (n, 1))
    else:
        f_default = DEFAULT_FOCAL_AT_480 * hw[0] / 480.0
        focals = {}
        if (root / "reconstruction.nvm").is_file():
            focals, points = read_nvm(root / "reconstruction.nvm")
        fs = np.asarray([focals.get(str(Path(nm).with_suffix("")), f_default) for nm in names])
        k = np.stack([fs, fs, np.full(n, hw[1] / 2), np.full(n, hw[0] / 2)], axis=1)
    return Scene(
        root=root,
        format=NAME,
        names=tuple(names),
        world_from_cam_raw=np.asarray(poses).reshape(-1, 3, 4),
        intrinsics=k.reshape(-1, 4),
        image_hw=np.tile(np.asarray(hw), (n, 1)),
        splits=splits,
        normalization=Normalization.identity(),
        points=points,
        sequence=tuple(seqs),
    )
