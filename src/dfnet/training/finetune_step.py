"""The DFNet_dm objective and one optimisation step of F (paper 3.1), driven by :mod:`dfnet.training.finetune`."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from dfnet.data.frames import Frames
from dfnet.geometry import matrix_from_pose12, pose12_from_matrix
from dfnet.localization.matching import MatchingConfig, matching_loss, render_for_matching
from dfnet.localization.refine import orthonormal_pose
from dfnet.training.distributed import DistContext, all_reduce_sum
from dfnet.training.losses import pose_loss


def freeze_batchnorm(model: nn.Module) -> list[nn.Module]:
    """Freeze every BatchNorm of ``model``: affine weights stop training, modules go to eval mode.

    Call again after any ``model.train()`` (it resets the modules' mode). Returns the BN modules.
    """
    bns = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    for m in bns:
        m.eval()
        for p in m.parameters(recurse=False):
            p.requires_grad_(False)
    return bns


def freeze(obj) -> None:
    """No gradients and eval mode for a module, or for every module attribute of a wrapper object."""
    modules = [obj] if isinstance(obj, nn.Module) else [v for v in vars(obj).values() if isinstance(v, nn.Module)]
    for m in modules:
        m.eval()
        m.requires_grad_(False)


def predicted_pose(model, images: Tensor) -> Tensor:
    """F's pose with the rotation projected onto SO(3). (B, 3, H, W) -> (B, 3, 4), APR frame."""
    pred = model.predict_pose(images) if hasattr(model, "predict_pose") else model(images, ()).pose
    return orthonormal_pose(matrix_from_pose12(pred))


@dataclass(frozen=True)
class LabelledBatch:
    """Labelled frames drawn for one step (``label_weight``): frame ``idx[i]`` of ``frames`` goes with the
    i-th unlabeled image of the batch."""

    frames: Frames
    idx: Tensor
    weight: float

    def part(self, i: int, n: int) -> LabelledBatch:
        """The draws that go with the ``i``-th of ``n`` parts of the unlabeled batch (``torch.tensor_split``)."""
        return dataclasses.replace(self, idx=torch.tensor_split(self.idx, n)[i])


def batch_loss(
    model, extractor, renderer, frames: Frames, idx: Tensor, mc: MatchingConfig, labelled: LabelledBatch | None = None
) -> Tensor:
    """Per-image matching loss of F's predictions on frames ``idx``, plus ``labelled.weight`` times the pose
    loss of the labelled frame drawn for each. -> (b,)."""
    images = frames.images[idx]
    pose = predicted_pose(model, images)
    rendered = render_for_matching(
        renderer.render, pose, frames.intrinsics[idx], frames.hw, frames.histograms[idx], mc.render_scale, mc.clamp
    )
    loss = matching_loss(extractor, images, rendered, mc)
    if labelled is not None:
        pred = model.predict_pose(labelled.frames.images[labelled.idx])
        target = pose12_from_matrix(labelled.frames.world_from_cam_apr[labelled.idx])
        loss = loss + labelled.weight * pose_loss(pred, target, "mse", per_image=True)
    return loss


def _distributed_loss_and_grads(
    loss_of: Callable[[Tensor, LabelledBatch | None], Tensor],
    idx: Tensor,
    labelled: LabelledBatch | None,
    params: list[Tensor],
    ctx: DistContext,
) -> tuple[Tensor, list[Tensor | None]]:
    """The global batch's mean loss and its gradients, this rank computing ``loss_of`` (per-image losses) on
    its (possibly uneven or empty) part of ``idx`` and of the labelled draws: per-rank sums over the global
    count, summed over ranks."""
    part = torch.tensor_split(idx, ctx.world_size)[ctx.rank]
    mine = None if labelled is None else labelled.part(ctx.rank, ctx.world_size)
    raw: list[Tensor | None] = [None] * len(params)
    loss = torch.zeros((), device=idx.device)
    if len(part):
        loss = loss_of(part, mine).sum() / len(idx)
        raw = list(torch.autograd.grad(loss, params, allow_unused=True))
    used = torch.tensor([float(g is not None) for g in raw], device=idx.device)
    grads = [torch.zeros_like(p) if g is None else g for p, g in zip(params, raw, strict=True)]
    flat = all_reduce_sum(torch.cat([loss.detach().reshape(1), used, *(g.reshape(-1) for g in grads)]), ctx)
    out, offset = [], 1 + len(params)
    for i, p in enumerate(params):  # a parameter no rank used keeps None (Adam skips it, as in one process)
        out.append(flat[offset : offset + p.numel()].view_as(p) if flat[1 + i] > 0 else None)
        offset += p.numel()
    return flat[0], out


def finetune_step(
    model,
    extractor,
    renderer,
    frames: Frames,
    idx: Tensor,
    mc: MatchingConfig,
    opt: torch.optim.Optimizer,
    params: list[Tensor],
    ctx: DistContext | None = None,
    labelled: LabelledBatch | None = None,
) -> float | None:
    """One Adam step of F on the mean matching loss of frames ``idx`` (plus the pose loss of ``labelled``);
    None (no step) when non-finite.

    Gradients are taken for ``params`` only, so neither the renderer nor the extractor accumulates any.
    Distributed (``ctx``): ``idx`` is the global batch; each rank renders its part and the gradient sums
    are reduced, so every rank takes the same step (or skips it).
    """

    def loss_of(i: Tensor, lab: LabelledBatch | None) -> Tensor:
        return batch_loss(model, extractor, renderer, frames, i, mc, lab)

    if ctx is not None and ctx.enabled:
        loss, grads = _distributed_loss_and_grads(loss_of, idx, labelled, params, ctx)
    else:
        loss = loss_of(idx, labelled).mean()
        grads = torch.autograd.grad(loss, params, allow_unused=True)
    if not torch.isfinite(loss) or any(g is not None and not torch.isfinite(g).all() for g in grads):
        return None
    for p, g in zip(params, grads, strict=True):
        p.grad = g
    opt.step()
    return float(loss.detach())


@torch.no_grad()
def holdout_loss(model, extractor, renderer, frames: Frames, mc: MatchingConfig, batch: int = 4) -> float:
    """Mean matching loss of F's predictions over ``frames`` (the selection criterion; no labels)."""
    losses = []
    for start in range(0, len(frames), batch):
        idx = torch.arange(start, min(start + batch, len(frames)), device=frames.images.device)
        losses.append(batch_loss(model, extractor, renderer, frames, idx, mc))
    return float(torch.cat(losses).mean())
