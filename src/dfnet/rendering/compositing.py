"""Volume compositing: NeRF alpha compositing and NeRF-W's static + transient compositing.

Follows the official NeRF-H (``raw2outputs_NeRFW``, after nerf_pl): densities are turned into
opacities with the sample spacing ``delta`` (not multiplied by the direction norm), transmittance
comes from the combined density (as ``exp`` of a cumulative sum: the official cumulative product of
``1 - alpha`` without its 1e-10 guard), static and transient colours are composited separately and summed,
and the uncertainty ``beta`` is composited with the transient weights, ``beta_min`` added after.
Shapes: N rays, S samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


def deltas_from_depths(z: Tensor, last_delta: float = 100.0) -> Tensor:
    """Sample spacings ``z[i+1] - z[i]``, the last one ``last_delta`` (official: 100). Shape: (N, S) -> (N, S)."""
    last = torch.full_like(z[:, :1], last_delta)
    return torch.cat([z[:, 1:] - z[:, :-1], last], dim=-1)


def alpha_from_density(sigma: Tensor, deltas: Tensor) -> Tensor:
    """Opacity of each sample, ``1 - exp(-delta * sigma)``. Shape: (N, S) -> (N, S)."""
    return 1.0 - torch.exp(-deltas * sigma)


def transmittance(alpha: Tensor) -> Tensor:
    """Light reaching each sample, ``prod_{j<i} (1 - alpha_j + 1e-10)`` (exclusive). Shape: (N, S) -> (N, S)."""
    shifted = torch.cat([torch.ones_like(alpha[:, :1]), 1.0 - alpha[:, :-1] + 1e-10], dim=-1)
    return torch.cumprod(shifted, dim=-1)


def transmittance_from_density(sigma: Tensor, deltas: Tensor) -> Tensor:
    """``exp(-sum_{j<i} sigma_j delta_j)``: equal to :func:`transmittance` of ``alpha_from_density`` (without
    its 1e-10 guard) but a cumulative sum, much cheaper to differentiate than a cumulative product.
    Shape: (N, S) -> (N, S)."""
    tau = sigma * deltas
    return torch.exp(-(torch.cumsum(tau, dim=-1) - tau))


@dataclass(frozen=True)
class Composite:
    """Per-ray outputs of compositing one set of samples.

    Shape: rgb (N, 3); depth, opacity (N,); weights (N, S); beta (N,) or None; rgb_static (N, 3).
    """

    rgb: Tensor
    """Composited colour (static + transient when there is a transient part)."""
    depth: Tensor
    """Expected depth ``sum_i w_i z_i`` (not normalised by the opacity)."""
    opacity: Tensor
    """``sum_i w_i``: accumulated opacity in [0, 1]."""
    weights: Tensor
    """Per-sample weights of the combined density (used for importance sampling and regularisers)."""
    rgb_static: Tensor
    """Colour of the static part alone (its own transmittance), as nerf_pl's static-only render."""
    beta: Tensor | None = None
    """NeRF-W uncertainty per ray (``beta_min`` included), None without a transient part."""


def composite(sigma: Tensor, rgb: Tensor, z: Tensor, deltas: Tensor) -> Composite:
    """Plain NeRF compositing of one density and colour per sample.

    Shape: sigma (N, S), rgb (N, S, 3), z (N, S), deltas (N, S) -> :class:`Composite`.
    """
    alpha = alpha_from_density(sigma, deltas)
    weights = alpha * transmittance_from_density(sigma, deltas)
    out_rgb = (weights[..., None] * rgb).sum(-2)
    return Composite(
        rgb=out_rgb, depth=(weights * z).sum(-1), opacity=weights.sum(-1), weights=weights, rgb_static=out_rgb
    )


def composite_nerfw(
    sigma_s: Tensor,
    rgb_s: Tensor,
    sigma_t: Tensor,
    rgb_t: Tensor,
    beta: Tensor,
    z: Tensor,
    deltas: Tensor,
    *,
    beta_min: float = 0.1,
) -> Composite:
    """NeRF-W compositing of a static and a transient field sampled at the same depths.

    ``alpha = 1 - exp(-delta (sigma_s + sigma_t))`` drives the transmittance ``T``; the colour is
    ``sum T alpha_s c_s + sum T alpha_t c_t``; ``beta = sum T alpha_t beta_i + beta_min``.
    Shape: sigma_s, sigma_t, beta, z, deltas (N, S); rgb_s, rgb_t (N, S, 3) -> :class:`Composite`.
    """
    alpha_s = alpha_from_density(sigma_s, deltas)
    alpha_t = alpha_from_density(sigma_t, deltas)
    alpha = alpha_from_density(sigma_s + sigma_t, deltas)
    trans = transmittance_from_density(sigma_s + sigma_t, deltas)
    w_s, w_t = alpha_s * trans, alpha_t * trans
    weights = alpha * trans
    rgb = (w_s[..., None] * rgb_s).sum(-2) + (w_t[..., None] * rgb_t).sum(-2)
    w_static_only = alpha_s * transmittance_from_density(sigma_s, deltas)
    rgb_static = (w_static_only[..., None] * rgb_s).sum(-2)
    beta_ray = (w_t * beta).sum(-1) + beta_min
    return Composite(
        rgb=rgb,
        depth=(weights * z).sum(-1),
        opacity=weights.sum(-1),
        weights=weights,
        rgb_static=rgb_static,
        beta=beta_ray,
    )
