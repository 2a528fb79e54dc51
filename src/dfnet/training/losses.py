"""DFNet's training losses (paper eq. 3-5), as pure tensor functions.

Feature maps come as a sequence of L levels, each (B, C, H, W) (all upsampled to the input size), and
are stacked to (L, B, C, H, W). Item ``b`` of the real and the rendered batch share a pose; the batch
holds distinct training frames, so rolling it by one along B gives, for every item, a frame at another
pose (the official code's negatives).

Triplet distances (selectable, compared in ``bench/ablation.py``):

- ``"official"``: what the official code computes: PyTorch's ``TripletMarginLoss(margin, p=2)`` applied
  to the 5-D tensors, whose p-norm runs over the **last axis only** (image width W); one hinge per
  (level, item, channel, row), averaged.
- ``"paper"``: our reading of the paper: the feature map ``M`` (H x W locations, each a C-vector ``m_i``
  as in the direct matching loss of eq. 1) is one descriptor; ``d(M, M~)`` is the mean over locations of
  the Euclidean distance between the C-vectors, ``mean_i ||m_i - m~_i||_2``; one hinge per (level, item),
  averaged.

In-triplet mining (eq. 4-5, as the official code): the four negative pairs are scored without gradient by
the mean squared difference over the whole stacked tensor and the closest one picks the triplet, once per
batch, before the loss.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

PoseLossKind = Literal["mse", "l1"]
TripletMode = Literal["mining", "plain", "mse", "none"]
TripletDistance = Literal["paper", "official"]


def pose_loss(pred: Tensor, target: Tensor, kind: PoseLossKind = "mse", per_image: bool = False) -> Tensor:
    """Loss on the raw 12-D pose: MSE (mean over every entry, as the official code) or L1 (mean |.|);
    ``per_image``: the mean over each image's 12 entries instead (their mean is the batch's loss).

    Shape: (B, 12), (B, 12) -> scalar, or (B,) when ``per_image``.
    """
    if pred.shape != target.shape:
        raise ValueError(f"pose shapes differ: {tuple(pred.shape)} vs {tuple(target.shape)}")
    fn = {"mse": F.mse_loss, "l1": F.l1_loss}.get(kind)
    if fn is None:
        raise ValueError(f"unknown pose loss {kind!r}")
    return fn(pred, target, reduction="none").mean(dim=1) if per_image else fn(pred, target)


def stack_levels(features: Sequence[Tensor] | Tensor) -> Tensor:
    """Levels -> one tensor. Shape: L x (B, C, H, W) (or (L, B, C, H, W)) -> (L, B, C, H, W)."""
    if isinstance(features, Tensor):
        if features.dim() != 5:
            raise ValueError(f"expected (L, B, C, H, W), got {tuple(features.shape)}")
        return features
    return torch.stack(tuple(features), dim=0)


def roll_batch(x: Tensor) -> Tensor:
    """Item b -> item b-1 (cyclic) along the batch axis 1. Shape: (L, B, ...) -> same."""
    return torch.roll(x, shifts=1, dims=1)


def map_distance(x: Tensor, y: Tensor, eps: float = 1e-8) -> Tensor:
    """The ``paper`` distance: mean over locations of the per-location L2 distance over channels.

    Shape: (L, B, C, H, W) x2 -> (L, B).
    """
    return torch.sqrt(((x - y) ** 2).sum(dim=2) + eps).mean(dim=(-2, -1))


def triplet_margin(
    anchor: Tensor, positive: Tensor, negative: Tensor, *, distance: TripletDistance = "paper", margin: float = 1.0
) -> Tensor:
    """``mean max(0, d(a, p) - d(a, n) + margin)``. Shape: (L, B, C, H, W) x3 -> scalar."""
    if distance == "official":
        return F.triplet_margin_loss(anchor, positive, negative, margin=margin, p=2.0, eps=1e-6)
    if distance == "paper":
        return F.relu(map_distance(anchor, positive) - map_distance(anchor, negative) + margin).mean()
    raise ValueError(f"unknown triplet distance {distance!r}")


class Triplet(NamedTuple):
    """A chosen triplet (each (L, B, C, H, W)) and which of the four candidates it is (0-3)."""

    anchor: Tensor
    positive: Tensor
    negative: Tensor
    choice: int


def mine_triplet(real: Tensor, syn: Tensor) -> Triplet:
    """In-triplet mining (eq. 4-5): the hardest of the four negative pairs, chosen once per batch.

    With A = rendered, P = real, N = roll(real), A' = roll(rendered), the candidates and the no-grad MSE
    that scores them are: 0: (A, P, N) by MSE(A, N); 1: (P, A, A') by MSE(P, A'); 2: (A, P, A') by
    MSE(A, A'); 3: (P, A, N) by MSE(P, N). The smallest score wins (ties: the lowest index).
    Shape: (L, B, C, H, W) x2 -> Triplet.
    """
    a, p = syn, real
    n, a_neg = roll_batch(real), roll_batch(syn)
    with torch.no_grad():
        scores = torch.stack([F.mse_loss(a, n), F.mse_loss(p, a_neg), F.mse_loss(a, a_neg), F.mse_loss(p, n)])
        choice = int(torch.argmin(scores).item())
    triplets = [(a, p, n), (p, a, a_neg), (a, p, a_neg), (p, a, n)]
    return Triplet(*triplets[choice], choice=choice)


def plain_triplet(real: Tensor, syn: Tensor) -> Triplet:
    """The original triplet of eq. 3: anchor real at P, positive rendered at P, negative rendered at another pose.

    Shape: (L, B, C, H, W) x2 -> Triplet (choice = -1).
    """
    return Triplet(real, syn, roll_batch(syn), choice=-1)


class FeatureLoss(NamedTuple):
    loss: Tensor
    """Scalar loss."""
    choice: int
    """Mined candidate (0-3), -1 for the plain triplet, -2 for MSE / none."""


def feature_loss(
    real: Sequence[Tensor] | Tensor,
    syn: Sequence[Tensor] | Tensor,
    mode: TripletMode = "mining",
    *,
    distance: TripletDistance = "paper",
    margin: float = 1.0,
) -> FeatureLoss:
    """The feature term of eq. 5 between real and rendered feature maps of the same poses.

    ``mining``: eq. 4-5; ``plain``: eq. 3; ``mse``: the collapse-prone ablation of fig. 6a (MSE between real
    and rendered features, no negatives); ``none``: zero. Shape: L x (B, C, H, W) x2 -> FeatureLoss.
    """
    real_t, syn_t = stack_levels(real), stack_levels(syn)
    if real_t.shape != syn_t.shape:
        raise ValueError(f"real and rendered features differ in shape: {tuple(real_t.shape)} vs {tuple(syn_t.shape)}")
    if mode == "none":
        return FeatureLoss(real_t.new_zeros(()), -2)
    if mode == "mse":
        return FeatureLoss(F.mse_loss(real_t, syn_t), -2)
    if real_t.shape[1] < 2:
        raise ValueError("a triplet needs at least 2 frames per batch (negatives come from another frame)")
    if mode == "mining":
        t = mine_triplet(real_t, syn_t)
    elif mode == "plain":
        t = plain_triplet(real_t, syn_t)
    else:
        raise ValueError(f"unknown triplet mode {mode!r}")
    return FeatureLoss(triplet_margin(t.anchor, t.positive, t.negative, distance=distance, margin=margin), t.choice)


def feature_spread(features: Sequence[Tensor] | Tensor) -> float:
    """Mean per-channel standard deviation of feature maps over items and locations (collapse gives ~0).

    Shape: L x (B, C, H, W) -> float (averaged over levels and channels).
    """
    f = stack_levels(features).detach()
    return float(f.transpose(1, 2).flatten(2).std(dim=-1).mean())
