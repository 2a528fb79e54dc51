"""Regularisers of interval rendering (mip-NeRF 360): the proposal (interlevel) loss and the distortion loss.

Shapes: N rays, S fine bins, Sc proposal bins; edges (N, S + 1) sorted, weights (N, S).
"""

from __future__ import annotations

import torch
from torch import Tensor


def outer_measure(edges: Tensor, coarse_edges: Tensor, coarse_weights: Tensor) -> Tensor:
    """Total coarse weight of the coarse bins that overlap each fine bin (the upper bound of mip-NeRF 360).

    Shape: edges (N, S + 1), coarse_edges (N, Sc + 1), coarse_weights (N, Sc) -> (N, S).
    """
    cum = torch.cat([torch.zeros_like(coarse_weights[:, :1]), torch.cumsum(coarse_weights, -1)], dim=-1)
    sc = coarse_weights.shape[-1]
    ce = coarse_edges.contiguous()
    lo = (torch.searchsorted(ce, edges[:, :-1].contiguous(), right=True) - 1).clamp(0, sc)
    hi = torch.searchsorted(ce, edges[:, 1:].contiguous(), right=False).clamp(0, sc)
    return cum.gather(-1, hi) - cum.gather(-1, lo)


def interlevel_loss(
    edges: Tensor, weights: Tensor, coarse_edges: Tensor, coarse_weights: Tensor, eps: float = 1e-7
) -> Tensor:
    """Proposal loss: the proposal weights must bound the (detached) fine weights from above.

    ``mean over rays of sum_i max(0, w_i - bound_i)^2 / (w_i + eps)``. Only the proposal gets gradients.
    Shape: see :func:`outer_measure` -> scalar.
    """
    w = weights.detach()
    bound = outer_measure(edges.detach(), coarse_edges.detach(), coarse_weights)
    return ((w - bound).clamp(min=0).square() / (w + eps)).sum(-1).mean()


def distortion_loss(edges: Tensor, weights: Tensor) -> Tensor:
    """mip-NeRF 360 distortion loss, ``sum_ij w_i w_j |m_i - m_j| + 1/3 sum_i w_i^2 (t_{i+1} - t_i)``.

    Computed in O(S) with prefix sums (the midpoints ``m`` are sorted). Distances are in the ray's
    units. Shape: edges (N, S + 1), weights (N, S) -> scalar (mean over rays).
    """
    mids = 0.5 * (edges[:, 1:] + edges[:, :-1])
    widths = edges[:, 1:] - edges[:, :-1]
    wm = weights * mids
    w_before = torch.cumsum(weights, -1) - weights
    wm_before = torch.cumsum(wm, -1) - wm
    cross = 2 * (weights * (mids * w_before - wm_before)).sum(-1)
    self_term = (weights.square() * widths).sum(-1) / 3
    return (cross + self_term).mean()
