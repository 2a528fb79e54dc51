"""Render linear colour and depth of the room from pinhole cameras (pure torch, chunked over rays).

Shading is view-independent (Lambertian): albedo x (sky-dome ambient with corner occlusion + point
lights with hard shadows) + emission, so every surface point has one colour in every view before the
camera's exposure is applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from dfnet.data.synthetic.furniture import FURNITURE
from dfnet.data.synthetic.intersect import Hit, cast, occluded
from dfnet.data.synthetic.layout import LIGHTS, ROOM_HI, ROOM_LO, Primitive
from dfnet.data.synthetic.noise import NoiseBank, grooves, hsv_to_rgb
from dfnet.data.synthetic.surfaces import ROOM_SURFACES, Surf
from dfnet.geometry import camera_rays, pixel_grid


@dataclass(frozen=True)
class Occluders:
    """One transient sphere per frame (radius 0: none)."""

    center: Tensor
    """(B, 3) world centres, metres."""
    radius: Tensor
    """(B,) radii, metres (0 where the frame has no transient)."""
    hue: Tensor
    """(B,) hue in [0, 1) of each occluder."""


def _albedo(hit: Hit, p: Tensor, prims: tuple[Primitive, ...], bank: NoiseBank, occ_hue: Tensor | None):
    albedo = torch.zeros_like(p)
    emission = torch.zeros_like(p)
    fns = list(ROOM_SURFACES) + [FURNITURE[q.material] for q in prims]
    for pid, fn in enumerate(fns):
        idx = (hit.prim == pid).nonzero()[:, 0]
        if idx.numel() == 0:
            continue
        a, e = fn(Surf(p=p[idx], local=hit.local[idx], n=hit.normal[idx], bank=bank))
        albedo[idx] = a
        emission[idx] = e
    idx = (hit.prim == -1).nonzero()[:, 0]
    if idx.numel() and occ_hue is not None:
        h = occ_hue[idx]
        stripes = grooves(hit.local[idx, 2] + 0.3 * h, 0.06, 0.025, soft=0.01)
        albedo[idx] = hsv_to_rgb(h, torch.full_like(h, 0.75), 0.55 - 0.35 * stripes)
    return albedo, emission


def _irradiance(p: Tensor, n: Tensor, prims: tuple[Primitive, ...], shadows: bool) -> Tensor:
    """(N,) light arriving at surface points with normals n."""
    lo = torch.tensor(ROOM_LO, device=p.device, dtype=p.dtype)
    hi = torch.tensor(ROOM_HI, device=p.device, dtype=p.dtype)
    dist = torch.cat([p - lo, hi - p], dim=1)  # (N, 6) distance to each room face
    ao = torch.ones_like(p[:, 0])
    for k in range(6):
        dk = dist[:, k]
        ao = ao * torch.where(dk < 2e-3, torch.ones_like(dk), 1 - 0.35 * torch.exp(-dk / 0.25))
    irr = (0.22 + 0.06 * n[:, 2]) * ao
    for lx, ly, lz, power in LIGHTS:
        to_light = torch.tensor((lx, ly, lz), device=p.device, dtype=p.dtype) - p
        d2 = (to_light * to_light).sum(1)
        cos = ((to_light * n).sum(1) / d2.sqrt()).clamp_min(0)
        lit = power * cos / (1.0 + d2 / 3.0)
        if shadows:
            lit = torch.where(occluded(p + 2e-3 * n, to_light, prims), torch.zeros_like(lit), lit)
        irr = irr + lit
    return irr


def render_rays(
    origins: Tensor,
    dirs: Tensor,
    prims: tuple[Primitive, ...],
    bank: NoiseBank,
    occluder: tuple[Tensor, Tensor, Tensor] | None = None,
    shadows: bool = True,
) -> tuple[Tensor, Tensor, Tensor]:
    """Linear colour, ray parameter and hit id of rays from inside the room.

    Shape: origins, dirs (N, 3); occluder per ray (centre (N, 3), radius (N,), hue (N,)) ->
    colour (N, 3) linear, t (N,), prim id (N,) (see :class:`intersect.Hit`).
    """
    hit = cast(origins, dirs, prims, None if occluder is None else occluder[:2])
    p = origins + hit.t[:, None] * dirs
    albedo, emission = _albedo(hit, p, prims, bank, None if occluder is None else occluder[2])
    colour = albedo * _irradiance(p, hit.normal, prims, shadows)[:, None] + emission
    return colour, hit.t, hit.prim


def render_frames(
    world_from_cam: Tensor,
    intrinsics: Tensor,
    hw: tuple[int, int],
    prims: tuple[Primitive, ...],
    bank: NoiseBank,
    occluders: Occluders | None = None,
    chunk_rays: int = 1 << 18,
    shadows: bool = True,
) -> tuple[Tensor, Tensor, Tensor]:
    """Render frames with OpenCV-axis poses.

    Shape: world_from_cam (B, 3, 4); intrinsics (B, 4) (fx, fy, cx, cy) -> linear colour (B, H, W, 3),
    depth along the optical axis (B, H, W) in metres, hit id (B, H, W) (-1: the transient occluder).
    """
    h, w = hw
    b = world_from_cam.shape[0]
    pix = pixel_grid(h, w, device=world_from_cam.device, dtype=world_from_cam.dtype)
    origins, dirs = camera_rays(world_from_cam, intrinsics, pix, convention="opencv")  # z_cam = 1: t is depth
    origins, dirs = origins.reshape(-1, 3), dirs.reshape(-1, 3)
    occ = None
    if occluders is not None:
        occ = tuple(x.repeat_interleave(h * w, dim=0) for x in (occluders.center, occluders.radius, occluders.hue))
    colours, depths, ids = [], [], []
    for start in range(0, origins.shape[0], chunk_rays):
        sl = slice(start, start + chunk_rays)
        c, t, pid = render_rays(origins[sl], dirs[sl], prims, bank, None if occ is None else tuple(x[sl] for x in occ),
                                shadows=shadows)
        colours.append(c)
        depths.append(t)
        ids.append(pid)
    return (torch.cat(colours).reshape(b, h, w, 3), torch.cat(depths).reshape(b, h, w), torch.cat(ids).reshape(b, h, w))
