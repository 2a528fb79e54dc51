"""Readers for COLMAP's text and binary sparse-model files (cameras, images, points3D).

Every malformed input raises :class:`DataError` naming the file and the line (text) or byte offset
(binary); element counts are checked against the bytes left before anything is allocated.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from dfnet.data.formats._common import check_quaternion, parse_floats, read_text, world_from_cam_from_w2c
from dfnet.errors import DataError

MAX_SIDE = 1 << 20
"""Largest accepted image width or height in pixels."""


def _int(path: Path, tok: str, line: int, what: str) -> int:
    try:
        return int(tok)
    except ValueError:
        raise DataError(path, f"expected an integer {what}, found {tok[:40]!r}", line=line) from None


def _lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of every non-comment line, blank ones included (images.txt needs them)."""
    return [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), 1) if not ln.lstrip().startswith("#")]


def _camera(path: Path, models: dict, model, cam_id, width, height, params, where: dict) -> dict:
    if model not in models:
        raise DataError(
            path, f"camera {cam_id}: unsupported model {model!r}; expected one of {sorted(models)}", **where
        )
    _, n_fp, n_d = models[model]
    if len(params) != n_fp + n_d:
        raise DataError(path, f"camera {cam_id}: {model} needs {n_fp + n_d} parameters, found {len(params)}", **where)
    p = np.asarray(params, dtype=np.float64)
    if not np.all(np.isfinite(p)) or p[0] <= 0 or (model in ("PINHOLE", "OPENCV") and p[1] <= 0):
        raise DataError(path, f"camera {cam_id}: focal lengths must be finite and positive, found {p[:2]}", **where)
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
        raise DataError(
            path, f"camera {cam_id}: width and height must be in 1..{MAX_SIDE}, found {width}x{height}", **where
        )
    return {"model": model, "width": int(width), "height": int(height), "params": p}


def _image(path: Path, image_id, q, t, cam_id, name, cameras: dict, where: dict) -> dict:
    if cam_id not in cameras:
        raise DataError(path, f"image {image_id} ({name}) uses camera {cam_id}, which cameras does not define", **where)
    if not name:
        raise DataError(path, f"image {image_id}: empty image name", **where)
    if not np.all(np.isfinite(t)):
        raise DataError(path, f"image {image_id} ({name}): non-finite translation", **where)
    r = check_quaternion(path, list(q), where.get("line"))
    return {"name": name, "camera_id": cam_id, "world_from_cam": world_from_cam_from_w2c(r, np.asarray(t, float))}


def read_text_model(mdir: Path, models: dict) -> tuple[dict, list, np.ndarray | None]:
    cpath, ipath, ppath = mdir / "cameras.txt", mdir / "images.txt", mdir / "points3D.txt"
    cameras = {}
    for ln, line in _lines(read_text(cpath)):
        if not line:
            continue
        f = line.split()
        if len(f) < 5:
            raise DataError(cpath, "expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]'", line=ln)
        cid = _int(cpath, f[0], ln, "camera id")
        w, h = _int(cpath, f[2], ln, "width"), _int(cpath, f[3], ln, "height")
        cameras[cid] = _camera(cpath, models, f[1], cid, w, h, parse_floats(cpath, f[4:], ln), {"line": ln})
    images = []
    lines = _lines(read_text(ipath))
    k = 0
    while k < len(lines):
        ln, line = lines[k]
        k += 1
        if not line:
            continue
        f = line.split()
        if len(f) < 10:
            raise DataError(ipath, "expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME'", line=ln)
        iid = _int(ipath, f[0], ln, "image id")
        vals = parse_floats(ipath, f[1:8], ln)
        cid = _int(ipath, f[8], ln, "camera id")
        images.append(_image(ipath, iid, vals[:4], vals[4:7], cid, " ".join(f[9:]), cameras, {"line": ln}))
        k += 1  # the POINTS2D line that follows (possibly blank)
    points = None
    if ppath.is_file():
        pts = []
        for ln, line in _lines(read_text(ppath)):
            if not line:
                continue
            f = line.split()
            if len(f) < 8:
                raise DataError(ppath, "expected 'POINT3D_ID X Y Z R G B ERROR TRACK[]'", line=ln)
            pts.append(parse_floats(ppath, f[1:4], ln, "a point coordinate"))
        points = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    if not images:
        raise DataError(ipath, "no images in the model")
    return cameras, images, points


class _Reader:
    def __init__(self, path: Path):
        self.path = path
        try:
            self.buf = path.read_bytes()
        except FileNotFoundError:
            raise DataError(path, "file not found") from None
        self.pos = 0

    def take(self, fmt: str):
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.buf):
            raise DataError(self.path, f"truncated at byte {self.pos}: expected {size} more bytes")
        out = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += size
        return out

    def count(self, min_item_bytes: int, what: str) -> int:
        (n,) = self.take("<Q")
        if n * min_item_bytes > len(self.buf) - self.pos:
            raise DataError(self.path, f"header says {n} {what} but only {len(self.buf) - self.pos} bytes follow")
        return n

    def cstring(self) -> str:
        end = self.buf.find(b"\0", self.pos)
        if end < 0:
            raise DataError(self.path, f"truncated at byte {self.pos}: unterminated image name")
        raw = self.buf[self.pos : end]
        self.pos = end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise DataError(self.path, f"image name at byte {self.pos} is not UTF-8") from None

    def skip(self, n: int, item: int) -> None:
        if n * item > len(self.buf) - self.pos:
            raise DataError(self.path, f"truncated at byte {self.pos}: {n} records of {item} bytes do not fit")
        self.pos += n * item

    def done(self) -> None:
        if self.pos != len(self.buf):
            raise DataError(self.path, f"{len(self.buf) - self.pos} unexpected trailing bytes at byte {self.pos}")


def read_binary_model(mdir: Path, models: dict) -> tuple[dict, list, np.ndarray | None]:
    by_id = {mid: (name, n_fp + n_d) for name, (mid, n_fp, n_d) in models.items()}
    r = _Reader(mdir / "cameras.bin")
    cameras = {}
    for _ in range(r.count(24, "cameras")):
        start = r.pos
        cid, mid, w, h = r.take("<iiQQ")
        if mid not in by_id:
            raise DataError(
                r.path,
                f"camera {cid} at byte {start}: unsupported model id {mid}; expected one of "
                f"{ {k: v[0] for k, v in by_id.items()} }",
            )
        name, n = by_id[mid]
        cameras[cid] = _camera(r.path, models, name, cid, w, h, r.take(f"<{n}d"), {})
    r.done()
    r = _Reader(mdir / "images.bin")
    images = []
    for _ in range(r.count(64 + 1 + 8, "images")):
        start = r.pos
        iid, *vals, cid = r.take("<i7di")
        name = r.cstring()
        r.skip(r.take("<Q")[0], 24)
        try:
            images.append(_image(r.path, iid, vals[:4], vals[4:7], cid, name, cameras, {}))
        except DataError as e:
            raise DataError(r.path, f"record at byte {start}: {str(e).split(': ', 1)[-1]}") from None
    r.done()
    if not images:
        raise DataError(r.path, "no images in the model")
    points = None
    if (mdir / "points3D.bin").is_file():
        r = _Reader(mdir / "points3D.bin")
        pts = []
        for _ in range(r.count(51, "points")):
            _pid, x, y, z, _r, _g, _b, _err = r.take("<Q3d3Bd")
            r.skip(r.take("<Q")[0], 8)
            pts.append((x, y, z))
        r.done()
        points = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(points)):
            raise DataError(r.path, "non-finite point coordinates")
    return cameras, images, points
