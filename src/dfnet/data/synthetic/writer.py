"""``make_scene``: render the embedded room and write it in the 7-Scenes layout.

Layout written (see ``docs/architecture.md``)::

    OUT/TrainSplit.txt  TestSplit.txt  UnlabeledSplit.txt   (sequence1 / sequence2 / sequence3)
    OUT/camera-intrinsics.txt                              (3x3 K, 7-Scenes number format)
    OUT/scene.json                                         (settings, per-frame exposure and transients)
    OUT/seq-0N/frame-NNNNNN.color.png | .depth.png | .pose.txt

The folder is built as ``OUT.tmp-*`` beside ``OUT`` and renamed at the end, so an interrupted run
never leaves a folder that looks complete.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from PIL import Image

from dfnet.atomic import create_temp_dir
from dfnet.data.synthetic import exposure as ex
from dfnet.data.synthetic.layout import LIGHTS, ROOM_HI, ROOM_LO, default_layout
from dfnet.data.synthetic.noise import NoiseBank
from dfnet.data.synthetic.render import Occluders, render_frames
from dfnet.data.synthetic.shadows import build_shadow_map
from dfnet.data.synthetic.trajectory import (
    TEST_VISIT,
    TRAIN_PATH,
    UNLABELED_NEAR_TEST,
    UNLABELED_VISIT,
    Revisit,
    camera_path,
    follow_path,
    nearest_distances,
    revisit_path,
)
from dfnet.device import pick_device
from dfnet.errors import ConfigError

logger = logging.getLogger(__name__)

TRANSIENT_FRACTION = 0.15
"""Fraction of frames of every sequence with a transient occluder."""
SEQUENCES = (
    ("train", "Train", 1, None, ex.TRAIN_EXPOSURE),
    ("test", "Test", 2, TEST_VISIT, ex.TEST_EXPOSURE),
    ("unlabeled", "Unlabeled", 3, UNLABELED_VISIT, ex.TEST_EXPOSURE),
)
"""(split, split-file prefix, sequence number, revisit of the training route (None: the route itself),
exposure range) of each sequence."""


@dataclass(frozen=True)
class Follow:
    """A walk along the displaced path of sequence ``leader`` (a revisit), ``visit`` off it."""

    leader: int
    visit: Revisit


UnlabeledWalk = Literal["route", "test"]
UNLABELED_WALKS: dict[str, Revisit | Follow] = {"route": UNLABELED_VISIT, "test": Follow(2, UNLABELED_NEAR_TEST)}
"""The unlabeled sequence's walk: 'route', another revisit of the training route (its offsets independent of
the test walk's), or 'test', along the test walk's path a few centimetres off it (the area the test frames
cover, at other poses)."""


def sequence_poses(n: int, number: int, visit: Revisit | Follow | None, seed: int) -> np.ndarray:
    """Camera-to-world poses (n, 4, 4) of sequence ``number``: the training route, a revisit of it, or a walk
    along another sequence's revisit."""
    route_rng = np.random.default_rng([seed, 1, 1])
    if visit is None:
        return camera_path(n, TRAIN_PATH, route_rng)
    if isinstance(visit, Follow):
        leader = {num: v for _, _, num, v, _ in SEQUENCES}[visit.leader]
        return follow_path(
            n,
            TRAIN_PATH,
            route_rng,
            leader,
            np.random.default_rng([seed, visit.leader, 1]),
            visit.visit,
            np.random.default_rng([seed, number, 1]),
        )
    return revisit_path(n, TRAIN_PATH, route_rng, visit, np.random.default_rng([seed, number, 1]))


def format_7scenes_number(v: float) -> str:
    """One number as the 7-Scenes pose files print it: ``%.7e`` with a 3-digit exponent, right-aligned in 16."""
    mant, exp = f"{v:.7e}".split("e")
    return f"{mant}e{exp[0]}{abs(int(exp)):03d}".rjust(16)


def pose_text(world_from_cam: np.ndarray) -> str:
    """A 4x4 pose as a 7-Scenes ``.pose.txt`` (tab after every number, CRLF line ends)."""
    return "".join("".join(format_7scenes_number(x) + "\t" for x in row) + "\r\n" for row in world_from_cam)


def intrinsics_text(fx: float, fy: float, cx: float, cy: float) -> str:
    """3x3 K in the format of the 7-Scenes ``camera-intrinsics.txt``."""
    k = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return "".join("".join(f"{x: .8e}\t" for x in row) + "\n" for row in k)


def _write_sequence(
    folder: Path,
    poses: np.ndarray,
    gains,
    gammas,
    tr: ex.Transients,
    hw,
    intr,
    prims,
    bank,
    maps,
    device,
    chunk_frames: int,
    progress: Callable[[int], None] | None,
) -> None:
    folder.mkdir()
    n = poses.shape[0]
    for start in range(0, n, chunk_frames):
        sl = slice(start, min(n, start + chunk_frames))
        pose_t = torch.tensor(poses[sl, :3, :], dtype=torch.float32, device=device)
        k_t = torch.tensor(intr, dtype=torch.float32, device=device).expand(pose_t.shape[0], 4)
        centres = poses[sl, :3, :3] @ tr.offset_cam[sl, :, None]
        occ = Occluders(
            center=torch.tensor(centres[..., 0] + poses[sl, :3, 3], dtype=torch.float32, device=device),
            radius=torch.tensor(tr.radius[sl], dtype=torch.float32, device=device),
            hue=torch.tensor(tr.hue[sl], dtype=torch.float32, device=device),
        )
        colour, depth, _ = render_frames(pose_t, k_t, hw, prims, bank, occ, shadow_maps=maps)
        colour, depth = colour.cpu().numpy(), depth.cpu().numpy()
        for j in range(colour.shape[0]):
            i = start + j
            stem = folder / f"frame-{i:06d}"
            rgb = ex.apply_exposure(colour[j], float(gains[i]), float(gammas[i]))
            Image.fromarray(rgb).save(f"{stem}.color.png", format="PNG", compress_level=1)
            mm = np.where(np.isfinite(depth[j]), np.round(depth[j] * 1000.0), 0).clip(0, 65535).astype(np.uint16)
            Image.fromarray(mm).save(f"{stem}.depth.png", format="PNG", compress_level=1)
            Path(f"{stem}.pose.txt").write_bytes(pose_text(poses[i]).encode("ascii"))
            if progress is not None:
                progress(1)


def make_scene(
    out: str | Path,
    *,
    height: int = 120,
    width: int = 160,
    n_train: int = 1000,
    n_test: int = 100,
    n_unlabeled: int = 100,
    seed: int = 0,
    unlabeled_walk: UnlabeledWalk = "route",
    unlabeled_transients: float = TRANSIENT_FRACTION,
    overwrite: bool = False,
    device: str | torch.device | None = None,
    threads: int | None = 1,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Render the embedded synthetic room into ``out`` (7-Scenes layout) and return ``out``.

    Deterministic: the same arguments give byte-identical files on the same kind of device (``device``:
    default :func:`dfnet.device.pick_device`; CPU and CUDA may differ by one 8-bit level in rare
    pixels, from last-bit differences in float32 maths). ``out`` may be
    missing or an empty folder; an existing non-empty folder is replaced only with ``overwrite``.
    ``unlabeled_walk`` picks the unlabeled sequence's walk (:data:`UNLABELED_WALKS`) and
    ``unlabeled_transients`` the fraction of its frames with a transient occluder (content the maps never saw);
    the train and test sequences depend on neither. ``progress`` is called with 1 after every written frame.
    ``threads`` caps torch's intra-op CPU threads while rendering (restored afterwards; None keeps the current
    setting): the ray caster runs many medium-sized ops, where OpenMP's spinning threads can make several
    threads much slower than one on a shared machine.
    """
    out = Path(out)
    if min(height, width) < 4 or min(n_train, n_test) < 1 or n_unlabeled < 0:
        raise ConfigError(
            f"make-scene: need height, width >= 4, n_train, n_test >= 1 (got {height}x{width}, "
            f"{n_train}/{n_test}/{n_unlabeled})"
        )
    if unlabeled_walk not in UNLABELED_WALKS:
        raise ConfigError(f"make-scene: unlabeled walk {unlabeled_walk!r}; expected one of {sorted(UNLABELED_WALKS)}")
    if not 0.0 <= unlabeled_transients <= 1.0:
        raise ConfigError(f"make-scene: unlabeled transient fraction must be in [0, 1], got {unlabeled_transients}")
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not overwrite)):
        raise ConfigError(f"{out}: exists and is not an empty folder; choose another path or pass overwrite")
    t0 = time.perf_counter()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = create_temp_dir(out.parent, f"{out.name}.tmp-")
    dev = pick_device(None if device is None else str(device))
    prev_threads = torch.get_num_threads()
    try:
        if threads is not None and dev.type == "cpu":
            torch.set_num_threads(threads)
        info = _build(
            tmp,
            height,
            width,
            {"train": n_train, "test": n_test, "unlabeled": n_unlabeled},
            seed,
            UnlabeledSequence(unlabeled_walk, unlabeled_transients),
            dev,
            progress,
        )
        (tmp / "scene.json").write_text(json.dumps(info, indent=1) + "\n")
        if out.exists():
            old = out.parent / f"{out.name}.old-{os.getpid()}"
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        torch.set_num_threads(prev_threads)
    logger.info("wrote %s in %.1f s on %s", out, time.perf_counter() - t0, dev)
    return out


def scene_assets(seed: int, height: int, device: str | torch.device = "cpu"):
    """(primitives, noise bank, shadow maps) that ``make_scene`` renders with for this seed and image height."""
    prims = default_layout()
    bank = NoiseBank(seed, device=device)
    maps = tuple(build_shadow_map(light[:3], prims, min(1024, max(256, 3 * height)), device) for light in LIGHTS)
    return prims, bank, maps


@dataclass(frozen=True)
class UnlabeledSequence:
    walk: UnlabeledWalk
    transient_fraction: float


def _frame_record(name: str, gain: float, gamma: float, tr, i: int) -> dict:
    """scene.json's entry for frame ``i``: its exposure and, when it has one, its transient occluder."""
    rec = {"name": name, "gain": round(float(gain), 6), "gamma": round(float(gamma), 6), "transient": bool(tr.flags[i])}
    if tr.flags[i]:
        rec["transient_center_cam"] = [round(float(x), 6) for x in tr.offset_cam[i]]
        rec["transient_radius"] = round(float(tr.radius[i]), 6)
    return rec


def _build(
    root: Path,
    height: int,
    width: int,
    counts: dict[str, int],
    seed: int,
    unlabeled: UnlabeledSequence,
    device,
    progress,
) -> dict:
    f = 585.0 * width / 640.0
    intr = (f, f, width / 2.0, height / 2.0)
    (root / "camera-intrinsics.txt").write_text(intrinsics_text(*intr))
    prims, bank, maps = scene_assets(seed, height, device)
    sequences, centres = {}, {}
    for split, prefix, number, visit, exp_range in SEQUENCES:
        n = counts[split]
        if n == 0:
            continue
        (root / f"{prefix}Split.txt").write_text(f"sequence{number}\n")
        if split == "unlabeled":
            visit, transients = UNLABELED_WALKS[unlabeled.walk], unlabeled.transient_fraction
        else:
            transients = TRANSIENT_FRACTION
        poses = sequence_poses(n, number, visit, seed)
        gains, gammas = ex.exposure_schedule(n, exp_range, np.random.default_rng([seed, number, 2]))
        tr = ex.draw_transients(n, transients, np.random.default_rng([seed, number, 3]))
        folder = f"seq-{number:02d}"
        _write_sequence(
            root / folder,
            poses,
            gains,
            gammas,
            tr,
            (height, width),
            intr,
            prims,
            bank,
            maps,
            device,
            max(1, (1 << 18) // (height * width)),
            progress,
        )
        centres[split] = poses[:, :3, 3]
        sequences[split] = {
            "folder": folder,
            "split_file": f"{prefix}Split.txt",
            "log2_gain_range": [float(np.log2(gains).min()), float(np.log2(gains).max())],
            "gamma_range": [float(gammas.min()), float(gammas.max())],
            "transient_fraction": float(tr.flags.mean()),
            "frames": [_frame_record(f"{folder}/frame-{i:06d}", gains[i], gammas[i], tr, i) for i in range(n)],
        }
    d = nearest_distances(centres["test"], centres["train"])
    return {
        "generator": "dfnet.data.synthetic",
        "format_version": 1,
        "settings": {
            "height": height,
            "width": width,
            "n_train": counts["train"],
            "n_test": counts["test"],
            "n_unlabeled": counts["unlabeled"],
            "seed": seed,
            "transient_fraction": TRANSIENT_FRACTION,
            "unlabeled_walk": unlabeled.walk,
            "unlabeled_transient_fraction": unlabeled.transient_fraction,
        },
        "intrinsics": {"fx": intr[0], "fy": intr[1], "cx": intr[2], "cy": intr[3]},
        "world": "metres, z up, floor at z=0; poses camera-to-world with OpenCV camera axes",
        "room": {"lo": list(ROOM_LO), "hi": list(ROOM_HI)},
        "exposure_model": "colour = clip(gain * linear, 0, 1) ** (1 / gamma), 8-bit",
        "depth_model": "uint16 millimetres along the optical axis, 0 = invalid; transients included",
        "test_to_train_median_m": float(np.median(d)),
        "sequences": sequences,
    }
