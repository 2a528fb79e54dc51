"""Evaluate a DFNet (or DFNet_dm) run on a split: predictions in the dataset's metric frame and error summaries.

The network regresses raw 12-D poses in the APR frame; every prediction is reshaped to 3x4, its rotation
projected onto SO(3) by SVD, optionally refined (``refine`` steps of direct feature matching against the
run's NeRF-H) and converted to the raw frame with the run's ``normalization.raw_from_apr``. Errors are
then measured against the raw ground truth (metres, degrees).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import torch

from dfnet.atomic import atomic_write_json
from dfnet.data.frames import Frames, load_frames
from dfnet.data.loading import load_scene
from dfnet.data.normalization import Normalization
from dfnet.data.splits import apply_split_rule
from dfnet.device import pick_device
from dfnet.errors import ConfigError
from dfnet.evaluation.export import export_predictions
from dfnet.evaluation.metrics import summarize_errors
from dfnet.evaluation.posefiles import PoseFormat
from dfnet.evaluation.predictions import Predictions
from dfnet.geometry import matrix_from_pose12, pose_errors, project_to_so3
from dfnet.runs import DfnetRun, FinetuneRun, load_run

log = logging.getLogger(__name__)


def _load_run(run: Path) -> DfnetRun | FinetuneRun:
    """The DFNet or DFNet_dm run to evaluate; it must name its dataset."""
    info = load_run(run, "dfnet", "finetune")
    if info.data is None:
        raise ConfigError(f"{info.file}: no 'data' entry (the dataset the run was trained on)")
    return info


def _timed(fn, device: torch.device):
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    t0 = time.perf_counter()
    out = fn()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return out, time.perf_counter() - t0


def _refine(
    model,
    nerf_run,
    frames: Frames,
    apr: torch.Tensor,
    steps: int,
    device,
    batch: int,
    info: DfnetRun | FinetuneRun,
    renderer=None,
    matching: str | None = None,
    render_scale: float | None = None,
):
    from dfnet.localization.refine import extractor_for_run, refine_config_for_run, refine_poses

    if renderer is None:
        from dfnet.models.nerfh import load_nerf

        if nerf_run is None:
            raise ConfigError("--refine needs the run's NeRF-H, but its config.json names none")
        renderer = load_nerf(nerf_run, device)
    poses, losses = [], []
    extractor = extractor_for_run(info, model, device)
    for i in range(0, len(frames), batch):
        sl = slice(i, i + batch)
        res = refine_poses(
            extractor,
            renderer,
            frames.images[sl],
            apr[sl],
            frames.intrinsics[sl],
            frames.histograms[sl],
            steps,
            refine_config_for_run(info, matching, render_scale),
        )
        poses.append(res.world_from_cam_apr.detach())
        losses.append(res.loss.detach())
    return torch.cat(poses), torch.cat(losses)


def predict_split(
    run: str | Path,
    split: str = "test",
    refine: int = 0,
    *,
    batch: int = 16,
    device: str | torch.device | None = None,
    renderer=None,
    refine_matching: str | None = None,
    refine_render_scale: float | None = None,
    split_rule: str | None = None,
) -> Predictions:
    """Predict every frame of ``split`` of the run's dataset with its selected model (``RUN/model.pt``).

    ``refine`` > 0 refines each pose by that many steps of direct matching against the run's NeRF-H
    (``renderer`` overrides loading it, for tests), with the run's own matching loss and render size, or
    ``refine_matching`` ('feature' or 'photometric') and ``refine_render_scale`` (a fraction of the input size
    per side). ``split_rule`` replaces the run's own (:mod:`dfnet.data.splits`).
    """
    from dfnet.models.dfnet import load_dfnet

    run = Path(run)
    if load_run(run).stage == "retrieval":  # the nearest training image's pose (dfnet.evaluation.retrieval)
        if refine:
            raise ConfigError(f"{run}: a retrieval run has no network to refine with; use --refine 0")
        from dfnet.evaluation.retrieval import predict_retrieval

        return predict_retrieval(
            run, split, device=pick_device(str(device) if device is not None else None), split_rule=split_rule
        )
    info = _load_run(run)
    data, hw, rule, nerf = info.data, info.input_hw, info.split_rule, info.nerf
    dev = pick_device(str(device) if device is not None else None)
    norm = Normalization.load(run / "normalization.json")
    scene = apply_split_rule(load_scene(data, normalization=norm), split_rule or rule)
    frames = load_frames(scene, split, hw).to(dev)
    model = load_dfnet(run, dev)

    def forward():
        with torch.no_grad():
            return torch.cat([model.predict_pose(frames.images[i : i + batch]) for i in range(0, len(frames), batch)])

    pose12, seconds = _timed(forward, dev)
    m = matrix_from_pose12(pose12.double())
    apr = torch.cat([project_to_so3(m[..., :3]), m[..., 3:]], dim=-1)
    loss = None
    if refine > 0:
        overrides = (refine_matching, refine_render_scale)  # of the run's own loss and render size
        (apr, loss_t), t_ref = _timed(
            lambda: _refine(model, nerf, frames, apr.float(), refine, dev, batch, info, renderer, *overrides), dev
        )
        seconds += t_ref
        apr = apr.double()
        loss = loss_t.double().cpu().numpy()
    raw = norm.raw_from_apr(apr.cpu())
    gt = np.asarray(scene.world_from_cam_raw[frames.indices], dtype=np.float64)
    return Predictions(
        names=frames.names,
        world_from_cam=raw.numpy(),
        gt=gt,
        ms_per_image=1000.0 * seconds / len(frames),
        loss=loss,
        outdoor=scene.outdoor,
    )


def evaluate_run(
    run: str | Path,
    split: str = "test",
    refine: int = 0,
    refine_matching: str | None = None,
    refine_render_scale: float | None = None,
    **kw,
) -> dict:
    """Errors of ``split`` (metric keys of :func:`summarize_errors` plus ``ms_per_image``, ``split``, ``refine``,
    and ``refine_matching`` and ``refine_render_scale`` when given).

    Writes ``RUN/eval-<split>.json`` and ``RUN/predictions-<split>.txt`` (12col: name + 12 numbers, raw frame);
    with refinement the names end in ``-refine<N>`` (then ``-<refine_matching>`` and ``-scale<refine_render_scale>``
    when given: ``eval-test-refine50-photometric-scale1.json``).
    """
    run = Path(run)
    p = predict_split(
        run, split, refine, refine_matching=refine_matching, refine_render_scale=refine_render_scale, **kw
    )
    t_err, r_err = pose_errors(torch.from_numpy(p.world_from_cam), torch.from_numpy(p.gt))
    result = {
        **summarize_errors(t_err.numpy(), r_err.numpy(), outdoor=p.outdoor),
        "ms_per_image": p.ms_per_image,
        "split": split,
        "refine": int(refine),
    }
    suffix = split if refine == 0 else f"{split}-refine{refine}"
    if refine and refine_matching is not None:
        result["refine_matching"] = refine_matching
        suffix += f"-{refine_matching}"
    if refine and refine_render_scale is not None:
        result["refine_render_scale"] = float(refine_render_scale)
        suffix += f"-scale{refine_render_scale:g}"
    atomic_write_json(run / f"eval-{suffix}.json", result)
    export_predictions(
        run / f"predictions-{suffix}.txt",
        p.names,
        p.world_from_cam,
        p.gt,
        "12col",
        loss=p.loss,
        header=f"dfnet eval {run} --split {split} --refine {refine}"
        f"{' --refine-matching ' + refine_matching if 'refine_matching' in result else ''}"
        f"{f' --refine-render-scale {refine_render_scale:g}' if 'refine_render_scale' in result else ''}: "
        "camera-to-world, raw frame",
    )
    log.info(
        "%s %s: median %.3f m / %.2f deg, mean %.3f m / %.2f deg, n=%d, %.1f ms/image",
        run,
        split,
        result["median_t_m"],
        result["median_r_deg"],
        result["mean_t_m"],
        result["mean_r_deg"],
        result["n"],
        result["ms_per_image"],
    )
    return result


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
    p = predict_split(Path(run), split, refine=refine)
    gt = np.asarray(p.gt, dtype=np.float64)
    header = (
        f"dfnet export-poses {run} --split {split} --refine {refine}: camera-to-world, raw dataset frame "
        f"(metres, OpenCV camera axes)"
    )
    paths = [export_predictions(out, p.names, p.world_from_cam, gt, format, loss=p.loss, header=header)]
    if gt_out is not None:
        paths.append(
            export_predictions(
                gt_out, p.names, gt, None, format, header=f"ground truth of split {split} of the run {run}'s dataset"
            )
        )
    log.info("wrote %d poses of split %s to %s", len(gt), split, paths[0])
    return paths
