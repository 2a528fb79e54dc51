"""nerfstudio / instant-ngp ``transforms.json`` (and Blender-style ``transforms_{train,val,test}.json``).

Each frame has ``file_path`` and ``transform_matrix`` (4x4 camera-to-world, OpenGL camera axes);
intrinsics ``fl_x fl_y cx cy w h`` are global or per frame (``camera_angle_x`` gives ``fl_x`` when
``fl_x`` is absent; ``cx``/``cy`` default to the centre). Poses are turned to OpenCV camera axes
(``R @ diag(1, -1, -1)``); the world frame is kept. Distortion ``k1 k2 p1 p2`` (OPENCV order, ``k3``
appended when present) is kept, not applied. Splits: one file per split when the
``transforms_<split>.json`` files exist, else ``train_filenames``/``val_filenames``/``test_filenames``
lists when present, else only ``all``. Images are opened only when ``w``/``h`` are missing. Frames
naming missing images are an error listing them, or with ``skip_missing`` are dropped with a warning.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np

from dfnet.data.formats._common import check_rotation, read_text, scene_from_lists
from dfnet.data.images import image_size
from dfnet.data.scene import Scene
from dfnet.errors import DataError

log = logging.getLogger(__name__)

NAME = "nerfstudio"
SPLIT_FILES = ("train", "val", "test")
_GL_TO_CV = np.diag([1.0, -1.0, -1.0])
MAX_SIDE = 1 << 20
"""Largest accepted image width or height in pixels."""


def detect(root: Path) -> bool:
    return (root / "transforms.json").is_file() or (root / "transforms_train.json").is_file()


def looked_for() -> str:
    return "nerfstudio/instant-ngp: transforms.json or transforms_train.json"


def read_json(path: Path) -> dict:
    try:
        d = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise DataError(path, f"invalid JSON: {e.msg}", line=e.lineno) from None
    if not isinstance(d, dict) or not isinstance(d.get("frames"), list):
        raise DataError(path, "expected a JSON object with a 'frames' list")
    return d


def _num(path: Path, d: dict, key: str, where: str) -> float | None:
    if key not in d:
        return None
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise DataError(path, f"{where}: {key!r} must be a finite number, found {v!r:.40}")
    return float(v)


def _resolve(root: Path, base: Path, file_path: str) -> Path:
    p = (base / file_path) if not Path(file_path).is_absolute() else Path(file_path)
    if not p.suffix:
        for ext in (".png", ".jpg", ".jpeg"):
            if p.with_suffix(ext).is_file():
                return p.with_suffix(ext)
    return p


def _frame(path: Path, meta: dict, frame, i: int, base: Path, root: Path) -> dict:
    where = f"frame {i}"
    if not isinstance(frame, dict):
        raise DataError(path, f"{where}: expected an object with file_path and transform_matrix")
    fp = frame.get("file_path")
    if not isinstance(fp, str) or not fp:
        raise DataError(path, f"{where}: expected a string 'file_path'")
    m = frame.get("transform_matrix")
    try:
        arr = np.asarray(m, dtype=np.float64)
    except (ValueError, TypeError):
        arr = np.zeros(0)
    if arr.shape not in ((4, 4), (3, 4)):
        raise DataError(path, f"{where} ({fp}): transform_matrix must be a 4x4 (or 3x4) list of numbers")
    if not np.all(np.isfinite(arr)):
        raise DataError(path, f"{where} ({fp}): transform_matrix has non-finite values")
    check_rotation(path, arr[:3, :3], what=f"{where} ({fp}) rotation")
    pose = arr[:3].copy()
    pose[:, :3] = pose[:, :3] @ _GL_TO_CV
    vals = {}
    for key in ("fl_x", "fl_y", "cx", "cy", "w", "h", "camera_angle_x", "k1", "k2", "k3", "p1", "p2"):
        v = _num(path, frame, key, where)
        vals[key] = v if v is not None else _num(path, meta, key, "top level")
    image = _resolve(root, base, fp)
    return {"pose": pose, "image": image, "file_path": fp, **vals}


def _intrinsics(path: Path, f: dict, where: str) -> tuple[tuple[float, float, float, float], tuple[int, int]]:
    w, h = f["w"], f["h"]
    if w is None or h is None:
        h, w = image_size(f["image"])
    if not (0 < w <= MAX_SIDE and 0 < h <= MAX_SIDE):
        raise DataError(path, f"{where}: w and h must be in 1..{MAX_SIDE}, found w={w}, h={h}")
    fx = f["fl_x"]
    if fx is None:
        if f["camera_angle_x"] is None:
            raise DataError(path, f"{where}: no focal length (expected fl_x or camera_angle_x)")
        fx = 0.5 * w / math.tan(0.5 * f["camera_angle_x"])
    fy = f["fl_y"] if f["fl_y"] is not None else fx
    if not (fx > 0 and fy > 0):
        raise DataError(path, f"{where}: focal lengths must be positive, found fl_x={fx}, fl_y={fy}")
    cx = f["cx"] if f["cx"] is not None else w / 2
    cy = f["cy"] if f["cy"] is not None else h / 2
    return (fx, fy, cx, cy), (int(round(h)), int(round(w)))


def parse(root: Path, *, intrinsics=None, trainskip: int = 1, testskip: int = 1, skip_missing: bool = False) -> Scene:
    root = Path(root)
    sources: list[tuple[str, Path]] = []
    if (root / "transforms_train.json").is_file():
        sources = [(s, root / f"transforms_{s}.json") for s in SPLIT_FILES if (root / f"transforms_{s}.json").is_file()]
    else:
        sources = [("all", root / "transforms.json")]
    frames, frame_split, files = [], [], {}
    for split, path in sources:
        meta = read_json(path)
        files[split] = path
        for i, fr in enumerate(meta["frames"]):
            frames.append((path, i, _frame(path, meta, fr, i, path.parent, root)))
            frame_split.append(split)
        if split == "all":
            lists = {s: meta.get(f"{s}_filenames") for s in SPLIT_FILES}
    missing = [(p, i, f) for p, i, f in frames if not f["image"].is_file()]
    if missing and not skip_missing:
        shown = ", ".join(f["file_path"] for _, _, f in missing[:20]) + (" ..." if len(missing) > 20 else "")
        raise DataError(
            missing[0][0],
            f"{len(missing)} of {len(frames)} frames name missing images: {shown} "
            "(pass skip_missing / --skip-missing to load the others)",
        )
    if missing:
        log.warning(
            "%s: %d of %d frames name missing images; skipping them: %s",
            missing[0][0],
            len(missing),
            len(frames),
            ", ".join(f["file_path"] for _, _, f in missing),
        )
    keep = [k for k, (_, _, f) in enumerate(frames) if f["image"].is_file()]
    names, poses, ks, hws, dist = [], [], [], [], []
    for k in keep:
        path, i, f = frames[k]
        kk, hw = _intrinsics(path, f, f"frame {i} ({f['file_path']})")
        names.append(
            f["image"].resolve().relative_to(root.resolve()).as_posix()
            if f["image"].resolve().is_relative_to(root.resolve())
            else str(f["image"])
        )
        poses.append(f["pose"])
        ks.append(intrinsics if intrinsics is not None else kk)
        hws.append(hw)
        dist.append([f[c] or 0.0 for c in ("k1", "k2", "p1", "p2", "k3")])
    splits: dict[str, np.ndarray] = {}
    split_of = [frame_split[k] for k in keep]
    if sources[0][0] != "all":
        for s in SPLIT_FILES:
            idx = np.asarray([j for j, sp in enumerate(split_of) if sp == s], dtype=np.int64)
            if len(idx):
                splits[s] = idx[:: trainskip if s == "train" else testskip]
    else:
        by_fp = {frames[k][2]["file_path"]: j for j, k in enumerate(keep)}
        for s, lst in lists.items():
            if isinstance(lst, list):
                splits[s] = np.asarray([by_fp[x] for x in lst if x in by_fp], dtype=np.int64)[
                    :: trainskip if s == "train" else testskip
                ]
    d = np.asarray(dist, dtype=np.float64).reshape(-1, 5)
    has_k3 = bool(np.any(d[:, 4] != 0))
    has_dist = bool(np.any(d != 0))
    return scene_from_lists(
        root,
        NAME,
        names,
        poses,
        ks,
        hws,
        splits,
        camera_model=("FULL_OPENCV" if has_k3 else "OPENCV") if has_dist else "PINHOLE",
        distortion=(d if has_k3 else d[:, :4]) if has_dist else None,
    )
