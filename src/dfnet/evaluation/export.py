"""Write predicted poses (raw metric frame) as a pose file, with each format's conventions.

Predicting a run's split and exporting it (``dfnet export-poses``) is
:func:`dfnet.evaluation.run_eval.export_poses`, which calls :func:`export_predictions`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from dfnet.evaluation.posefiles import PoseFormat, write_poses
from dfnet.geometry import pose_errors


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
