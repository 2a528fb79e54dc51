"""Atomic file writes: a reader sees the old content or the new, never half a file."""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

_TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)


def _temp_name(path: Path) -> Path:
    return path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"


def create_temp_file(path: Path) -> tuple[int, Path]:
    """Create a new, empty temp file beside ``path``; returns its open descriptor (write only) and its path.

    Unlike ``tempfile.mkstemp`` (always mode 0600), the file is created with mode 0666 and the kernel applies
    the umask (and any default ACL), so once renamed it has the permissions of any new file.
    """
    for _ in range(100):
        tmp = _temp_name(path)
        try:
            return os.open(tmp, _TEMP_FLAGS, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path.parent}: could not create a temporary file for {path.name}")


def create_temp_dir(parent: Path, prefix: str) -> Path:
    """Create a new, empty folder ``parent/<prefix><random>`` with the mode ``mkdir`` gives (0777 less the umask).

    For building a folder in place and renaming it when complete; ``tempfile.mkdtemp`` would make it 0700.
    """
    for _ in range(100):
        tmp = parent / f"{prefix}{secrets.token_hex(6)}"
        try:
            tmp.mkdir()
            return tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{parent}: could not create a temporary folder {prefix}*")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file in the same folder, fsync, then rename.

    A reader never sees a half-written file: either the old content or the new one. The file gets the
    permissions of a new file under the current umask (0666 less the umask), whatever ``path`` had before.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = create_temp_file(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> None:
    if is_dataclass(obj):
        obj = asdict(obj)
    atomic_write_text(path, json.dumps(obj, indent=2, default=str) + "\n")
