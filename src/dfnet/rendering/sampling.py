"""Depth sampling along rays: stratified samples, bins, and inverse-CDF importance sampling.

Depths ``z`` are ray parameters (with the project's un-normalised directions, depth along the optical
axis). Randomness comes only from the ``generator`` argument. Shapes: N rays, S samples, M bins.
"""

from __future__ import annotations

import torch
from torch import Tensor


def _uniform(shape, like: Tensor, generator: torch.Generator | None) -> Tensor:
    return torch.rand(shape, generator=generator, device=like.device, dtype=like.dtype)


def stratified_depths(
    near: Tensor, far: Tensor, n_samples: int, *, perturb: bool, generator: torch.Generator | None = None
) -> Tensor:
    """The official NeRF coarse samples: ``n_samples`` depths linear in [near, far] (endpoints included).

    With ``perturb`` each depth is drawn uniformly between the midpoints around it (stratified
    jitter), as the official ``perturb=1``; without it the depths are the deterministic grid.
    Shape: near, far (N,) -> (N, S), sorted.
    """
    t = torch.linspace(0.0, 1.0, n_samples, device=near.device, dtype=near.dtype)
    z = near[:, None] * (1.0 - t) + far[:, None] * t
    if perturb:
        mids = 0.5 * (z[:, 1:] + z[:, :-1])
        upper = torch.cat([mids, z[:, -1:]], dim=-1)
        lower = torch.cat([z[:, :1], mids], dim=-1)
        z = lower + (upper - lower) * _uniform(z.shape, z, generator)
    return z


def uniform_bins(
    near: Tensor, far: Tensor, n_bins: int, *, perturb: bool, generator: torch.Generator | None = None
) -> Tensor:
    """Bin edges for interval rendering: ``n_bins`` equal intervals of [near, far].

    With ``perturb`` the interior edges are shifted by one shared random fraction of a bin per ray,
    so over many draws every depth is covered while the edges stay sorted and inside [near, far].
    Shape: near, far (N,) -> (N, M + 1).
    """
    t = torch.linspace(0.0, 1.0, n_bins + 1, device=near.device, dtype=near.dtype)
    if perturb:
        shift = (_uniform((near.shape[0], 1), near, generator) - 0.5) / n_bins
        inner = (t[1:-1] + shift).clamp(0.0, 1.0)
        t = torch.cat([t[:1].expand(near.shape[0], 1), inner, t[-1:].expand(near.shape[0], 1)], dim=-1)
    else:
        t = t.expand(near.shape[0], -1)
    return near[:, None] * (1.0 - t) + far[:, None] * t


def sample_pdf(
    bins: Tensor,
    weights: Tensor,
    n_samples: int,
    *,
    det: bool,
    generator: torch.Generator | None = None,
    eps: float = 1e-5,
    stratified: bool = False,
) -> Tensor:
    """Inverse-CDF sampling of the piecewise-constant density ``weights`` over ``bins``.

    As the official ``sample_pdf``: ``eps`` is added to every weight (so empty rays sample
    uniformly), ``det`` places the samples at the CDF quantiles ``linspace(0, 1, n)`` (test time),
    otherwise they are uniform random draws (one per equal CDF stratum with ``stratified``, which
    lowers the variance; the official code draws them unstratified). The result is detached (no gradient flows into the
    sampling) and sorted.
    Shape: bins (N, M + 1), weights (N, M) -> (N, n_samples).
    """
    bins = bins.detach()
    w = weights.detach() + eps
    pdf = w / w.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[:, :1]), torch.cumsum(pdf, -1)], dim=-1)
    cdf = cdf.clamp(max=1.0)
    if det:
        u = torch.linspace(0.0, 1.0, n_samples, device=bins.device, dtype=bins.dtype).expand(bins.shape[0], -1)
    elif stratified:
        base = torch.arange(n_samples, device=bins.device, dtype=bins.dtype)
        u = (base + _uniform((bins.shape[0], n_samples), bins, generator)) / n_samples
    else:
        u = _uniform((bins.shape[0], n_samples), bins, generator)
    u = u.contiguous()
    idx = torch.searchsorted(cdf.contiguous(), u, right=True)
    below = (idx - 1).clamp(min=0)
    above = idx.clamp(max=cdf.shape[-1] - 1)
    cdf_lo, cdf_hi = cdf.gather(-1, below), cdf.gather(-1, above)
    bin_lo, bin_hi = bins.gather(-1, below), bins.gather(-1, above)
    denom = cdf_hi - cdf_lo
    denom = torch.where(denom < eps, torch.ones_like(denom), denom)
    frac = (u - cdf_lo) / denom
    samples = bin_lo + frac * (bin_hi - bin_lo)
    return samples.sort(dim=-1).values


def midpoints(edges: Tensor) -> Tensor:
    """Centres of the intervals between consecutive edges. Shape: (N, M + 1) -> (N, M)."""
    return 0.5 * (edges[:, 1:] + edges[:, :-1])
