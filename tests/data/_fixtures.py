"""Helpers that write tiny datasets for the data-layer tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"


def rot(ax: float, ay: float, az: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def random_poses(n: int, seed: int = 0, spread: float = 1.0) -> np.ndarray:
    """(n, 3, 4) camera-to-world poses with random rotations and centres."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, 3, 4))
    for i in range(n):
        out[i, :, :3] = rot(*rng.uniform(-0.5, 0.5, 3))
        out[i, :, 3] = rng.uniform(-spread, spread, 3)
    return out


def write_image(path: Path, hw=(12, 16), value: int = 128, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    arr = np.clip(rng.normal(value, 20, (*hw, 3)), 0, 255).astype(np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(arr).save(path)


def write_pose4x4(path: Path, pose: np.ndarray, crlf: bool = False) -> None:
    m = np.eye(4)
    m[:3] = pose
    nl = "\r\n" if crlf else "\n"
    path.write_text(nl.join("\t".join(f"{v:.9e}" for v in row) for row in m) + nl, newline="")


def write_7scenes(root: Path, seqs: dict[int, int], splits: dict[str, list[int]] | None = None,
                  hw=(12, 16), intrinsics: tuple | None = None, depth: bool = False, seed: int = 0) -> np.ndarray:
    """seq number -> frame count. Returns the poses written (in sequence, frame order)."""
    root.mkdir(parents=True, exist_ok=True)
    total = sum(seqs.values())
    poses = random_poses(total, seed)
    k = 0
    for s, count in sorted(seqs.items()):
        d = root / f"seq-{s:02d}"
        d.mkdir(parents=True, exist_ok=True)
        for f in range(count):
            write_image(d / f"frame-{f:06d}.color.png", hw, 60 + 10 * f, seed=k)
            write_pose4x4(d / f"frame-{f:06d}.pose.txt", poses[k], crlf=True)
            if depth:
                dm = np.full(hw, 1500 + 100 * f, dtype=np.uint16)
                dm[0, 0] = 0
                Image.fromarray(dm).save(d / f"frame-{f:06d}.depth.png")
            k += 1
    for name, ss in (splits or {}).items():
        (root / f"{name}Split.txt").write_text("".join(f"sequence{s}\r\n" for s in ss), newline="")
    if intrinsics is not None:
        fx, fy, cx, cy = intrinsics
        (root / "camera-intrinsics.txt").write_text(f"{fx} 0 {cx}\n0 {fy} {cy}\n0 0 1\n")
    return poses
