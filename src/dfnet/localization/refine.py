"""Per-image test-time pose refinement by direct matching (the paper's "pose refiner" use of L_dm).

Each query's pose is ``P = P0 @ U(xi)`` with ``P0`` the SVD-projected prediction and ``xi = (omega, v)``
a camera-frame update: ``dfnet.geometry.se3_exp`` (rotation in radians about the camera centre, then
translation in metres along the camera axes), or with ``pivot`` ``dfnet.geometry.pivot_update`` (the
rotation turns the camera about the point at the median rendered depth of the start pose, which
decouples it from the sideways translation). ``xi`` starts at 0 and is optimised with Adam, with
separate learning rates for the rotation and the translation part, on the same matching loss as
DFNet_dm. Every image has its own twist, so a batch is refined independently (the loss is summed).

The pose with the lowest loss seen (including the start) is returned, so refinement never makes the
unsupervised loss worse; the loss is the confidence signal ``dfnet localize`` prints.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import torch
from torch import Tensor, nn

from dfnet.data.images import scale_intrinsics
from dfnet.geometry import compose, pivot_update, project_to_so3, se3_exp
from dfnet.localization.matching import (
    MatchingConfig,
    check_render_scale,
    extract_features,
    low_res_hw,
    matching_loss,
    render_for_matching,
)
from dfnet.runs import DfnetRun, FinetuneRun
from dfnet.schedules import half_cosine, set_lr

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RefineConfig:
    """Test-time refinement settings."""

    lr_rot: float = 0.01
    """Adam learning rate of the rotation part of the update (radians); NeFeS used 0.01."""
    lr_trans: float = 0.03
    """Adam learning rate of the translation part (APR-frame metres). NeFeS used 0.1; 0.03 won with the pivot
    update on the synthetic room (docs/benchmarks.md, "Measurements behind the defaults")."""
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    """What the loss compares (the same as DFNet_dm's fine-tuning)."""
    keep_best: bool = True
    """Return the lowest-loss pose seen rather than the last one."""
    lr_schedule: Literal["constant", "cosine"] = "constant"
    """'cosine' lowers both rates to 0 over the ``steps`` (half a cosine); 'constant' keeps them (NeFeS). They tied
    on redkitchen's held-out frames (docs/benchmarks.md, "Measurements behind the defaults")."""
    pivot: bool = True
    """Rotate about the median rendered depth of the start pose instead of the camera centre (needs a
    renderer with ``median_depth``; others turn about the centre). The two updates are compared in the
    refinement tables of docs/benchmarks.md, section ``dm``."""


@dataclass(frozen=True)
class RefineResult:
    """Refined poses and their final matching loss."""

    world_from_cam_apr: Tensor
    """(B, 3, 4) refined camera-to-world poses, APR frame, rotations orthonormal."""
    loss: Tensor
    """(B,) matching loss at the returned poses (lower is a better match)."""
    initial_loss: Tensor
    """(B,) matching loss at the (SVD-projected) starting poses."""


def refine_config_for_run(
    run: DfnetRun | FinetuneRun, matching: str | None = None, render_scale: float | None = None
) -> RefineConfig:
    """The refinement a run implies: a DFNet_dm run refines with its own matching (photometric term
    included); a DFNet run with L_dm on the finest level at its own render size (``render_hw`` /
    ``input_hw``). ``matching`` ('feature' or 'photometric') replaces the kind of loss (another kind than the
    run's drops the photometric term), ``render_scale`` (a fraction of the input size per side, in
    (0, 1]) the render size."""
    check_render_scale(render_scale, "the refinement's render scale")
    if isinstance(run, FinetuneRun):
        mc = MatchingConfig(
            matching=run.option("matching"),
            cosine=run.option("cosine"),
            levels=tuple(run.option("levels")),
            photometric_weight=float(run.config.get("photometric_weight", 0.0)),
            render_scale=float(run.option("render_scale")),
        )
    else:
        mc = MatchingConfig(render_scale=run.render_hw[0] / run.input_hw[0])
    if matching is not None and matching != mc.matching:
        mc = dataclasses.replace(mc, matching=matching, photometric_weight=0.0)
    if render_scale is not None:
        mc = dataclasses.replace(mc, render_scale=render_scale)
    return RefineConfig(matching=mc)


def extractor_for_run(run: DfnetRun | FinetuneRun, model: nn.Module, device) -> nn.Module:
    """G of a run's feature refinement: the extractor a DFNet_dm run was fine-tuned with when it was another
    run's (``extractor_run``, frozen), else the run's own ``model``."""
    ext = run.extractor_run if isinstance(run, FinetuneRun) else None
    if ext is None:
        return model
    from dfnet.models.dfnet import load_dfnet

    return load_dfnet(ext, device).requires_grad_(False)


def orthonormal_pose(world_from_cam: Tensor) -> Tensor:
    """The pose with its rotation projected onto SO(3). (B, 3, 4) -> (B, 3, 4)."""
    return torch.cat([project_to_so3(world_from_cam[..., :3]), world_from_cam[..., 3:]], dim=-1)


def _set_grad(p: Tensor, g: Tensor | None) -> None:
    p.grad = torch.zeros_like(p) if g is None else g


def refine_poses(
    model: Callable[..., object] | None,
    renderer,
    images: Tensor,
    init_world_from_cam_apr: Tensor,
    intrinsics: Tensor,
    hist: Tensor,
    steps: int,
    config: RefineConfig = RefineConfig(),
) -> RefineResult:
    """Optimise each image's pose for ``steps`` Adam steps on the matching loss.

    ``model`` is the frozen feature extractor (a DFNet; put in eval mode here and restored after;
    unused for photometric matching), ``renderer`` has ``.render(world_from_cam_apr, intrinsics, hw,
    hist)``. ``steps = 0`` only evaluates the loss at the starting poses. Neither the model's nor the
    renderer's parameters receive gradients.

    Shape: images (B, 3, H, W) in [0, 1]; init_world_from_cam_apr (B, 3, 4); intrinsics (B, 4) for
    (H, W); hist (B, K) -> RefineResult.
    """
    mc = config.matching
    hw = tuple(images.shape[-2:])
    base = orthonormal_pose(init_world_from_cam_apr.detach().to(images.dtype))
    was_training = getattr(model, "training", False)
    if model is not None and hasattr(model, "eval"):
        model.eval()
    try:
        real_feats = None
        if mc.matching == "feature":
            with torch.no_grad():
                real_feats = extract_features(model, images, mc.levels)
        b = images.shape[0]
        rot = torch.zeros(b, 3, dtype=images.dtype, device=images.device, requires_grad=True)
        trans = torch.zeros(b, 3, dtype=images.dtype, device=images.device, requires_grad=True)
        opt = torch.optim.Adam([{"params": [rot], "lr": config.lr_rot}, {"params": [trans], "lr": config.lr_trans}])
        best_loss = torch.full((b,), float("inf"), dtype=images.dtype, device=images.device)
        best_pose = base.clone()
        initial = None
        depth = None
        if config.pivot and steps > 0 and hasattr(renderer, "median_depth"):
            low = low_res_hw(hw, mc.render_scale)
            depth = renderer.median_depth(base, scale_intrinsics(intrinsics, hw, low), low, hist).to(images.dtype)

        def update(xi: Tensor) -> Tensor:
            return se3_exp(xi) if depth is None else pivot_update(xi, depth)

        for step in range(steps + 1):
            pose = compose(base, update(torch.cat([rot, trans], dim=-1)))
            with torch.set_grad_enabled(step < steps):
                rendered = render_for_matching(renderer.render, pose, intrinsics, hw, hist, mc.render_scale, mc.clamp)
                loss = matching_loss(model, images, rendered, mc, real_features=real_feats)
            loss_d = loss.detach()
            if initial is None:
                initial = loss_d.clone()
            better = loss_d < best_loss if config.keep_best else torch.ones_like(loss_d, dtype=torch.bool)
            best_loss = torch.where(better, loss_d, best_loss)
            best_pose = torch.where(better[:, None, None], pose.detach(), best_pose)
            if step == steps:
                break
            g_rot, g_trans = torch.autograd.grad(loss.sum(), [rot, trans], allow_unused=True)
            _set_grad(rot, g_rot)
            _set_grad(trans, g_trans)
            if config.lr_schedule == "cosine":
                set_lr(opt, [lr * half_cosine(step / steps) for lr in (config.lr_rot, config.lr_trans)])
            opt.step()
        log.debug("refined %d poses over %d steps: loss %.4f -> %.4f", b, steps, initial.mean(), best_loss.mean())
    finally:
        if model is not None and hasattr(model, "train") and was_training:
            model.train()
    return RefineResult(world_from_cam_apr=best_pose, loss=best_loss, initial_loss=initial)
