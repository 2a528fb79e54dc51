"""Per-frame pose files: read and write the four text formats the field exchanges.

Every reader returns a :class:`PoseFile` whose ``world_from_cam`` is camera-to-world (n, 3, 4), in
the file's own metric frame and camera axes (no axis change is made: a file written from the raw
dataset frame keeps OpenCV axes). Writers take camera-to-world poses and convert as the format
requires. Rotations are written as given in ``12col`` (APR outputs need not be orthonormal); the
quaternion formats first project onto SO(3) (SVD), so their rotations are always proper.

Formats (one frame per line; blank lines and lines starting with ``#`` are skipped on reading;
fields separated by whitespace; numbers written with Python's shortest round-trip repr):

- ``12col``: ``[name] r00 r01 r02 tx r10 r11 r12 ty r20 r21 r22 tz``: the camera-to-world 3x4
  ``[R|t]``, row-major (the project's 12-D pose; what DFNet and NeFeS save with ``np.savetxt``).
  The name is optional, but a file has names on every row or on none. KITTI odometry pose files
  are this format without names. On reading, 16 numbers (a flattened 4x4 ending ``0 0 0 1``) are
  accepted too.
- ``tum``: ``t tx ty tz qx qy qz qw`` (TUM RGB-D / evo): camera centre and the camera-to-world
  rotation as a scalar-last quaternion. ``t`` is a timestamp (any number) or a frame index/name;
  numeric keys are matched numerically (6 decimals), names as strings. Written with the frame name
  when names are given, else with the frame index.
- ``ace``: ``name qw qx qy qz tx ty tz rot_err_deg tr_err_m inliers``, what ACE's ``test_ace.py``
  writes: the **inverse** of the estimated camera-to-scene pose, i.e. the world-to-camera
  ``cam_from_world = [R^T | -R^T c]`` as a scalar-first quaternion (``qw >= 0``) and its translation
  (not the camera centre), then the frame's rotation error (degrees) and translation error (metres,
  not cm) against the ground truth and the RANSAC inlier count. ACE writes the file's base name only.
  An APR has no inliers: written as 0; unknown errors are written as ``nan``.
- ``mapfree``: ``name qw qx qy qz tx ty tz confidence`` (map-free relocalization benchmark,
  ``pose_<scene>.txt``): world-to-camera, scalar-first quaternion, then a confidence (higher is more
  trusted; the benchmark ranks by it for its AUC). Ground-truth files have no confidence column, so
  it is optional on reading (read as ``nan`` when absent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import torch

from dfnet.atomic import atomic_write_text
from dfnet.errors import DataError
from dfnet.geometry import matrix_from_quaternion, project_to_so3, quaternion_from_matrix

PoseFormat = Literal["12col", "tum", "ace", "mapfree"]
FORMATS: tuple[str, ...] = get_args(PoseFormat)


@dataclass(frozen=True)
class PoseFile:
    """The content of one pose file."""

    path: Path
    """Where it was read from."""
    format: str
    """One of :data:`FORMATS`."""
    world_from_cam: np.ndarray
    """(n, 3, 4) camera-to-world poses, float64, in the file's frame."""
    names: tuple[str, ...] | None
    """Per-row image name or key (None when the file has no names, e.g. a bare 12col file)."""
    numeric_names: bool = False
    """True when the keys are numbers (TUM timestamps or indices); they are then normalised to 6 decimals."""
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    """Per-row extra columns: ``rot_err_deg``, ``tr_err_m``, ``inliers`` (ace), ``confidence`` (mapfree)."""

    def __len__(self) -> int:
        return int(self.world_from_cam.shape[0])


def _fmt(v: float) -> str:
    return repr(float(v))


def _floats(tokens: list[str], path: Path, line: int, what: str) -> list[float]:
    try:
        vals = [float(x) for x in tokens]
    except ValueError:
        raise DataError(path, f"expected {what}, found non-numeric values {tokens}", line=line) from None
    return vals


def _finite(vals: list[float], path: Path, line: int, what: str) -> None:
    if not all(math.isfinite(v) for v in vals):
        raise DataError(path, f"{what} must be finite numbers, found {vals}", line=line)


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _rows(path: Path) -> list[tuple[int, list[str]]]:
    if not path.is_file():
        raise DataError(path, "pose file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DataError(path, "not a UTF-8 text file") from None
    rows = []
    for i, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if s and not s.startswith("#"):
            rows.append((i, s.split()))
    if not rows:
        raise DataError(path, "no pose rows (the file is empty or only comments)")
    return rows


def _check_quat(q_wxyz: list[float], path: Path, line: int) -> None:
    if sum(v * v for v in q_wxyz) < 1e-16:
        raise DataError(path, f"quaternion has zero norm: {q_wxyz}", line=line)


def _quat_poses(q_wxyz: list[list[float]], t: list[list[float]], *, world_to_cam: bool) -> np.ndarray:
    """(n, 3, 4) camera-to-world from scalar-first quaternions and translations (batched)."""
    q = torch.tensor(q_wxyz, dtype=torch.float64)
    r = matrix_from_quaternion(q).numpy()
    tv = np.asarray(t, dtype=np.float64)
    if world_to_cam:  # cam_from_world [R|t] -> world_from_cam [R^T | -R^T t]
        r = r.transpose(0, 2, 1)
        tv = -np.einsum("nij,nj->ni", r, tv)
    return np.concatenate([r, tv[:, :, None]], axis=2)


def _read_12col(path: Path) -> PoseFile:
    poses, names = [], []
    has_names: bool | None = None
    for line, tok in _rows(path):
        named = len(tok) in (13, 17) and not _is_number(tok[0])
        n_num = len(tok) - named
        if n_num not in (12, 16) or (len(tok) in (13, 17) and not named):
            raise DataError(
                path,
                f"expected 12 numbers (3x4 camera-to-world, row-major; or 16 for a 4x4), "
                f"optionally after an image name; found {len(tok)} fields",
                line=line,
            )
        if has_names is None:
            has_names = named
        elif has_names != named:
            raise DataError(path, "some rows have an image name and others do not", line=line)
        vals = _floats(tok[1:] if named else tok, path, line, f"{n_num} numbers")
        _finite(vals, path, line, "pose entries")
        m = np.asarray(vals, dtype=np.float64).reshape(-1, 4)
        if n_num == 16 and not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
            raise DataError(path, f"a 4x4 pose must end with the row 0 0 0 1, found {m[3].tolist()}", line=line)
        poses.append(m[:3])
        if named:
            names.append(tok[0])
    return PoseFile(path, "12col", np.stack(poses), tuple(names) if has_names else None)


def _read_tum(path: Path) -> PoseFile:
    quats, trans, keys = [], [], []
    for line, tok in _rows(path):
        if len(tok) != 8:
            raise DataError(path, f"expected 8 fields 't tx ty tz qx qy qz qw', found {len(tok)}", line=line)
        vals = _floats(tok[1:], path, line, "7 numbers 'tx ty tz qx qy qz qw'")
        _finite(vals, path, line, "pose entries")
        qx, qy, qz, qw = vals[3:]
        _check_quat([qw, qx, qy, qz], path, line)
        quats.append([qw, qx, qy, qz])
        trans.append(vals[:3])
        keys.append(tok[0])
    numeric = all(_is_number(k) for k in keys)
    if numeric:
        keys = [f"{float(k):.6f}" for k in keys]
    poses = _quat_poses(quats, trans, world_to_cam=False)
    return PoseFile(path, "tum", poses, tuple(keys), numeric_names=numeric)


def _read_w2c(path: Path, fmt: str) -> PoseFile:
    quats, trans, names = [], [], []
    spec = (
        "name qw qx qy qz tx ty tz rot_err_deg tr_err_m inliers"
        if fmt == "ace"
        else "name qw qx qy qz tx ty tz [confidence]"
    )
    allowed = (11,) if fmt == "ace" else (8, 9)
    cols = ["rot_err_deg", "tr_err_m", "inliers"] if fmt == "ace" else ["confidence"]
    got: dict[str, list[float]] = {c: [] for c in cols}
    for line, tok in _rows(path):
        if len(tok) not in allowed:
            raise DataError(
                path, f"expected '{spec}' ({' or '.join(map(str, allowed))} fields), found {len(tok)}", line=line
            )
        vals = _floats(tok[1:], path, line, f"numbers after the name in '{spec}'")
        _finite(vals[:7], path, line, "pose entries")
        _check_quat(vals[:4], path, line)
        quats.append(vals[:4])
        trans.append(vals[4:7])
        names.append(tok[0])
        rest = vals[7:] + [math.nan] * (len(cols) - len(vals[7:]))
        for c, v in zip(cols, rest, strict=True):
            got[c].append(v)
    extras = {c: np.asarray(v, dtype=np.float64) for c, v in got.items()}
    poses = _quat_poses(quats, trans, world_to_cam=True)
    return PoseFile(path, fmt, poses, tuple(names), extras=extras)


def read_poses(path: str | Path, format: PoseFormat = "12col") -> PoseFile:
    """Read a pose file of ``format`` (see the module docstring). Bad rows raise :class:`DataError` (file:line)."""
    path = Path(path)
    if format == "12col":
        return _read_12col(path)
    if format == "tum":
        return _read_tum(path)
    if format in ("ace", "mapfree"):
        return _read_w2c(path, format)
    raise DataError(path, f"unknown pose format {format!r}; expected one of {', '.join(FORMATS)}")


def _check_names(names, n: int, path: Path) -> None:
    if names is None:
        return
    if len(names) != n:
        raise ValueError(f"{path}: {len(names)} names for {n} poses")
    for nm in names:
        if not nm or any(c.isspace() for c in nm) or nm.startswith("#"):
            raise ValueError(f"{path}: image name {nm!r} cannot be written (empty, whitespace, or starts with '#')")


def _column(values, n: int, default: float) -> np.ndarray:
    if values is None:
        return np.full(n, default, dtype=np.float64)
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape[0] != n:
        raise ValueError(f"expected {n} per-frame values, got {arr.shape[0]}")
    return arr


def write_poses(
    path: str | Path,
    world_from_cam,
    format: PoseFormat = "12col",
    names=None,
    *,
    rot_err_deg=None,
    tr_err_m=None,
    inliers=None,
    confidence=None,
    header: str | None = None,
) -> Path:
    """Write camera-to-world poses (n, 3, 4) (array or tensor) as ``format``; returns the path (atomic write).

    ``names``: one per pose (required for ``ace`` and ``mapfree``; optional for ``12col``; ``tum``
    writes the frame index without them). ``rot_err_deg``/``tr_err_m``/``inliers`` fill the ACE
    columns (default nan, nan, 0); ``confidence`` the map-free column (default 1). ``header`` is
    written as ``#`` comment lines first.
    """
    path = Path(path)
    p = np.asarray(
        world_from_cam.detach().cpu() if isinstance(world_from_cam, torch.Tensor) else world_from_cam, dtype=np.float64
    )
    if p.ndim != 3 or p.shape[1:] not in ((3, 4), (4, 4)):
        raise ValueError(f"{path}: expected poses of shape (n, 3, 4), got {p.shape}")
    p = np.ascontiguousarray(p[:, :3, :4])
    n = p.shape[0]
    names = None if names is None else [str(x) for x in names]
    _check_names(names, n, path)
    if format in ("ace", "mapfree") and names is None:
        raise ValueError(f"{path}: the {format} format needs an image name per pose")
    lines = [f"# {h}" for h in header.splitlines()] if header else []
    if format == "12col":
        for i in range(n):
            nums = " ".join(_fmt(v) for v in p[i].reshape(-1))
            lines.append(f"{names[i]} {nums}" if names else nums)
    elif format in ("tum", "ace", "mapfree"):
        r = project_to_so3(torch.from_numpy(p[:, :, :3])).numpy()
        t = p[:, :, 3]
        if format != "tum":  # world-to-camera
            t = -np.einsum("nji,nj->ni", r, t)
            r = r.transpose(0, 2, 1)
        q = quaternion_from_matrix(torch.from_numpy(np.ascontiguousarray(r))).numpy()
        if format == "tum":
            for i in range(n):
                key = names[i] if names else str(i)
                lines.append(" ".join([key, *(_fmt(v) for v in (*t[i], q[i, 1], q[i, 2], q[i, 3], q[i, 0]))]))
        elif format == "ace":
            re_, te = _column(rot_err_deg, n, math.nan), _column(tr_err_m, n, math.nan)
            inl = _column(inliers, n, 0).astype(np.int64)
            for i in range(n):
                nums = " ".join(_fmt(v) for v in (*q[i], *t[i], re_[i], te[i]))
                lines.append(f"{names[i]} {nums} {inl[i]}")
        else:
            conf = _column(confidence, n, 1.0)
            for i in range(n):
                lines.append(" ".join([names[i], *(_fmt(v) for v in (*q[i], *t[i], conf[i]))]))
    else:
        raise ValueError(f"unknown pose format {format!r}; expected one of {', '.join(FORMATS)}")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
