"""DFNet's per-scene alignment files -> a :class:`Normalization` (source ``'dfnet-setup'``).

A setup folder holds ``pose_avg_stats.txt`` (3 lines of 4 numbers: the 3x4 average camera-to-world
pose in the raw dataset frame) and ``world_setup.json`` (``near``, ``far``, ``pose_scale``,
``pose_scale2``, ``move_all_cam_vec``), applied exactly as the official ``fix_coord`` /
``fix_coord_supp`` (see :mod:`dfnet.data.normalization`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from dfnet.data.formats._common import check_rotation, read_number_grid, read_text
from dfnet.data.normalization import Normalization
from dfnet.errors import DataError


def _number(path: Path, d: dict, key: str, default: float | None = None) -> float:
    if key not in d:
        if default is not None:
            return default
        raise DataError(path, f"missing key {key!r} (expected near, far, pose_scale, pose_scale2, move_all_cam_vec)")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise DataError(path, f"key {key!r}: expected a finite number, found {v!r:.40}")
    return float(v)


def read_world_setup(path: Path) -> dict:
    path = Path(path)
    try:
        d = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise DataError(path, f"invalid JSON: {e.msg}", line=e.lineno) from None
    if not isinstance(d, dict):
        raise DataError(path, "expected a JSON object with near, far, pose_scale, pose_scale2, move_all_cam_vec")
    move = d.get("move_all_cam_vec", [0.0, 0.0, 0.0])
    if not isinstance(move, list) or len(move) != 3:
        raise DataError(path, f"move_all_cam_vec: expected a list of 3 numbers, found {move!r:.60}")
    move_vec = tuple(_number(path, {"v": v}, "v") for v in move)
    out = {
        "near": _number(path, d, "near", 0.0),
        "far": _number(path, d, "far"),
        "pose_scale": _number(path, d, "pose_scale", 1.0),
        "pose_scale2": _number(path, d, "pose_scale2", 1.0),
        "move_vec": move_vec,
    }
    if out["pose_scale"] <= 0 or out["pose_scale2"] <= 0:
        raise DataError(path, "pose_scale and pose_scale2 must be positive")
    if not out["far"] > out["near"]:
        raise DataError(path, f"expected far > near, found near={out['near']}, far={out['far']}")
    return out


def read_pose_avg(path: Path) -> np.ndarray:
    """The (3, 4) average pose of ``pose_avg_stats.txt`` (12 numbers; 16 tolerated), rotation checked."""
    m = read_number_grid(Path(path), (12, 16)).reshape(-1, 4)[:3]
    check_rotation(Path(path), m[:, :3], what="average pose rotation")
    return m


def load_dfnet_setup(folder: str | Path) -> Normalization:
    """Read ``pose_avg_stats.txt`` + ``world_setup.json`` from ``folder``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(folder, "DFNet setup folder not found (expected pose_avg_stats.txt and world_setup.json)")
    avg = read_pose_avg(folder / "pose_avg_stats.txt")
    ws = read_world_setup(folder / "world_setup.json")
    return Normalization(
        avg_world_from_cam=tuple(tuple(float(v) for v in row) for row in avg),
        pose_scale=ws["pose_scale"],
        move_vec=ws["move_vec"],
        pose_scale2=ws["pose_scale2"],
        near=ws["near"],
        far=ws["far"],
        source="dfnet-setup",
    )
