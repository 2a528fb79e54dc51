"""Render linear colour and depth of the room from pinhole cameras (pure torch, chunked over frames).

Shading is view-independent (Lambertian): albedo x (sky-dome ambient with corner occlusion + point
lights with shadow-mapped soft shadows) + emission, so every surface point has one colour in every
view before the camera's exposure is applied. Rays are tested only against the primitives whose
projected bounding box covers their pixel, which keeps the cost near a few tests per pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from dfnet.data.synthetic.furniture import FURNITURE
from dfnet.data.synthetic.intersect import Hit, bounding_sphere, cast
from dfnet.data.synthetic.layout import LIGHTS, ROOM_HI, ROOM_LO, Box, Cylinder, Primitive
from dfnet.data.synthetic.noise import NoiseBank, grooves, hsv_to_rgb
from dfnet.data.synthetic.shadows import ShadowMap, visibility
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


def _albedo(hit: Hit, p: Tensor, prims: tuple[Primitive, ...], bank: NoiseBank, hue_of: Tensor | None):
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
    if idx.numel() and hue_of is not None:
        h = hue_of[idx]
        stripes = grooves(hit.local[idx, 2] + 0.3 * h, 0.06, 0.025, soft=0.01)
        albedo[idx] = hsv_to_rgb(h, torch.full_like(h, 0.75), 0.55 - 0.35 * stripes)
    return albedo, emission


def irradiance(p: Tensor, n: Tensor, shadow_maps: tuple[ShadowMap, ...] | None) -> Tensor:
    """(N,) light arriving at surface points p (N, 3) with unit normals n (N, 3)."""
    lo = torch.tensor(ROOM_LO, device=p.device, dtype=p.dtype)
    hi = torch.tensor(ROOM_HI, device=p.device, dtype=p.dtype)
    dist = torch.cat([p - lo, hi - p], dim=1)  # (N, 6) distance to each room face
    ao = torch.ones_like(p[:, 0])
    for k in range(6):
        dk = dist[:, k]
        ao = ao * torch.where(dk < 2e-3, torch.ones_like(dk), 1 - 0.35 * torch.exp(-dk / 0.25))
    irr = (0.22 + 0.06 * n[:, 2]) * ao
    for k, (lx, ly, lz, power) in enumerate(LIGHTS):
        to_light = torch.tensor((lx, ly, lz), device=p.device, dtype=p.dtype) - p
        d2 = (to_light * to_light).sum(1)
        cos = ((to_light * n).sum(1) / d2.sqrt()).clamp_min(0)
        lit = power * cos / (1.0 + d2 / 3.0)
        if shadow_maps is not None:
            lit = lit * visibility(shadow_maps[k], p)
        irr = irr + lit
    return irr


def shade(
    o: Tensor,
    d: Tensor,
    hit: Hit,
    prims: tuple[Primitive, ...],
    bank: NoiseBank,
    shadow_maps: tuple[ShadowMap, ...] | None,
    hue_of: Tensor | None = None,
) -> Tensor:
    """Linear colour (N, 3) of the hits of rays o + t d (N, 3)."""
    p = o + hit.t[:, None] * d
    albedo, emission = _albedo(hit, p, prims, bank, hue_of)
    return albedo * irradiance(p, hit.normal, shadow_maps)[:, None] + emission


def render_rays(
    origins: Tensor,
    dirs: Tensor,
    prims: tuple[Primitive, ...],
    bank: NoiseBank,
    shadow_maps: tuple[ShadowMap, ...] | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Linear colour (N, 3), ray parameter (N,) and hit id (N,) of arbitrary rays (N, 3) from inside the room."""
    hit = cast(origins, dirs, prims)
    return shade(origins, dirs, hit, prims, bank, shadow_maps), hit.t, hit.prim


def _frame_pixels(hw: tuple[int, int], frame: int, u0: int, u1: int, v0: int, v1: int, device) -> Tensor:
    h, w = hw
    rows = torch.arange(v0, v1, device=device)
    cols = torch.arange(u0, u1, device=device)
    return (frame * h * w + rows[:, None] * w + cols[None, :]).reshape(-1)


def bounding_corners(prim: Primitive) -> Tensor:
    """(8, 3) corners of a box enclosing the primitive (the box itself for boxes, turned with it)."""
    if isinstance(prim, Box):
        a = math.radians(prim.yaw_deg)
        rot = torch.tensor(
            [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64
        )
        centre, half = torch.tensor(prim.center, dtype=torch.float64), torch.tensor(prim.half, dtype=torch.float64)
    else:
        c, r = bounding_sphere(prim)
        rot, centre, half = torch.eye(3, dtype=torch.float64), torch.tensor(c, dtype=torch.float64), torch.full((3,), r)
        if isinstance(prim, Cylinder):
            half = torch.tensor((prim.radius, prim.radius, (prim.z1 - prim.z0) / 2), dtype=torch.float64)
    signs = torch.tensor([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=torch.float64)
    return centre + ((signs * (half + 1e-3)) @ rot.T)


def projected_candidates(
    world_from_cam: Tensor, intrinsics: Tensor, hw: tuple[int, int], corners: Tensor, near: float = 1e-3
) -> Tensor:
    """Flat ray indices (frame-major, row-major pixels) whose pixel may see a convex solid.

    Conservative: the pixel rectangle bounding the projected corners of an enclosing box (the whole
    image when a corner is behind the camera). Shape: world_from_cam (B, 3, 4) OpenCV axes,
    intrinsics (B, 4), corners (8, 3) -> (M,) int64."""
    h, w = hw
    dev = world_from_cam.device
    pose, k = world_from_cam.double().cpu(), intrinsics.double().cpu()
    cam = (corners[None] - pose[:, None, :, 3]) @ pose[:, :, :3]  # (B, 8, 3)
    z = cam[..., 2]
    u = k[:, None, 0] * cam[..., 0] / z.clamp_min(near) + k[:, None, 2]
    v = k[:, None, 1] * cam[..., 1] / z.clamp_min(near) + k[:, None, 3]
    behind = (z <= near).any(1)
    out = []
    for b in range(pose.shape[0]):
        if (z[b] <= near).all():
            continue
        if behind[b]:
            u0, u1, v0, v1 = 0, w, 0, h
        else:
            u0, u1 = max(0, int(u[b].min()) - 1), min(w, int(u[b].max()) + 2)
            v0, v1 = max(0, int(v[b].min()) - 1), min(h, int(v[b].max()) + 2)
        if u0 < u1 and v0 < v1:
            out.append(_frame_pixels(hw, b, u0, u1, v0, v1, dev))
    if not out:
        return torch.zeros(0, dtype=torch.long, device=dev)
    return torch.cat(out)


def render_frames(
    world_from_cam: Tensor,
    intrinsics: Tensor,
    hw: tuple[int, int],
    prims: tuple[Primitive, ...],
    bank: NoiseBank,
    occluders: Occluders | None = None,
    shadow_maps: tuple[ShadowMap, ...] | None = None,
    chunk_rays: int = 1 << 18,
) -> tuple[Tensor, Tensor, Tensor]:
    """Render frames with OpenCV-axis poses, a few frames at a time.

    Shape: world_from_cam (B, 3, 4); intrinsics (B, 4) (fx, fy, cx, cy) -> linear colour (B, H, W, 3),
    depth along the optical axis (B, H, W) in metres, hit id (B, H, W) (-1: the transient occluder).
    """
    h, w = hw
    per = max(1, chunk_rays // (h * w))
    colours, depths, ids = [], [], []
    for start in range(0, world_from_cam.shape[0], per):
        sl = slice(start, start + per)
        occ = None if occluders is None else Occluders(occluders.center[sl], occluders.radius[sl], occluders.hue[sl])
        c, t, pid = _render_chunk(world_from_cam[sl], intrinsics[sl], hw, prims, bank, occ, shadow_maps)
        colours.append(c)
        depths.append(t)
        ids.append(pid)
    return torch.cat(colours), torch.cat(depths), torch.cat(ids)


def _render_chunk(world_from_cam, intrinsics, hw, prims, bank, occluders, shadow_maps):
    h, w = hw
    b = world_from_cam.shape[0]
    pix = pixel_grid(h, w, device=world_from_cam.device, dtype=world_from_cam.dtype)
    origins, dirs = camera_rays(world_from_cam, intrinsics, pix, convention="opencv")  # z_cam = 1: t is depth
    o, d = origins.reshape(-1, 3), dirs.reshape(-1, 3)
    cands = [projected_candidates(world_from_cam, intrinsics, hw, bounding_corners(q)) for q in prims]
    occ, hue_of = None, None
    if occluders is not None:
        frames = (occluders.radius > 0).nonzero()[:, 0]
        if frames.numel():
            idx = torch.cat([_frame_pixels(hw, int(f), 0, w, 0, h, o.device) for f in frames])
            frame_of = idx // (h * w)
            occ = (idx, occluders.center[frame_of], occluders.radius[frame_of])
            hue_of = occluders.hue.repeat_interleave(h * w)
    hit = cast(o, d, prims, cands, occ)
    colour = shade(o, d, hit, prims, bank, shadow_maps, hue_of)
    return colour.reshape(b, h, w, 3), hit.t.reshape(b, h, w), hit.prim.reshape(b, h, w)
