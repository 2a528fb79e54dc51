"""What ``dfnet data info`` reports about a scene (pure summary of a :class:`Scene`; no image decoding)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dfnet.data.auto_normalization import camera_spread
from dfnet.data.loading import nearest_distances
from dfnet.data.scene import Scene


def _uniform_or_range(a: np.ndarray) -> list | dict:
    uniq = np.unique(a, axis=0)
    if len(uniq) == 1:
        return [float(v) if a.dtype.kind == "f" else int(v) for v in uniq[0]]
    return {"min": a.min(0).tolist(), "max": a.max(0).tolist(), "distinct": int(len(uniq))}


def scene_info(scene: Scene, check_files: bool = True) -> dict:
    """A JSON-ready summary: format, splits (name -> count), image size, intrinsics, spread, problems.

    ``test_to_train_median_m`` (median over test cameras of the distance to the nearest train camera,
    metres) is there when both splits exist. ``check_files`` stats every image file (no decoding).
    """
    centres = scene.world_from_cam_raw[:, :, 3]
    info: dict = {
        "path": str(scene.root),
        "format": scene.format,
        "frames": len(scene),
        "splits": {k: int(len(v)) for k, v in scene.splits.items()},
        "image_size": _uniform_or_range(scene.image_hw),
        "intrinsics": _uniform_or_range(scene.intrinsics),
        "camera_model": scene.camera_model,
        "camera_spread_m": {
            "max_from_centre": camera_spread(scene.world_from_cam_raw),
            "extent_xyz": (centres.max(0) - centres.min(0)).tolist(),
        },
        "normalization": scene.normalization.to_dict(),
    }
    if scene.sequence:
        info["sequences"] = {s: int(c) for s, c in zip(*np.unique(scene.sequence, return_counts=True), strict=True)}
    if scene.points is not None:
        info["points"] = int(len(scene.points))
    if "train" in scene.splits and "test" in scene.splits and len(scene.split("train")) and len(scene.split("test")):
        d = nearest_distances(centres[scene.split("test")], centres[scene.split("train")])
        info["test_to_train_median_m"] = float(np.median(d))
    info["problems"] = problems(scene, check_files)
    return info


def problems(scene: Scene, check_files: bool = True) -> list[str]:
    out = []
    if check_files:
        missing = [n for n in scene.names if not (Path(scene.root) / n).is_file()]
        if missing and len(missing) == len(scene):
            out.append(f"no image files present: the {len(scene)} frames are poses only (e.g. {missing[0]} is missing)")
        elif missing:
            out.append(f"{len(missing)} of {len(scene)} images missing (e.g. {missing[0]})")
    if len(set(scene.names)) != len(scene.names):
        out.append(f"{len(scene.names) - len(set(scene.names))} duplicate image names")
    if "train" in scene.splits and "test" in scene.splits:
        overlap = np.intersect1d(scene.split("train"), scene.split("test"))
        if len(overlap):
            out.append(f"{len(overlap)} frames are in both train and test")
    k, hw = scene.intrinsics, scene.image_hw
    outside = np.flatnonzero((k[:, 2] < 0) | (k[:, 2] > hw[:, 1]) | (k[:, 3] < 0) | (k[:, 3] > hw[:, 0]))
    if len(outside):
        out.append(f"{len(outside)} frames have the principal point outside the image (e.g. {scene.names[outside[0]]})")
    if len(scene) > 1 and camera_spread(scene.world_from_cam_raw) == 0:
        out.append("all cameras share one centre")
    for k, v in scene.splits.items():
        if len(v) == 0:
            out.append(f"split {k!r} is empty")
    return out


def format_info(info: dict) -> str:
    """Human-readable lines of :func:`scene_info`."""
    sp = info["camera_spread_m"]
    norm = info["normalization"]
    lines = [
        f"{info['path']}: {info['format']}, {info['frames']} frames",
        "splits: " + ", ".join(f"{k} {v}" for k, v in info["splits"].items()),
        f"image size (H, W): {info['image_size']}",
        f"intrinsics (fx, fy, cx, cy): {info['intrinsics']}  camera model {info['camera_model']}",
        f"camera spread: {sp['max_from_centre']:.3f} m from the centre, extent "
        + " x ".join(f"{v:.3f}" for v in sp["extent_xyz"])
        + " m",
    ]
    if "sequences" in info:
        lines.append("sequences: " + ", ".join(f"{k} ({v})" for k, v in info["sequences"].items()))
    if "points" in info:
        lines.append(f"sparse points: {info['points']}")
    if "test_to_train_median_m" in info:
        lines.append(f"test -> nearest train camera: median {info['test_to_train_median_m']:.3f} m")
    lines.append(
        f"normalization ({norm['source']}): pose_scale {norm['pose_scale']:.4g}, move {norm['move_vec']}, "
        f"pose_scale2 {norm['pose_scale2']:.4g}, near {norm['near']:.4g}, far {norm['far']:.4g} (NeRF units)"
    )
    lines.append("problems: " + ("; ".join(info["problems"]) if info["problems"] else "none"))
    return "\n".join(lines)


def format_poses(scene: Scene, split: str, frame: str) -> str:
    """One line per frame: relative image path, then the 12 numbers of the row-major 3x4 in ``frame``."""
    idx = scene.split(split)
    poses = np.asarray(scene.poses(split, frame)).reshape(len(idx), 12)
    return "".join(
        scene.names[i] + " " + " ".join(repr(float(v)) for v in p) + "\n" for i, p in zip(idx, poses, strict=True)
    )
