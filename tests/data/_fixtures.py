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


def write_7scenes(
    root: Path,
    seqs: dict[int, int],
    splits: dict[str, list[int]] | None = None,
    hw=(12, 16),
    intrinsics: tuple | None = None,
    depth: bool = False,
    seed: int = 0,
) -> np.ndarray:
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


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation (Shepperd's method), for writing fixtures."""
    tr = np.trace(r)
    if tr > 0:
        s = 2 * np.sqrt(tr + 1)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * np.sqrt(1 + r[i, i] - r[j, j] - r[k, k])
        q = np.zeros(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.asarray(q)
    return q if q[0] >= 0 else -q


COLMAP_CAMERAS = [  # id, model, model id, w, h, params
    (1, "PINHOLE", 1, 16, 12, [20.0, 21.0, 8.0, 6.0]),
    (2, "SIMPLE_RADIAL", 2, 16, 12, [19.0, 8.5, 6.5, 0.01]),
    (3, "OPENCV", 4, 16, 12, [18.0, 18.5, 7.5, 5.5, 0.1, -0.02, 0.001, 0.002]),
    (4, "SIMPLE_PINHOLE", 0, 16, 12, [17.0, 8.0, 6.0]),
]


def write_colmap(root: Path, binary: bool, n: int = 5, images: bool = True, seed: int = 3) -> np.ndarray:
    """A COLMAP model in ``root/sparse/0`` (+ ``root/images``). Returns the camera-to-world poses (sorted by name)."""
    import struct

    poses = random_poses(n, seed)
    d = root / "sparse" / "0"
    d.mkdir(parents=True, exist_ok=True)
    recs = []
    for i, p in enumerate(poses):
        r_cw = p[:, :3].T
        t_cw = -r_cw @ p[:, 3]
        recs.append((i + 1, quat_from_matrix(r_cw), t_cw, COLMAP_CAMERAS[i % 4][0], f"img{i:03d}.png"))
        if images:
            write_image(root / "images" / f"img{i:03d}.png", (12, 16), seed=i)
    pts = np.random.default_rng(seed).uniform(-1, 1, (7, 3)) + np.array([0, 0, 3])
    if binary:
        b = struct.pack("<Q", 4)
        for cid, _, mid, w, h, params in COLMAP_CAMERAS:
            b += struct.pack("<iiQQ", cid, mid, w, h) + struct.pack(f"<{len(params)}d", *params)
        (d / "cameras.bin").write_bytes(b)
        b = struct.pack("<Q", n)
        for iid, q, t, cid, name in recs:
            b += struct.pack("<i7di", iid, *q, *t, cid) + name.encode() + b"\0" + struct.pack("<Q", 2)
            b += struct.pack("<ddq", 1.0, 2.0, -1) + struct.pack("<ddq", 3.0, 4.0, 1)
        (d / "images.bin").write_bytes(b)
        b = struct.pack("<Q", len(pts))
        for k, p in enumerate(pts):
            b += struct.pack("<Q3d3Bd", k + 1, *p, 1, 2, 3, 0.5) + struct.pack("<Q", 1) + struct.pack("<ii", 1, 0)
        (d / "points3D.bin").write_bytes(b)
    else:
        lines = ["# Camera list", "# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"]
        lines += [f"{c} {m} {w} {h} " + " ".join(repr(v) for v in ps) for c, m, _, w, h, ps in COLMAP_CAMERAS]
        (d / "cameras.txt").write_text("\n".join(lines) + "\n")
        lines = ["# Image list with two lines of data per image:"]
        for k, (iid, q, t, cid, name) in enumerate(recs):
            lines.append(f"{iid} " + " ".join(repr(float(v)) for v in (*q, *t)) + f" {cid} {name}")
            lines.append("" if k % 2 else "1.0 2.0 -1 3.0 4.0 1")
        (d / "images.txt").write_text("\n".join(lines) + "\n")
        lines = ["# 3D point list"]
        lines += [f"{k + 1} " + " ".join(repr(float(v)) for v in p) + " 1 2 3 0.5 1 0" for k, p in enumerate(pts)]
        (d / "points3D.txt").write_text("\n".join(lines) + "\n")
    return poses


def write_llff(root: Path, n: int = 4, hw=(12, 16), focal: float = 20.0, seed: int = 5) -> np.ndarray:
    """poses_bounds.npy + images/. Returns the OpenCV camera-to-world poses."""
    poses = random_poses(n, seed)
    rows = []
    for p in poses:
        right, down, fwd = p[:, 0], p[:, 1], p[:, 2]
        m = np.stack([down, right, -fwd, p[:, 3], np.array([hw[0], hw[1], focal])], axis=1)
        rows.append(np.concatenate([m.ravel(), [1.0, 5.0]]))
    root.mkdir(parents=True, exist_ok=True)
    np.save(root / "poses_bounds.npy", np.asarray(rows))
    for i in range(n):
        write_image(root / "images" / f"{i:03d}.jpg", hw, seed=i)
    return poses


def write_dsac(root: Path, counts=(3, 2), hw=(12, 16), calib: bool = True, seed: int = 7) -> np.ndarray:
    poses = random_poses(sum(counts), seed)
    k = 0
    for split, c in zip(("train", "test"), counts, strict=True):
        for j in range(c):
            stem = f"seq{k % 2 + 1}_frame{j:05d}"
            write_image(root / split / "rgb" / f"{stem}.png", hw, seed=k)
            (root / split / "poses").mkdir(parents=True, exist_ok=True)
            write_pose4x4(root / split / "poses" / f"{stem}.txt", poses[k])
            if calib:
                (root / split / "calibration").mkdir(parents=True, exist_ok=True)
                (root / split / "calibration" / f"{stem}.txt").write_text(f"{30.0 + k}\n")
            k += 1
    return poses


def write_transforms(root: Path, n: int = 4, hw=(12, 16), per_frame: bool = False, missing=(), seed: int = 9):
    """transforms.json (OpenGL camera-to-world). Returns the OpenCV camera-to-world poses."""
    import json

    poses = random_poses(n, seed)
    frames = []
    for i, p in enumerate(poses):
        gl = p.copy()
        gl[:, 1:3] *= -1
        m = np.eye(4)
        m[:3] = gl
        f = {"file_path": f"images/f{i}.png", "transform_matrix": m.tolist()}
        if per_frame:
            f.update({"fl_x": 10.0 + i, "fl_y": 11.0 + i, "cx": 8.0, "cy": 6.0, "w": hw[1], "h": hw[0]})
        frames.append(f)
        if i not in missing:
            write_image(root / "images" / f"f{i}.png", hw, seed=i)
    meta = {"frames": frames}
    if not per_frame:
        meta.update({"fl_x": 15.0, "fl_y": 16.0, "cx": 7.5, "cy": 5.5, "w": hw[1], "h": hw[0], "k1": 0.1})
    root.mkdir(parents=True, exist_ok=True)
    (root / "transforms.json").write_text(json.dumps(meta))
    return poses


def write_cambridge(root: Path, counts=(3, 2), hw=(12, 16), images: bool = True, seed: int = 11) -> np.ndarray:
    """Cambridge Landmarks pose lists (``dataset_train.txt`` / ``dataset_test.txt``: name, camera centre,
    world-to-camera quaternion) and optionally the images. Returns the camera-to-world poses, train then test."""
    poses = random_poses(sum(counts), seed, spread=20.0)
    k = 0
    for split, c in zip(("train", "test"), counts, strict=True):
        lines = ["Visual Landmark Dataset V1", "ImageFile, Camera Position [X Y Z W P Q R]", ""]
        for j in range(c):
            name = f"seq{k % 2 + 1}/frame{j + 1:05d}.png"
            q = quat_from_matrix(poses[k][:, :3].T)
            lines.append(f"{name} " + " ".join(f"{v:.9f}" for v in (*poses[k][:, 3], *q)))
            if images:
                write_image(root / name, hw, seed=k)
            k += 1
        root.mkdir(parents=True, exist_ok=True)
        (root / f"dataset_{split}.txt").write_text("\n".join(lines) + "\n")
    return poses
