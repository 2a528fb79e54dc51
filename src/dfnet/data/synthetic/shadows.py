"""Shadow maps for the point lights: view-independent visibility, computed once per scene.

A shadow map stores, for every direction from the light (an equirectangular grid over the sphere),
the distance to the nearest furniture surface. A point is lit where it is not farther than that
distance (plus a small bias); the four nearest map cells are blended bilinearly, so shadow edges
are soft and the same in every view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from dfnet.data.synthetic.intersect import first_primitive_hit
from dfnet.data.synthetic.layout import Primitive


@dataclass(frozen=True)
class ShadowMap:
    light: Tensor
    """(3,) light position, metres."""
    dist: Tensor
    """(H, W) distance from the light to the nearest primitive along each direction (inf: none).
    Row i is polar angle (i + 0.5) * pi / H from +z, column j azimuth (j + 0.5) * 2 pi / W."""


def build_shadow_map(
    light: tuple[float, float, float],
    prims: tuple[Primitive, ...],
    height: int,
    device: torch.device | str = "cpu",
    chunk: int = 1 << 18,
) -> ShadowMap:
    """Cast ``height x 2 height`` rays from the light against the furniture."""
    w = 2 * height
    theta = (torch.arange(height, device=device, dtype=torch.float32) + 0.5) * (math.pi / height)
    phi = (torch.arange(w, device=device, dtype=torch.float32) + 0.5) * (2 * math.pi / w)
    th, ph = torch.meshgrid(theta, phi, indexing="ij")
    dirs = torch.stack([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()], dim=-1).reshape(-1, 3)
    origin = torch.tensor(light, device=device, dtype=torch.float32)
    out = []
    for start in range(0, dirs.shape[0], chunk):
        d = dirs[start : start + chunk]
        out.append(first_primitive_hit(origin.expand_as(d), d, prims))
    return ShadowMap(light=origin, dist=torch.cat(out).reshape(height, w))


def visibility(sm: ShadowMap, p: Tensor) -> Tensor:
    """Fraction (N,) in [0, 1] of light ``sm.light`` reaching points p (N, 3)."""
    h, w = sm.dist.shape
    v = p - sm.light
    r = v.norm(dim=1).clamp_min(1e-6)
    theta = torch.acos((v[:, 2] / r).clamp(-1.0, 1.0))
    phi = torch.remainder(torch.atan2(v[:, 1], v[:, 0]), 2 * math.pi)
    y = theta * (h / math.pi) - 0.5
    x = phi * (w / (2 * math.pi)) - 0.5
    y0, x0 = torch.floor(y), torch.floor(x)
    fy, fx = y - y0, x - x0
    bias = 0.02 + 0.02 * r
    vis = torch.zeros_like(r)
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            iy = (y0.long() + dy).clamp(0, h - 1)
            ix = torch.remainder(x0.long() + dx, w)
            lit = (sm.dist[iy, ix] > r - bias).to(r.dtype)
            vis = vis + wy * wx * lit
    return vis
