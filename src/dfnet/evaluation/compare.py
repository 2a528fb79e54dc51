"""Evaluate a per-frame pose file against a ground-truth pose file, the way the field does.

Rows are matched by image name when both files have names (keys), by order otherwise. Names match
exactly first; failing that, after flattening folders (``seq-01/frame-000000.color.png`` and ACE's
``seq-01-frame-000000.color.png`` are the same frame), and failing that by base name when base names
are unique on both sides. Both rotations are projected onto SO(3) before the angle is measured
(:func:`dfnet.geometry.pose_errors`), and the summary has exactly the keys of ``dfnet eval``
(:func:`dfnet.evaluation.metrics.summarize_errors`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

import numpy as np
import torch

from dfnet.atomic import atomic_write_text
from dfnet.errors import DataError
from dfnet.evaluation.metrics import summarize_errors
from dfnet.evaluation.posefiles import PoseFile, PoseFormat, read_poses
from dfnet.geometry import pose_errors

log = logging.getLogger(__name__)

GtFormat = Literal[PoseFormat, "scene"]
"""Ground-truth formats: the pose-file formats, or ``scene`` (a dataset folder and a split)."""


@dataclass(frozen=True)
class MatchedErrors:
    """Per-frame errors after matching a prediction file to its ground truth."""

    names: tuple[str, ...] | None
    """Ground-truth names of the matched rows, in ground-truth order (None when matched by order)."""
    t_err_m: np.ndarray
    """(n,) translation error (L2 between camera centres, file units, metres)."""
    r_err_deg: np.ndarray
    """(n,) rotation error in degrees (both rotations projected onto SO(3) first)."""
    matched_by: Literal["name", "order"]
    """How rows were paired."""
    pred_world_from_cam: np.ndarray
    """(n, 3, 4) matched predictions, ground-truth order."""
    gt_world_from_cam: np.ndarray
    """(n, 3, 4) ground truth."""


def _flat(name: str) -> str:
    return name.replace("\\", "/").strip("/").replace("/", "-")


def _base(name: str) -> str:
    return PurePosixPath(name.replace("\\", "/")).name


def _index_by(names: Sequence[str], key: Callable[[str], str]) -> dict[str, int] | None:
    out: dict[str, int] = {}
    for i, n in enumerate(names):
        k = key(n)
        if k in out:
            return None  # keys not unique under this normalisation
        out[k] = i
    return out


def _match_names(pred: PoseFile, gt: PoseFile) -> np.ndarray:
    """Index into ``pred`` for every ground-truth row; raises DataError naming the unmatched frames."""
    assert pred.names is not None and gt.names is not None
    if len(set(gt.names)) != len(gt.names):
        dup = next(n for n in gt.names if gt.names.count(n) > 1)
        raise DataError(gt.path, f"image name {dup!r} appears more than once")
    if len(set(pred.names)) != len(pred.names):
        dup = next(n for n in pred.names if pred.names.count(n) > 1)
        raise DataError(pred.path, f"image name {dup!r} appears more than once")
    best: tuple[int, list[str], list[str]] | None = None
    for key in (lambda s: s, _flat, _base):
        pi, gi = _index_by(pred.names, key), _index_by(gt.names, key)
        if pi is None or gi is None:
            continue
        missing = [n for n in gt.names if key(n) not in pi]
        extra = [n for n in pred.names if key(n) not in gi]
        if not missing and not extra:
            return np.asarray([pi[key(n)] for n in gt.names], dtype=np.int64)
        if best is None or len(missing) + len(extra) < best[0]:
            best = (len(missing) + len(extra), missing, extra)
    assert best is not None
    _, missing, extra = best
    parts = []
    if missing:
        parts.append(f"{len(missing)} ground-truth frame(s) have no prediction (e.g. {', '.join(missing[:3])})")
    if extra:
        parts.append(f"{len(extra)} predicted frame(s) are not in {gt.path} (e.g. {', '.join(extra[:3])})")
    raise DataError(pred.path, "; ".join(parts))


def match_pose_files(pred: PoseFile, gt: PoseFile) -> MatchedErrors:
    """Pair the rows of ``pred`` with ``gt`` (by name when both have comparable names) and measure errors."""
    by_name = pred.names is not None and gt.names is not None and pred.numeric_names == gt.numeric_names
    if by_name:
        idx = _match_names(pred, gt)
        p = pred.world_from_cam[idx]
    else:
        if len(pred) != len(gt):
            raise DataError(
                pred.path,
                f"{len(pred)} poses but the ground truth {gt.path} has {len(gt)}; without "
                "image names on both sides rows are matched by order, so the counts must agree",
            )
        p = pred.world_from_cam
    t_err, r_err = pose_errors(torch.from_numpy(p), torch.from_numpy(gt.world_from_cam))
    return MatchedErrors(
        names=gt.names if by_name else None,
        t_err_m=t_err.numpy(),
        r_err_deg=r_err.numpy(),
        matched_by="name" if by_name else "order",
        pred_world_from_cam=p,
        gt_world_from_cam=gt.world_from_cam,
    )


def scene_ground_truth(path: str | Path, split: str = "test") -> tuple[PoseFile, bool]:
    """The camera-to-world poses (raw frame) and names of a dataset split, as a :class:`PoseFile`.

    Also returns whether the dataset is outdoor (:attr:`dfnet.data.scene.Scene.outdoor`, the one rule
    ``dfnet eval`` uses too). Any layout ``load_scene`` reads.
    """
    from dfnet.data.loading import load_scene  # the data layer, only when a dataset is the ground truth

    scene = load_scene(path, skip_missing=True)
    idx = scene.split(split)
    pf = PoseFile(Path(path), "scene", np.asarray(scene.world_from_cam_raw)[idx], tuple(scene.names[i] for i in idx))
    return pf, scene.outdoor


def evaluate_matched(
    pred: str | Path,
    gt: str | Path,
    format: PoseFormat = "12col",
    gt_format: GtFormat | None = None,
    *,
    split: str = "test",
    outdoor: bool = False,
) -> tuple[MatchedErrors, dict]:
    """:func:`evaluate_pose_files` that also returns the per-frame errors."""
    pf = read_poses(pred, format)
    if gt_format == "scene":
        gf, scene_outdoor = scene_ground_truth(gt, split)
        outdoor = outdoor or scene_outdoor
    else:
        gf = read_poses(gt, gt_format or format)
    m = match_pose_files(pf, gf)
    log.info("matched %d frames of %s to %s by %s", len(m.t_err_m), pred, gt, m.matched_by)
    return m, summarize_errors(m.t_err_m, m.r_err_deg, outdoor=outdoor)


def evaluate_pose_files(
    pred: str | Path,
    gt: str | Path,
    format: PoseFormat = "12col",
    gt_format: GtFormat | None = None,
    *,
    split: str = "test",
    outdoor: bool = False,
) -> dict:
    """Median/mean errors and threshold accuracies of the poses in ``pred`` against ``gt``.

    ``gt_format`` defaults to ``format``; ``"scene"`` means ``gt`` is a dataset folder (any layout
    :func:`dfnet.data.loading.load_scene` reads) whose ``split`` is the ground truth (outdoor
    thresholds are then added for Cambridge-style scenes). Returns the keys of ``dfnet eval``:
    ``median_t_m``, ``median_r_deg``, ``mean_t_m``, ``mean_r_deg``, ``acc``, ``n``.
    """
    return evaluate_matched(pred, gt, format, gt_format, split=split, outdoor=outdoor)[1]


def write_frame_errors(m: MatchedErrors, path: str | Path) -> Path:
    """Per-frame errors as text: ``name t_err_m r_err_deg`` (the row index when matched by order)."""
    names = m.names if m.names is not None else [str(i) for i in range(len(m.t_err_m))]
    lines = ["# name t_err_m r_err_deg"] + [
        f"{n} {float(t)!r} {float(r)!r}" for n, t, r in zip(names, m.t_err_m, m.r_err_deg, strict=True)
    ]
    atomic_write_text(path, "\n".join(lines) + "\n")
    return Path(path)
