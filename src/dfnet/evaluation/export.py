"""Export a run's predictions for a split as a pose file in the dataset's metric (raw) frame."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from dfnet.errors import ConfigError
from dfnet.evaluation.posefiles import PoseFormat, write_poses
from dfnet.geometry import pose_errors

log = logging.getLogger(__name__)


def flat_name(name: str) -> str:
    """``seq-01/frame-000000.color.png`` -> ``seq-01-frame-000000.color.png`` (ACE's 7-Scenes naming)."""
    return name.replace("\\", "/").strip("/").replace("/", "-")


def export_predictions(
    out: str | Path,
    names,
    world_from_cam,
    gt_world_from_cam=None,
    format: PoseFormat = "12col",
    *,
    loss=None,
    header: str | None = None,
) -> Path:
    """Write predictions (n, 3, 4) raw frame as ``format``; per-frame errors come from ``gt_world_from_cam``.

    ACE files get flattened names (no folders, as ACE writes them) and no comment header (ACE's
    ``eval_poses.py`` reads every line); TUM files get the frame index as the timestamp (what evo
    and other TUM tools parse) and the index -> image name list as ``#`` comments; map-free
    confidence is ``1 / (1 + loss)`` when a per-frame loss is given (lower loss, higher confidence),
    else 1.
    """
    pred = torch.as_tensor(np.asarray(world_from_cam, dtype=np.float64))
    kw: dict = {}
    if gt_world_from_cam is not None and format == "ace":
        t_err, r_err = pose_errors(pred, torch.as_tensor(np.asarray(gt_world_from_cam, dtype=np.float64)))
        kw = {"rot_err_deg": r_err.numpy(), "tr_err_m": t_err.numpy()}
    if format == "mapfree" and loss is not None:
        kw = {"confidence": 1.0 / (1.0 + np.asarray(loss, dtype=np.float64).reshape(-1))}
    names = [flat_name(n) for n in names] if format == "ace" else list(names)
    if format == "tum":  # numeric timestamps (the frame index) so evo and other TUM tools read the file
        listing = "\n".join(f"frame {i}: {n}" for i, n in enumerate(names))
        header = f"{header}\n{listing}" if header else listing
        names = None
    return write_poses(out, pred, format, names, header=header if format in ("12col", "tum") else None, **kw)


def export_poses(
    run: str | Path,
    out: str | Path,
    *,
    split: str = "test",
    format: PoseFormat = "12col",
    gt_out: str | Path | None = None,
    refine: int = 0,
) -> list[Path]:
    """Predict ``split`` with the run's model and write the poses (and optionally the ground truth) as ``format``.

    Returns the written paths (predictions first).
    """
    try:
        from dfnet.evaluation.run_eval import predict_split  # the DFNet stage; imported lazily
    except ImportError as e:
        raise ConfigError(f"cannot export {run}: the DFNet evaluation module is not available ({e})") from e

    p = predict_split(Path(run), split, refine=refine)
    gt = np.asarray(p.gt, dtype=np.float64)
    header = (f"dfnet export-poses {run} --split {split} --refine {refine}: camera-to-world, raw dataset frame "
              f"(metres, OpenCV camera axes)")
    loss = getattr(p, "loss", None)
    paths = [export_predictions(out, p.names, p.world_from_cam, gt, format, loss=loss, header=header)]
    if gt_out is not None:
        paths.append(export_predictions(gt_out, p.names, gt, None, format,
                                        header=f"ground truth of split {split} of the run {run}'s dataset"))
    log.info("wrote %d poses of split %s to %s", len(gt), split, paths[0])
    return paths
