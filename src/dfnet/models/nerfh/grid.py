"""The fast NeRF-H field: factorised multi-scale planes (K-Planes / TensoRF style) with tiny MLP heads.

Density and a geometry feature come from the Hadamard product of the xy, xz and yz plane features
(bilinear ``grid_sample``), concatenated over scales, through a 2-layer head. Static colour, transient
density/colour/beta come from small heads on that feature plus the appearance codes, like NeRF-H.
Sampling uses a **proposal volume**: a dense low-resolution density grid sampled on uniform bins,
trained with the interlevel loss to bound the fine weights, from which a few fine bins per ray are
resampled (empty space is skipped because the fine bins land near surfaces). Regularisers: total
variation of the planes and the proposal, the distortion loss, and optionally a sparsity prior (the density
at random points of the box). Everything is plain PyTorch (CPU or GPU).

Shapes: N rays, S samples, P points, C channels, L scales.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from dfnet.models.nerfh.appearance import Appearance
from dfnet.models.nerfh.field import RadianceField, nerfw_loss
from dfnet.models.nerfh.regularizers import distortion_loss, interlevel_loss
from dfnet.rendering import (
    FieldOutput,
    RenderOutput,
    plane_coords,
    plane_sample,
    positional_encoding,
    positional_encoding_dim,
    total_variation,
    volume_features,
)


@dataclass(frozen=True)
class GridFieldConfig:
    """Sizes and regulariser weights of :class:`GridField`."""

    resolutions: tuple[int, ...] = (32, 96)
    """Plane resolution of each scale."""
    channels: int = 8
    """Feature channels per plane and scale."""
    hidden: int = 32
    """Width of the MLP heads."""
    geo_dim: int = 15
    """Geometry feature passed from the density head to the colour and transient heads."""
    view_dirs: bool = True
    """Condition the colour on the view direction (2-frequency encoding); off for Lambertian scenes."""
    proposal_resolution: int = 48
    """Side of the dense proposal density volume."""
    n_proposal: int = 32
    """Uniform bins per ray for the proposal pass."""
    n_samples: int = 16
    """Fine bins per ray resampled from the proposal weights (the expensive field evaluations)."""
    transient: bool = True
    """Keep NeRF-W's transient density, colour and beta heads."""
    tv_weight: float = 1e-3
    """Total-variation weight on the planes."""
    tv_proposal_weight: float = 1e-3
    """Total-variation weight on the proposal volume."""
    distortion_weight: float = 1e-3
    """Distortion-loss weight."""
    interlevel_weight: float = 1.0
    """Proposal (interlevel) loss weight."""
    sparsity_weight: float = 0.0
    """Weight of the mean static density at random points of the box (a sparsity prior, as in Plenoxels): space
    no training ray sees gets no other gradient, so floaters there would block views from elsewhere."""
    sparsity_points: int = 4096
    """Random box points per step for the sparsity prior (drawn from the step number, so a resume repeats them)."""


def _trunc_exp(x: Tensor) -> Tensor:
    return torch.exp(x.clamp(max=11.0))


def _static_density(h: Tensor) -> Tensor:
    """Static density from the density head's output (its first channel, biased towards empty space)."""
    return _trunc_exp(h[:, 0] - 1.0)


class GridField(RadianceField):
    """Multi-scale factorised-plane field with a proposal volume (see the module docstring)."""

    hierarchy = "proposal"
    last_delta = 0.0  # unused by interval rendering

    def __init__(self, appearance: Appearance, aabb: Tensor, config: GridFieldConfig = GridFieldConfig()):
        super().__init__(appearance)
        self.config = config
        self.n_samples, self.n_importance = config.n_proposal, config.n_samples
        self.register_buffer("aabb", torch.as_tensor(aabb, dtype=torch.float32).reshape(2, 3).clone())
        c = config.channels
        gen = torch.Generator().manual_seed(0)
        self.planes = nn.ParameterList(
            [nn.Parameter(torch.rand(3, c, r, r, generator=gen) * 0.4 + 0.1) for r in config.resolutions]
        )
        r = config.proposal_resolution
        self.proposal = nn.Parameter(torch.zeros(1, r, r, r))
        n_feat = c * len(config.resolutions)
        self.density_net = nn.Sequential(
            nn.Linear(n_feat, config.hidden), nn.ReLU(), nn.Linear(config.hidden, 1 + config.geo_dim)
        )
        self.dir_dim = positional_encoding_dim(3, 2) if config.view_dirs else 0
        self.color_net = nn.Sequential(
            nn.Linear(config.geo_dim + self.dir_dim + appearance.static_dim, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, 3),
        )
        if config.transient:
            self.transient_net = nn.Sequential(
                nn.Linear(config.geo_dim + appearance.transient_dim, config.hidden),
                nn.ReLU(),
                nn.Linear(config.hidden, 5),
            )

    def _unit(self, points: Tensor) -> tuple[Tensor, Tensor]:
        lo, hi = self.aabb[0].to(points.dtype), self.aabb[1].to(points.dtype)
        x = (points - lo) / (hi - lo) * 2 - 1
        inside = (x.abs() <= 1).all(-1)
        return x, inside

    def _features(self, x_unit: Tensor) -> Tensor:
        coords = plane_coords(x_unit)
        feats = []
        for planes in self.planes:
            f = plane_sample(coords, planes.to(x_unit.dtype))
            feats.append(f[0] * f[1] * f[2])  # a product of three (prod's backward is much slower)
        return torch.cat(feats, dim=0).t()

    def proposal_density(self, points: Tensor) -> Tensor:
        """Proposal density. Shape: (N, S, 3) -> (N, S)."""
        n, s, _ = points.shape
        x, inside = self._unit(points.reshape(-1, 3))
        v = volume_features(x, self.proposal.to(x.dtype))[:, 0]
        return (_trunc_exp(v) * inside).reshape(n, s)

    def field(self, points: Tensor, viewdirs: Tensor, cond: Tensor | None) -> FieldOutput:
        """Static (and transient) density and colour. Shape: points (N, S, 3), viewdirs (N, 3), cond (N, C)."""
        n, s, _ = points.shape
        x, inside = self._unit(points.reshape(-1, 3))
        h = self.density_net(self._features(x))
        sigma = (_static_density(h) * inside).reshape(n, s)
        geo = h[:, 1:]
        a, t = self.split_cond(cond)
        col_in = [geo]
        if self.dir_dim:
            col_in.append(positional_encoding(viewdirs, 2)[:, None].expand(n, s, -1).reshape(n * s, -1))
        if a is not None and a.shape[-1]:
            col_in.append(a[:, None].expand(n, s, -1).reshape(n * s, -1))
        rgb = torch.sigmoid(self.color_net(torch.cat(col_in, -1))).reshape(n, s, 3)
        if not self.config.transient:
            return FieldOutput(sigma=sigma, rgb=rgb)
        t_in = [geo] + ([t[:, None].expand(n, s, -1).reshape(n * s, -1)] if t is not None and t.shape[-1] else [])
        ht = self.transient_net(torch.cat(t_in, -1))
        sigma_t = (nn.functional.softplus(ht[:, 0] - 4.0) * inside).reshape(n, s)
        rgb_t = torch.sigmoid(ht[:, 1:4]).reshape(n, s, 3)
        beta = nn.functional.softplus(ht[:, 4]).reshape(n, s)
        return FieldOutput(sigma=sigma, rgb=rgb, sigma_t=sigma_t, rgb_t=rgb_t, beta=beta)

    def field_fns(self, coarse_rgb: bool):
        def coarse(points, viewdirs, cond):
            return FieldOutput(sigma=self.proposal_density(points))

        return self.field, coarse

    def loss(self, out: RenderOutput, target: Tensor, step: int = 0) -> tuple[Tensor, dict[str, Tensor]]:
        """NeRF-W loss + interlevel + distortion + total variation (weights in :class:`GridFieldConfig`)."""
        cfg = self.config
        loss, terms = nerfw_loss(out, target)
        terms["interlevel"] = cfg.interlevel_weight * interlevel_loss(
            out.edges, out.weights, out.coarse_edges, out.coarse_weights
        )
        terms["distortion"] = cfg.distortion_weight * distortion_loss(out.edges, out.weights)
        tv = sum(total_variation(p, 2) for p in self.planes)
        terms["tv"] = cfg.tv_weight * tv
        terms["tv_proposal"] = cfg.tv_proposal_weight * total_variation(self.proposal, 3)
        extra = terms["interlevel"] + terms["distortion"] + terms["tv"] + terms["tv_proposal"]
        if cfg.sparsity_weight:
            terms["sparsity"] = cfg.sparsity_weight * self.random_point_density(step).mean()
            extra = extra + terms["sparsity"]
        return loss + extra, terms

    def random_point_density(self, step: int) -> Tensor:
        """Static density at ``sparsity_points`` uniform points of the box, drawn from ``step``. Shape: (P,)."""
        g = torch.Generator(device=self.aabb.device).manual_seed(step)
        u = torch.rand(self.config.sparsity_points, 3, generator=g, device=self.aabb.device)
        return _static_density(self.density_net(self._features(u * 2 - 1)))
