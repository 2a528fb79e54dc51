"""Appearance conditioning of NeRF-H: the query image's histogram, a per-frame code, or nothing.

- ``histogram`` (the paper): the 10-bin luma histogram of the image being rendered conditions the
  static colour and the transient head. Three mappings:
  - ``lookup`` (official): each bin's integer percentage (0..100) indexes a shared
    ``Embedding(1000, 5)`` (static) and ``Embedding(1000, 2)`` (transient); the 10 looked-up vectors
    are concatenated into 50-D and 20-D codes.
  - ``linear``: the fractions mapped linearly to the codes (continuous in the histogram).
  - ``exposure``: the histogram predicts a per-image exposure transform of the rendered colour,
    ``c' = exp(g) * c ** exp(k)`` per channel (gain ``g`` and gamma ``k``), a camera-response model.
    The parameters are a linear function of smooth summary statistics of the histogram (log mean
    luma, spread, CDF), so they extrapolate to exposures darker or brighter than any training image.
    The transient head still gets a small linear code of the fractions.
- ``frame`` (NeRF-W): learned per-training-image codes. At test time (no frame index) the **mean of
  the training codes** is used: the documented fallback, which renders an average appearance.
- ``none``: no conditioning.

Shapes: N rays, K bins, Ca / Ct static / transient code widths.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from dfnet.data.images import histogram_percent

AppearanceKind = Literal["histogram", "frame", "none"]
HistogramMapping = Literal["lookup", "linear", "exposure"]

LOOKUP_VOCAB = 1000
"""Rows of the official histogram lookup tables (only 0..100 are ever used)."""


@dataclass(frozen=True)
class AppearanceCodes:
    """Per-ray conditioning. Shape: static (N, Ca), transient (N, Ct), exposure (N, 6) or None."""

    static: Tensor
    transient: Tensor
    exposure: Tensor | None = None
    """Per-channel log-gain (3) then log-gamma (3) of :func:`apply_exposure`."""


def histogram_statistics(hist: Tensor) -> Tensor:
    """Smooth summary features of luma histograms: log mean, mean, spread and the CDF at the inner edges.

    Bin centres stand for the values in each bin. Shape: (N, K) -> (N, K + 2).
    """
    k = hist.shape[-1]
    centres = (torch.arange(k, dtype=hist.dtype, device=hist.device) + 0.5) / k
    mean = (hist * centres).sum(-1, keepdim=True)
    var = (hist * (centres - mean).square()).sum(-1, keepdim=True)
    cdf = torch.cumsum(hist, -1)[..., :-1]
    return torch.cat([torch.log(mean.clamp(min=1e-3)), mean, var.clamp(min=0).sqrt(), cdf], dim=-1)


def apply_exposure(rgb: Tensor, params: Tensor) -> Tensor:
    """Camera-response transform ``exp(g) * rgb ** exp(k)`` per channel, clamped to [0, 1].

    Shape: rgb (N, 3), params (N, 6) as (g_r, g_g, g_b, k_r, k_g, k_b) -> (N, 3).
    """
    gain, gamma = params[:, :3].exp(), params[:, 3:].exp()
    return (gain * rgb.clamp(min=1e-6).pow(gamma)).clamp(0.0, 1.0)


class Appearance(nn.Module):
    """Maps a ray's histogram (or training-frame index) to :class:`AppearanceCodes`."""

    def __init__(
        self,
        kind: AppearanceKind,
        mapping: HistogramMapping = "lookup",
        *,
        n_bins: int = 10,
        n_frames: int = 0,
        lookup_dims: tuple[int, int] = (5, 2),
        code_dims: tuple[int, int] = (8, 4),
    ):
        super().__init__()
        self.kind, self.mapping, self.n_bins = kind, mapping, n_bins
        if kind == "histogram" and mapping == "lookup":
            self.embedding_a = nn.Embedding(LOOKUP_VOCAB, lookup_dims[0])
            self.embedding_t = nn.Embedding(LOOKUP_VOCAB, lookup_dims[1])
            self.static_dim, self.transient_dim = n_bins * lookup_dims[0], n_bins * lookup_dims[1]
        elif kind == "histogram":
            self.static_dim = 0 if mapping == "exposure" else code_dims[0]
            self.transient_dim = code_dims[1]
            if self.static_dim:
                self.linear_a = nn.Linear(n_bins, self.static_dim)
            self.linear_t = nn.Linear(n_bins, self.transient_dim)
            if mapping == "exposure":
                self.exposure_head = nn.Linear(n_bins + 2, 6)
                nn.init.zeros_(self.exposure_head.weight)
                nn.init.zeros_(self.exposure_head.bias)
        elif kind == "frame":
            if n_frames < 1:
                raise ValueError("appearance 'frame' needs the number of training frames")
            self.static_dim, self.transient_dim = code_dims
            self.frame_a = nn.Embedding(n_frames, self.static_dim)
            self.frame_t = nn.Embedding(n_frames, self.transient_dim)
            nn.init.normal_(self.frame_a.weight, std=0.1)
            nn.init.normal_(self.frame_t.weight, std=0.1)
        elif kind == "none":
            self.static_dim = self.transient_dim = 0
        else:
            raise ValueError(f"unknown appearance {kind!r}; expected 'histogram', 'frame' or 'none'")

    def forward(self, hist: Tensor, frame: Tensor | None = None) -> AppearanceCodes:
        """Codes for each ray. ``frame`` (N,) long indexes training frames (``frame`` kind, training);
        None uses the mean training code. Shape: hist (N, K) fractions -> :class:`AppearanceCodes`."""
        n = hist.shape[0]
        empty = hist.new_zeros(n, 0)
        if self.kind == "none":
            return AppearanceCodes(empty, empty)
        if self.kind == "frame":
            if frame is None:
                a = self.frame_a.weight.mean(0).expand(n, -1)
                t = self.frame_t.weight.mean(0).expand(n, -1)
            else:
                a, t = self.frame_a(frame), self.frame_t(frame)
            return AppearanceCodes(a, t)
        if self.mapping == "lookup":
            idx = histogram_percent(hist)
            return AppearanceCodes(self.embedding_a(idx).flatten(1), self.embedding_t(idx).flatten(1))
        t = self.linear_t(hist)
        if self.mapping == "linear":
            return AppearanceCodes(self.linear_a(hist), t)
        return AppearanceCodes(empty, t, self.exposure_head(histogram_statistics(hist)))

    def transform(self, rgb: Tensor, codes: AppearanceCodes) -> Tensor:
        """The per-ray colour transform (identity unless the mapping is ``exposure``). Shape: (N, 3)."""
        if codes.exposure is None:
            return rgb
        return apply_exposure(rgb, codes.exposure)
