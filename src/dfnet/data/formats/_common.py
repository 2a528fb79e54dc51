"""Small helpers every parser shares: reading text, parsing numbers, checking rotations.

Each helper raises :class:`dfnet.errors.DataError` naming the file (and line) and what was expected,
so no numpy, json or struct traceback ever reaches the user.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene
from dfnet.errors import DataError

ROTATION_TOL = 1e-2
"""Largest accepted entry of |R^T R - I|; a determinant must also be positive."""


def read_text(path: Path) -> str:
    """The file's text (UTF-8, undecodable bytes are an error), or a DataError if missing/unreadable."""
    try:
        return Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise DataError(path, "file not found") from None
    except IsADirectoryError:
        raise DataError(path, "expected a file, found a directory") from None
    except UnicodeDecodeError as e:
        raise DataError(path, f"not a UTF-8 text file ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise DataError(path, f"cannot read file: {e.strerror or e}") from None


def content_lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, stripped line) of the non-blank, non-``#`` lines; CRLF tolerated."""
    out = []
    for i, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line and not line.startswith("#"):
            out.append((i, line))
    return out


def parse_float(path: Path, token: str, line: int | None = None, what: str = "a number") -> float:
    """One finite float, or a DataError naming the token."""
    try:
        value = float(token)
    except ValueError:
        raise DataError(path, f"expected {what}, found {token[:40]!r}", line=line) from None
    if not math.isfinite(value):
        raise DataError(path, f"expected a finite value for {what}, found {token[:40]!r}", line=line)
    return value


def parse_floats(path: Path, tokens: list[str], line: int | None = None, what: str = "a number") -> list[float]:
    return [parse_float(path, t, line, what) for t in tokens]


def read_number_grid(path: Path, counts: tuple[int, ...]) -> np.ndarray:
    """Every whitespace-separated number of a text file; the total must be one of ``counts``."""
    text = read_text(path)
    values: list[float] = []
    for lineno, line in content_lines(text):
        values.extend(parse_floats(path, line.replace(",", " ").split(), lineno))
    if len(values) not in counts:
        want = " or ".join(str(c) for c in counts)
        raise DataError(path, f"expected {want} numbers, found {len(values)}")
    return np.asarray(values, dtype=np.float64)


def check_rotation(path: Path, rotation: np.ndarray, line: int | None = None, what: str = "rotation") -> None:
    """Raise unless ``rotation`` (3, 3) is orthonormal within :data:`ROTATION_TOL` with det > 0."""
    r = np.asarray(rotation, dtype=np.float64)
    if not np.all(np.isfinite(r)):
        raise DataError(path, f"{what} has non-finite values", line=line)
    with np.errstate(over="ignore", invalid="ignore"):
        err = float(np.abs(r.T @ r - np.eye(3)).max())
        det = float(np.linalg.det(r))
    if not np.isfinite(err):
        err = float("inf")
    if not (err <= ROTATION_TOL and det > 0):
        raise DataError(
            path,
            f"{what} is not a rotation (max |R^T R - I| = {err:.3g}, det = {det:.3g}; "
            f"expected <= {ROTATION_TOL} and det > 0)",
            line=line,
        )


def pose_from_4x4(path: Path, values: np.ndarray) -> np.ndarray:
    """A 12- or 16-value row-major camera-to-world matrix -> (3, 4), with the rotation checked."""
    m = values.reshape(-1, 4)
    if len(m) == 4 and np.abs(m[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-6:
        raise DataError(path, f"expected the last row of a 4x4 pose to be 0 0 0 1, found {m[3].tolist()}", line=4)
    check_rotation(path, m[:3, :3])
    return m[:3]


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) -> (3, 3), normalising the quaternion (float64 numpy, for parsers)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def check_quaternion(path: Path, q: list[float], line: int | None = None) -> np.ndarray:
    with np.errstate(over="ignore", invalid="ignore"):
        n = float(np.linalg.norm(q))
    if not (n > 1e-6) or abs(n - 1.0) > 0.1:
        raise DataError(path, f"expected a unit quaternion (w, x, y, z), found norm {n:.3g}", line=line)
    return quaternion_to_matrix(np.asarray(q))


def world_from_cam_from_w2c(rotation_cw: np.ndarray, t_cw: np.ndarray) -> np.ndarray:
    """World-to-camera ``[R|t]`` -> camera-to-world (3, 4): ``[R^T | -R^T t]``."""
    r_wc = rotation_cw.T
    return np.concatenate([r_wc, (-r_wc @ t_cw)[:, None]], axis=1)


def scene_from_lists(root: Path, fmt: str, names, poses, intrinsics, image_hw, splits, **extra) -> Scene:
    """A :class:`Scene` from per-frame lists (raw-frame 3x4 poses, (fx, fy, cx, cy), (H, W)), not yet normalised."""
    return Scene(
        root=root,
        format=fmt,
        names=tuple(names),
        world_from_cam_raw=np.asarray(poses, dtype=np.float64).reshape(-1, 3, 4),
        intrinsics=np.asarray(intrinsics, dtype=np.float64).reshape(-1, 4),
        image_hw=np.asarray(image_hw, dtype=np.int64).reshape(-1, 2),
        splits=splits,
        normalization=Normalization.identity(),
        **extra,
    )
