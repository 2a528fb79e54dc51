"""What the two NeRF-H fields share: appearance codes, ``render_rays`` wiring and the NeRF-W loss.

Shapes: N rays, S samples.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import torch
from torch import Tensor, nn

from dfnet.models.nerfh.appearance import Appearance
from dfnet.rendering import FieldFn, RenderOutput, render_rays


def nerfw_loss(
    out: RenderOutput, target: Tensor, *, coarse_weight: float = 0.5, lambda_u: float = 0.01
) -> tuple[Tensor, dict[str, Tensor]]:
    """The official NeRF-H loss (``NerfWLoss``): the sum of

    - ``coarse_weight * mean((rgb_coarse - gt)^2)`` when there is a coarse colour,
    - ``mean((rgb - gt)^2 / (2 beta^2))`` with the ray's beta over its 3 channels,
    - ``3 + mean(log beta)``,
    - ``lambda_u * mean(sigma_t)`` over all rays and samples;

    without a transient part it is the plain MSE. Returns (loss, terms); ``terms["mse"]`` is the fine MSE
    (for PSNR). Shape: target (N, 3).
    """
    terms: dict[str, Tensor] = {"mse": (out.rgb - target).square().mean()}
    if out.coarse_rgb is not None:
        terms["coarse"] = coarse_weight * (out.coarse_rgb - target).square().mean()
    if out.beta is not None:
        beta = out.beta[:, None]
        terms["fine"] = ((out.rgb - target).square() / (2 * beta.square())).mean()
        terms["beta"] = 3 + torch.log(out.beta).mean()
        terms["sigma_t"] = lambda_u * out.sigma_t.mean()
    else:
        terms["fine"] = terms["mse"]
    loss = sum(v for k, v in terms.items() if k != "mse")
    return loss, terms


class RadianceField(nn.Module):
    """Base of the NeRF-H fields: subclasses define :meth:`field_fns` and their sampling settings."""

    hierarchy: Literal["nerf", "proposal"] = "nerf"
    n_samples: int = 64
    n_importance: int = 64
    last_delta: float = 100.0
    beta_min: float = 0.1

    def __init__(self, appearance: Appearance):
        super().__init__()
        self.appearance = appearance

    def field_fns(self, coarse_rgb: bool) -> tuple[FieldFn, FieldFn | None]:
        """(fine, coarse) callables for :func:`render_rays`; ``cond`` is ``[static code, transient code]``."""
        raise NotImplementedError

    def split_cond(self, cond: Tensor | None) -> tuple[Tensor | None, Tensor | None]:
        """Split the per-ray conditioning back into the static and transient codes."""
        if cond is None:
            return None, None
        ca = self.appearance.static_dim
        return cond[:, :ca], cond[:, ca:]

    def render(
        self,
        origins: Tensor,
        dirs: Tensor,
        hist: Tensor,
        frame: Tensor | None = None,
        *,
        near: float,
        far: float,
        perturb: bool = False,
        generator: torch.Generator | None = None,
        chunk: int | None = None,
    ) -> RenderOutput:
        """Render rays with the appearance of ``hist`` (or of training frame ``frame``).

        ``perturb`` (training) jitters the samples and computes the coarse colour the loss needs; without it
        the render is deterministic and the coarse pass is density-only (the official speed trick).
        Shape: origins, dirs (N, 3); hist (N, K); frame (N,) or None.
        """
        codes = self.appearance(hist, frame)
        cond = torch.cat([codes.static, codes.transient], dim=-1)
        fine_fn, coarse_fn = self.field_fns(coarse_rgb=perturb)
        out = render_rays(
            origins,
            dirs,
            near,
            far,
            fine_fn,
            cond=cond,
            coarse_fn=coarse_fn,
            n_samples=self.n_samples,
            n_importance=self.n_importance,
            hierarchy=self.hierarchy,
            perturb=perturb,
            generator=generator,
            chunk=chunk,
            last_delta=self.last_delta,
            beta_min=self.beta_min,
        )
        if codes.exposure is None:
            return out
        tf = self.appearance.transform
        return replace(
            out,
            rgb=tf(out.rgb, codes),
            rgb_static=tf(out.rgb_static, codes),
            coarse_rgb=None if out.coarse_rgb is None else tf(out.coarse_rgb, codes),
        )

    def loss(self, out: RenderOutput, target: Tensor, step: int = 0) -> tuple[Tensor, dict[str, Tensor]]:
        """Training loss of a rendered batch (:func:`nerfw_loss`; subclasses add regularisers)."""
        return nerfw_loss(out, target)
