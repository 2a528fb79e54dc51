"""Direct matching losses (paper section 3.1, eq. 1 and L_dm) and the render-then-compare step they share.

Two cosine forms, both ``1 - mean cosine`` with ``eps = 1e-6`` in the denominator:

- ``per_pixel`` (the paper's formula): at each feature location ``i`` the cosine between the two
  C-dimensional feature vectors ``m_i`` and ``m~_i``, averaged over locations.
- ``per_channel`` (the official code's default, ``per_channel=False`` there, the flag being inverted):
  for each channel the cosine between the two whole spatial maps (flattened to H*W), averaged over channels.

Both are averaged over the chosen feature levels. ``photometric`` is the Direct-PN+U baseline: an RGB
error between the real image and the render; feature matching can add it with a weight
(``photometric_weight``, the official code's ``combine_loss_w``). Every loss returns one value per image,
shape (B,), so the per-image refiner can track each query.

Shapes: B batch, C channels, H W image/feature size, K histogram bins, L levels.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from dfnet.data.images import scale_intrinsics
from dfnet.errors import ConfigError

EPS = 1e-6
"""Denominator guard of the cosine (the official ``feature_loss``)."""

CosineForm = Literal["per_channel", "per_pixel"]
MatchingKind = Literal["feature", "photometric"]


def _cosine(a: Tensor, b: Tensor, dim: int, eps: float) -> Tensor:
    dot = (a * b).sum(dim)
    return dot / (a.norm(dim=dim) * b.norm(dim=dim)).clamp_min(eps)


def cosine_loss_per_pixel(real: Tensor, rendered: Tensor, eps: float = EPS) -> Tensor:
    """``1 - mean_i cos(m_i, m~_i)``, the cosine over channels at each location. (B, C, H, W) x2 -> (B,)."""
    return 1.0 - _cosine(real, rendered, dim=1, eps=eps).flatten(1).mean(1)


def cosine_loss_per_channel(real: Tensor, rendered: Tensor, eps: float = EPS) -> Tensor:
    """``1 - mean_c cos(M_c, M~_c)``, the cosine of each channel's flattened map. (B, C, H, W) x2 -> (B,)."""
    return 1.0 - _cosine(real.flatten(2), rendered.flatten(2), dim=2, eps=eps).mean(1)


def feature_loss(
    real: Sequence[Tensor], rendered: Sequence[Tensor], form: CosineForm = "per_channel", eps: float = EPS
) -> Tensor:
    """L_dm averaged over feature levels. Each sequence holds L tensors (B, C, H, W) -> (B,)."""
    if len(real) != len(rendered) or not real:
        raise ValueError(f"need the same non-zero number of levels, got {len(real)} and {len(rendered)}")
    fn = cosine_loss_per_pixel if form == "per_pixel" else cosine_loss_per_channel
    return torch.stack([fn(a, b, eps) for a, b in zip(real, rendered, strict=True)]).mean(0)


def photometric_loss(real: Tensor, rendered: Tensor, kind: Literal["mse", "l1"] = "mse") -> Tensor:
    """Mean RGB error per image (Direct-PN+U). (B, 3, H, W) x2 -> (B,)."""
    diff = real - rendered
    err = diff.square() if kind == "mse" else diff.abs()
    return err.flatten(1).mean(1)


@dataclass(frozen=True)
class MatchingConfig:
    """What is compared between a query image and the NeRF-H render at its pose."""

    matching: MatchingKind = "feature"
    """'feature': DFNet features (L_dm); 'photometric': RGB error (the Direct-PN+U baseline)."""
    cosine: CosineForm = "per_channel"
    """Cosine form of the feature loss (see the module docstring)."""
    levels: tuple[int, ...] = (0,)
    """Feature levels compared: 0 finest (conv1_2), 1 middle (conv3_3), 2 coarse (conv5_3)."""
    photometric: Literal["mse", "l1"] = "mse"
    """RGB error of the photometric baseline."""
    photometric_weight: float = 0.0
    """Feature matching only: add this multiple of the RGB error to L_dm (the middle weight of the official
    code's ``combine_loss_w``; the paper's DFNet_dm: 0)."""
    render_scale: float = 0.25
    """Render at this fraction of the input size per side, then upsample bicubically (paper: 1/4)."""
    clamp: bool = True
    """Clamp the upsampled render to [0, 1], as DFNet's training pairs are (the official tiny render is not)."""


def check_photometric_weight(weight: float, matching: str) -> None:
    """The photometric term's weight is >= 0 and is added to feature matching only."""
    if weight < 0:
        raise ConfigError(f"photometric_weight must be >= 0: {weight}")
    if weight > 0 and matching != "feature":
        raise ConfigError(f"photometric_weight is added to feature matching, not {matching}: {weight}")


def check_render_scale(scale: float | None, name: str = "render_scale") -> None:
    """A render scale, when given, is a fraction of the input size per side: (0, 1]; ``name`` says whose."""
    if scale is not None and not 0 < scale <= 1:
        raise ConfigError(f"{name} is a fraction of the input size, in (0, 1]: {scale}")


def low_res_hw(hw: tuple[int, int], scale: float) -> tuple[int, int]:
    """Render size for an input of size ``hw`` at ``scale`` per side (at least 1 pixel)."""
    return max(1, round(hw[0] * scale)), max(1, round(hw[1] * scale))


def render_for_matching(
    render: Callable[..., Tensor],
    world_from_cam_apr: Tensor,
    intrinsics: Tensor,
    hw: tuple[int, int],
    hist: Tensor,
    scale: float = 0.25,
    clamp: bool = True,
) -> Tensor:
    """Render at ``scale`` of ``hw`` (intrinsics scaled to match) and upsample bicubically to ``hw``.

    ``render`` is a ``NerfRenderer.render``-like callable ``(world_from_cam_apr, intrinsics, hw, hist)``.
    Differentiable in the pose. ``clamp`` clips the result to [0, 1] (bicubic overshoots).
    Shape: world_from_cam_apr (B, 3, 4); intrinsics (B, 4) for ``hw``; hist (B, K) -> (B, 3, H, W).
    """
    low = low_res_hw(hw, scale)
    k_low = scale_intrinsics(intrinsics, hw, low)
    img = render(world_from_cam_apr, k_low, low, hist)
    if tuple(img.shape[-2:]) != tuple(hw):
        img = F.interpolate(img, size=tuple(hw), mode="bicubic", align_corners=False)
    return img.clamp(0.0, 1.0) if clamp else img


def extract_features(model: Callable[..., object], images: Tensor, levels: Sequence[int]) -> list[Tensor]:
    """Feature maps of the requested levels from a DFNet-like model (its ``extract_features`` when it has
    one, which stops the trunk after the deepest level, else ``model(images, levels).features``)."""
    fn = getattr(model, "extract_features", None)
    if callable(fn):
        return list(fn(images, tuple(levels)))
    return list(model(images, tuple(levels)).features)


def matching_loss(
    model: Callable[..., object] | None,
    real_images: Tensor,
    rendered: Tensor,
    config: MatchingConfig,
    real_features: Sequence[Tensor] | None = None,
) -> Tensor:
    """Per-image matching loss between real images and renders. (B, 3, H, W) x2 -> (B,).

    For ``feature`` matching ``model`` is the frozen feature extractor G (a DFNet in eval mode);
    ``real_features`` may be passed when computed once already (they do not depend on the pose).
    """
    if config.matching == "photometric":
        return photometric_loss(real_images, rendered, config.photometric)
    if model is None:
        raise ValueError("feature matching needs the feature extractor model")
    if real_features is None:
        with torch.no_grad():
            real_features = extract_features(model, real_images, config.levels)
    rendered_features = extract_features(model, rendered, config.levels)
    loss = feature_loss(real_features, rendered_features, config.cosine)
    if config.photometric_weight:
        loss = loss + config.photometric_weight * photometric_loss(real_images, rendered, config.photometric)
    return loss
