"""7-Scenes official layout (also what ``dfnet make-scene`` writes).

``<Name>Split.txt`` files (lines ``sequenceN``; CRLF, blank lines and ``#`` comments tolerated) map to
split ``name.lower()`` (TrainSplit -> train, TestSplit -> test, UnlabeledSplit -> unlabeled).
``seq-XX/frame-NNNNNN.color.{png,jpg}`` + ``frame-NNNNNN.pose.txt`` (4x4 camera-to-world, OpenCV axes,
metres); optional ``frame-NNNNNN.depth.png`` (uint16 millimetres, 0 = invalid). Intrinsics from
``camera-intrinsics.txt`` (3x3 K) when present, else fx = fy = 585, cx = 320, cy = 240 at 640x480,
scaled to the real image size. Split ``train`` keeps every ``trainskip``-th frame of each of its
sequences, every other split every ``testskip``-th, counted from the first frame of each sequence.
Without split files every sequence goes to ``all`` (with ``trainskip``).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from dfnet.data.formats._common import content_lines, pose_from_4x4, read_number_grid, read_text
from dfnet.data.images import image_size
from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene
from dfnet.errors import DataError

log = logging.getLogger(__name__)

NAME = "7scenes"
DEFAULT_INTRINSICS_640x480 = (585.0, 585.0, 320.0, 240.0)
_FRAME = re.compile(r"^frame-(\d+)\.(color\.(?:png|jpg|jpeg)|pose\.txt)$", re.IGNORECASE)
_SPLIT_LINE = re.compile(r"^sequence[-_ ]?(\d+)$", re.IGNORECASE)


def _seq_dirs(root: Path) -> list[Path]:
    return sorted(p for p in root.glob("seq*") if p.is_dir() and re.fullmatch(r"seq-?\d+", p.name))


def detect(root: Path) -> bool:
    return any(root.glob("*Split.txt")) or any(any(d.glob("frame-*.pose.txt")) for d in _seq_dirs(root))


def looked_for() -> str:
    return "7-Scenes: *Split.txt or seq-XX/frame-NNNNNN.pose.txt"


def _seq_number(name: str) -> int:
    return int(re.sub(r"\D", "", name))


def read_split_file(path: Path) -> list[tuple[int, int]]:
    """(sequence number, line number) of each ``sequenceN`` line; DataError when empty or malformed."""
    entries = []
    for lineno, line in content_lines(read_text(path)):
        m = _SPLIT_LINE.match(line)
        if not m:
            raise DataError(path, f"expected a line 'sequenceN', found {line[:60]!r}", line=lineno)
        entries.append((int(m.group(1)), lineno))
    if not entries:
        raise DataError(path, "split file is empty: expected one 'sequenceN' line per sequence")
    return entries


def _list_sequence(seq_dir: Path) -> list[tuple[int, Path, Path]]:
    """Sorted (frame number, colour path, pose path); an image without pose (or the reverse) is an error."""
    colours: dict[int, Path] = {}
    poses: dict[int, Path] = {}
    for p in seq_dir.iterdir():
        m = _FRAME.match(p.name)
        if not m:
            continue
        target = poses if m.group(2).lower() == "pose.txt" else colours
        target[int(m.group(1))] = p
    for n, p in sorted(colours.items()):
        if n not in poses:
            raise DataError(p, f"image without a pose: expected {p.parent / f'frame-{m_num(n)}.pose.txt'}")
    for n, p in sorted(poses.items()):
        if n not in colours:
            raise DataError(p, f"pose without an image: expected frame-{m_num(n)}.color.png or .color.jpg beside it")
    if not poses:
        raise DataError(seq_dir, "sequence folder has no frame-NNNNNN.pose.txt / .color.png frames")
    return [(n, colours[n], poses[n]) for n in sorted(poses)]


def m_num(n: int) -> str:
    return f"{n:06d}"


def read_intrinsics_file(path: Path) -> tuple[float, float, float, float]:
    k = read_number_grid(path, (9,)).reshape(3, 3)
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    if fx <= 0 or fy <= 0:
        raise DataError(path, f"expected a 3x3 K with positive focal lengths, found fx={fx}, fy={fy}")
    return float(fx), float(fy), float(cx), float(cy)


def _find_seq_dir(root: Path, number: int, split_file: Path, line: int, dirs: dict[int, Path]) -> Path:
    if number not in dirs:
        raise DataError(
            split_file, f"names sequence{number} but there is no folder {root / f'seq-{number:02d}'}", line=line
        )
    return dirs[number]


def parse(root: Path, *, intrinsics=None, trainskip: int = 1, testskip: int = 1, skip_missing: bool = False) -> Scene:
    root = Path(root)
    dirs = {_seq_number(d.name): d for d in _seq_dirs(root)}
    split_files = sorted(root.glob("*Split.txt"))
    # split -> list of sequence dirs (order kept)
    wanted: dict[str, list[Path]] = {}
    for sf in split_files:
        split = sf.name[: -len("Split.txt")].lower() or "split"
        wanted[split] = [_find_seq_dir(root, n, sf, line, dirs) for n, line in read_split_file(sf)]
    if not wanted:
        if not dirs:
            raise DataError(root, "no split files and no seq-XX folders")
        wanted = {"all": [dirs[k] for k in sorted(dirs)]}
    listed = {d: _list_sequence(d) for d in dict.fromkeys(d for ds in wanted.values() for d in ds)}

    selected: dict[str, list[tuple[Path, int]]] = {}
    for split, seqs in wanted.items():
        skip = trainskip if split in ("train", "all") else testskip
        selected[split] = [(d, k) for d in seqs for k in range(0, len(listed[d]), skip)]
    keys = sorted(dict.fromkeys(k for v in selected.values() for k in v), key=lambda dk: (dk[0].name, dk[1]))
    index = {k: i for i, k in enumerate(keys)}

    names, poses, seqs, hws = [], [], [], []
    size_cache: dict[Path, tuple[int, int]] = {}
    for d, k in keys:
        _, colour, pose_path = listed[d][k]
        poses.append(pose_from_4x4(pose_path, read_number_grid(pose_path, (12, 16))))
        names.append(colour.relative_to(root).as_posix())
        seqs.append(d.name)
        if d not in size_cache:
            size_cache[d] = image_size(colour)
        hws.append(size_cache[d])
    hw = np.asarray(hws, dtype=np.int64).reshape(-1, 2)
    if intrinsics is not None:
        k = np.tile(np.asarray(intrinsics, dtype=np.float64), (len(keys), 1))
    elif (root / "camera-intrinsics.txt").exists():
        k = np.tile(np.asarray(read_intrinsics_file(root / "camera-intrinsics.txt")), (len(keys), 1))
    else:
        base = np.asarray(DEFAULT_INTRINSICS_640x480)
        sx, sy = hw[:, 1] / 640.0, hw[:, 0] / 480.0
        k = base * np.stack([sx, sy, sx, sy], axis=1)
    splits = {s: np.asarray([index[x] for x in v], dtype=np.int64) for s, v in selected.items()}
    return Scene(
        root=root,
        format=NAME,
        names=tuple(names),
        world_from_cam_raw=np.asarray(poses, dtype=np.float64).reshape(-1, 3, 4),
        intrinsics=k.reshape(-1, 4),
        image_hw=hw,
        splits=splits,
        normalization=Normalization.identity(),
        sequence=tuple(seqs),
    )


def depth_path(scene: Scene, i: int) -> Path:
    name = scene.names[i]
    return scene.root / re.sub(r"\.color\.\w+$", ".depth.png", name)


def spread_picks(indices: np.ndarray, max_frames: int) -> list[int]:
    """Up to ``max_frames`` of ``indices``, evenly spread, without repeats."""
    picks = np.asarray(indices)[np.linspace(0, len(indices) - 1, min(max_frames, len(indices))).astype(int)]
    return list(dict.fromkeys(int(x) for x in picks))


def read_depth_m(path: Path) -> np.ndarray:
    """A 7-Scenes depth PNG (uint16 millimetres) in metres, shape (H, W); 0 where invalid."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            d = np.asarray(im).astype(np.float64)
    except (OSError, ValueError, SyntaxError) as e:
        raise DataError(path, f"cannot decode depth image (expected uint16 millimetres): {e}") from None
    return np.where(d < 65535, d, 0.0) / 1000.0


def depth_samples(scene: Scene, indices: np.ndarray, max_frames: int = 8) -> np.ndarray | None:
    """Valid depths in metres (1-D) from up to ``max_frames`` of the given frames' depth PNGs, or None."""
    values = []
    for i in spread_picks(indices, max_frames):
        path = depth_path(scene, i)
        if path.exists():
            d = read_depth_m(path)
            d = d[d > 0]
            values.append(d[:: max(1, d.size // 20000)])
    if not values:
        return None
    out = np.concatenate(values)
    return out if out.size else None
