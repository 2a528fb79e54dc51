"""The DFNet training state and one optimisation step (eq. 5); driven by :func:`dfnet.training.dfnet.train_dfnet`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from dfnet.errors import TrainingDiverged
from dfnet.geometry import error_medians, pose12_from_matrix, pose_errors
from dfnet.models.dfnet import DFNet
from dfnet.training.augment import exposure_jitter, jitter_draws
from dfnet.training.dfnet_config import DfnetConfig
from dfnet.training.distributed import DistContext, all_gather_cat, all_reduce_sum, average_gradients
from dfnet.training.losses import feature_loss, pose_loss


@dataclass
class TrainData:
    """Tensors on the training device. Shape: images (n, 3, H, W); poses (n, 3, 4) APR frame;
    intrinsics (n, 4) for (H, W); hist (n, K)."""

    images: Tensor
    poses: Tensor
    intrinsics: Tensor
    hist: Tensor
    pairs: Tensor | None = None
    """NeRF-H renders at the GT poses (n, 3, H, W), when render pairs are used."""
    rvs_images: Tensor | None = None
    rvs_poses: Tensor | None = None
    """Current RVS views (n, 3, H, W) and their perturbed poses (n, 3, 4)."""


@dataclass
class LoopState:
    """Everything besides model/optimiser/scheduler that an exact resume needs."""

    epoch: int = 0
    batch: int = 0
    """Next batch index within ``epoch`` (0: the epoch has not started)."""
    perm: Tensor | None = None
    best_val: float = math.inf
    best_epoch: int = -1
    since_best: int = 0
    rvs_epoch: int = -1
    """Epoch of the last RVS refresh (-1: never)."""
    steps: int = 0
    elapsed_s: float = 0.0
    render_s: float = 0.0
    history: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "epoch": self.epoch,
            "batch": self.batch,
            "perm": self.perm,
            "best_val": self.best_val,
            "best_epoch": self.best_epoch,
            "since_best": self.since_best,
            "rvs_epoch": self.rvs_epoch,
            "steps": self.steps,
            "elapsed_s": self.elapsed_s,
            "render_s": self.render_s,
            "history": self.history,
        }

    @staticmethod
    def from_dict(d: dict) -> LoopState:
        return LoopState(**d)


def _jitter(images: Tensor, cfg: DfnetConfig, step: int, group: int, n: int, shard: slice) -> Tensor:
    """This rank's ``shard`` of the exposure jitter of a global batch of ``n``, for image ``group`` (0 real,
    1 RVS) of ``step``; the images unchanged when the jitter is off."""
    if cfg.exposure_jitter <= 0:
        return images
    gain, power = jitter_draws(n, cfg.exposure_jitter, cfg.seed, 2 * step + group)
    return exposure_jitter(images, gain[shard], power[shard])


def train_step(
    model: DFNet,
    opt: torch.optim.Optimizer,
    data: TrainData,
    idx: Tensor,
    cfg: DfnetConfig,
    ctx: DistContext | None = None,
    step: int = 0,
) -> dict[str, float]:
    """One Adam step of eq. 5 on the frames ``idx``: pose loss of real (+ rendered) images, the feature
    loss between real and rendered features, and the RVS pose loss. Returns the loss terms. ``step`` (the
    run's step count) seeds the exposure jitter.

    Distributed (``ctx``): ``idx`` is the global batch (the same on every rank); each rank computes its
    contiguous shard, the triplet loss runs on the real and rendered features gathered from every rank
    (so the mined batch is the single-process one), gradients and the returned terms are rank means.
    """
    ctx = ctx or DistContext()
    n, shard = len(idx), ctx.shard(len(idx))
    idx = idx[shard]
    model.train()
    real = _jitter(data.images[idx], cfg, step, 0, n, shard)
    gt = pose12_from_matrix(data.poses[idx])
    terms: dict[str, Tensor] = {}
    if cfg.render_pairs:
        x = torch.cat([real, data.pairs[idx]])
        if cfg.triplet != "none":
            out = model(x, cfg.levels)
            b = len(idx)
            fl = feature_loss(
                [all_gather_cat(f[:b], ctx) for f in out.features],
                [all_gather_cat(f[b:], ctx) for f in out.features],
                cfg.triplet,
                distance=cfg.triplet_distance,
                margin=cfg.triplet_margin,
            )
            terms["feature"] = fl.loss
            pred = out.pose
        else:
            pred = model.predict_pose(x)
        # mean over [real; rendered] = half the sum of the two pose losses (eq. 5)
        terms["pose"] = pose_loss(pred, torch.cat([gt, gt]), cfg.pose_loss)
    else:
        terms["pose"] = pose_loss(model.predict_pose(real), gt, cfg.pose_loss)
    if cfg.rvs:
        terms["rvs"] = pose_loss(
            model.predict_pose(_jitter(data.rvs_images[idx], cfg, step, 1, n, shard)),
            pose12_from_matrix(data.rvs_poses[idx]),
            cfg.pose_loss,
        )
    total = terms["pose"] + cfg.triplet_weight * terms.get("feature", 0.0) + cfg.rvs_weight * terms.get("rvs", 0.0)
    names = ["total", *terms]
    values = all_reduce_sum(torch.stack([total.detach(), *(v.detach() for v in terms.values())]), ctx)
    logged = {k: float(v) / ctx.world_size for k, v in zip(names, values, strict=True)}
    if not all(math.isfinite(v) for v in logged.values()):
        raise TrainingDiverged(f"DFNet loss became non-finite ({ {k: v for k, v in logged.items() if k != 'total'} })")
    opt.zero_grad(set_to_none=True)
    total.backward()
    average_gradients(model.parameters(), ctx)
    opt.step()
    return logged


@torch.no_grad()
def validate(model: DFNet, images: Tensor, poses: Tensor, batch: int = 32) -> dict[str, float]:
    """Pose MSE (the selection criterion, no SVD, as the official code) and median errors on held-out frames."""
    model.eval()
    preds = torch.cat([model.predict_pose(images[i : i + batch]) for i in range(0, len(images), batch)])
    gt = pose12_from_matrix(poses)
    median_t, median_r = error_medians(*pose_errors(preds, gt))
    return {"val_loss": float(pose_loss(preds, gt)), "val_median_t": median_t, "val_median_r": median_r}
