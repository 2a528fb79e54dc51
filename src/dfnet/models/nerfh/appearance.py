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
  - ``match``: the same exposure transform (one gain and gamma per image), learned **per training
    image** during training; at render time it is found by **histogram matching**: the gain and gamma
    whose transformed render has the luma histogram closest (L1 between CDFs) to the query's
    (:func:`match_exposure`, a coarse-to-fine grid search). This is independent of the image content
    and extrapolates to any exposure the camera response model covers.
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
HistogramMapping = Literal["lookup", "linear", "exposure", "match"]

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


_LUMA = (0.299, 0.587, 0.114)


def match_exposure(
    images: Tensor,
    target_hist: Tensor,
    *,
    log_gain_range: float = 2.5,
    log_gamma_range: float = 0.7,
    levels: int = 4,
    n: int = 11,
    gamma_prior: float = 0.02,
) -> Tensor:
    """Gain and gamma (logs) per image such that ``exp(g) * luma ** exp(k)`` has the luma histogram closest
    to ``target_hist`` (L1 distance between cumulative histograms, plus ``gamma_prior * |k|`` to break the
    gain/gamma ambiguity of a 10-bin histogram towards no gamma change), by a coarse-to-fine grid search
    (``levels`` grids of ``n x n``, each 2.5 steps wide around the previous best).

    The transform is searched on the luma of ``images`` (for grey-ish colours the same as transforming
    each channel); the result is a constant (no gradient). Returns the 6 per-channel parameters of
    :func:`apply_exposure`. Shape: images (B, 3, H, W) in [0, 1], target_hist (B, K) -> (B, 6).
    """
    k_bins = target_hist.shape[-1]
    w = torch.tensor(_LUMA, dtype=images.dtype, device=images.device)
    luma = (images.detach() * w[:, None, None]).sum(-3).flatten(1).clamp(1e-4, 1.0)  # (B, P)
    log_l = luma.log()
    cdf_t = torch.cumsum(target_hist.to(images.dtype), -1)
    out = []
    for b in range(images.shape[0]):
        cg, ck, hg, hk = 0.0, 0.0, log_gain_range, log_gamma_range
        for _ in range(levels):
            g = torch.linspace(cg - hg, cg + hg, n, dtype=images.dtype, device=images.device)
            k = torch.linspace(ck - hk, ck + hk, n, dtype=images.dtype, device=images.device)
            gg, kk = torch.meshgrid(g, k, indexing="ij")
            gg, kk = gg.reshape(-1, 1), kk.reshape(-1, 1)
            y = torch.exp(gg + kk.exp() * log_l[b][None]).clamp(max=1.0)  # (C, P)
            idx = (y * k_bins).long().clamp(max=k_bins - 1)
            hist = torch.zeros(y.shape[0], k_bins, dtype=y.dtype, device=y.device)
            hist.scatter_add_(1, idx, torch.ones_like(y))
            cdf = torch.cumsum(hist / y.shape[1], -1)
            best = ((cdf - cdf_t[b]).abs().sum(-1) + gamma_prior * kk[:, 0].abs()).argmin()
            cg, ck = float(gg[best]), float(kk[best])
            hg, hk = 2.5 * hg / (n - 1), 2.5 * hk / (n - 1)
        out.append([cg, cg, cg, ck, ck, ck])
    return torch.tensor(out, dtype=images.dtype, device=images.device)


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
            self.static_dim = 0 if mapping in ("exposure", "match") else code_dims[0]
            self.transient_dim = code_dims[1]
            if self.static_dim:
                self.linear_a = nn.Linear(n_bins, self.static_dim)
            self.linear_t = nn.Linear(n_bins, self.transient_dim)
            if mapping == "exposure":
                self.exposure_head = nn.Linear(n_bins + 2, 6)
                nn.init.zeros_(self.exposure_head.weight)
                nn.init.zeros_(self.exposure_head.bias)
            if mapping == "match":
                if n_frames < 1:
                    raise ValueError("histogram mapping 'match' needs the number of training frames")
                self.frame_exposure = nn.Embedding(n_frames, 2)
                nn.init.zeros_(self.frame_exposure.weight)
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
        if self.mapping == "match":
            if frame is None:  # matched on whole images by the renderer (needs_matching)
                return AppearanceCodes(empty, t)
            e = self.frame_exposure(frame)
            return AppearanceCodes(empty, t, torch.cat([e[:, :1].expand(-1, 3), e[:, 1:].expand(-1, 3)], -1))
        return AppearanceCodes(empty, t, self.exposure_head(histogram_statistics(hist)))

    @property
    def needs_matching(self) -> bool:
        """True when rendered images get their exposure from :func:`match_exposure` (mapping 'match')."""
        return self.kind == "histogram" and self.mapping == "match"

    def transform(self, rgb: Tensor, codes: AppearanceCodes) -> Tensor:
        """The per-ray colour transform (identity unless the mapping is ``exposure``). Shape: (N, 3)."""
        if codes.exposure is None:
            return rgb
        return apply_exposure(rgb, codes.exposure)
