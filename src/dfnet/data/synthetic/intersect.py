"""Vectorised ray casting against the room and its primitives (pure torch, any device).

Every function takes ray origins ``o`` (N, 3) and directions ``d`` (N, 3) (not necessarily unit; the
ray parameter ``t`` is in units of ``d``) and returns the nearest hit with ``t > EPS``: ``t`` (N,)
(``inf`` on a miss) and the world-frame unit normal (N, 3) facing against the ray.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from dfnet.data.synthetic.layout import ROOM_HI, ROOM_LO, Box, Cylinder, Primitive, Sphere

EPS = 1e-4
"""Smallest accepted ray parameter (avoids self-hits of shadow rays)."""


@dataclass(frozen=True)
class Hit:
    t: Tensor
    """(N,) ray parameter of the nearest hit (inf where nothing was hit)."""
    normal: Tensor
    """(N, 3) unit world normal at the hit, facing the ray origin."""
    prim: Tensor
    """(N,) int64 id: 0..5 the room faces (see ``WALL_MATERIALS``), 6 + i the i-th layout primitive,
    -1 a transient occluder, -2 nothing."""
    local: Tensor
    """(N, 3) hit point in the primitive's own frame (room: world; box: box axes about its centre;
    cylinder: about the bottom of its axis; sphere: about its centre)."""


def _inf(o: Tensor) -> Tensor:
    return torch.full(o.shape[:1], math.inf, device=o.device, dtype=o.dtype)


def room_exit(o: Tensor, d: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Where rays starting inside the room leave it. Returns t (N,), face id (N,) in 0..5, normal (N, 3)."""
    lo = torch.tensor(ROOM_LO, device=o.device, dtype=o.dtype)
    hi = torch.tensor(ROOM_HI, device=o.device, dtype=o.dtype)
    safe = torch.where(d.abs() < 1e-12, torch.full_like(d, 1e-12), d)
    t_lo = (lo - o) / safe
    t_hi = (hi - o) / safe
    t_axis = torch.where(safe > 0, t_hi, t_lo)  # (N, 3) exit parameter per axis
    t, axis = t_axis.min(dim=1)
    positive = torch.gather(safe, 1, axis[:, None])[:, 0] > 0
    face = axis * 2 + positive.long()
    normal = torch.zeros_like(o)
    normal.scatter_(1, axis[:, None], torch.where(positive, -1.0, 1.0).to(o.dtype)[:, None])
    return t, face, normal


def _yaw_matrix(yaw_deg: float, like: Tensor) -> Tensor:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], device=like.device, dtype=like.dtype)


def intersect_box(o: Tensor, d: Tensor, box: Box) -> tuple[Tensor, Tensor, Tensor]:
    """Slab test against a box turned about z. Returns t (N,), world normal (N, 3), local hit (N, 3)."""
    rot = _yaw_matrix(box.yaw_deg, o)  # world_from_box
    c = torch.tensor(box.center, device=o.device, dtype=o.dtype)
    h = torch.tensor(box.half, device=o.device, dtype=o.dtype)
    ol = (o - c) @ rot
    dl = d @ rot
    safe = torch.where(dl.abs() < 1e-12, torch.full_like(dl, 1e-12), dl)
    t1 = (-h - ol) / safe
    t2 = (h - ol) / safe
    tmin = torch.minimum(t1, t2)
    tmax = torch.maximum(t1, t2)
    t_near, axis = tmin.max(dim=1)
    t_far = tmax.min(dim=1).values
    hit = (t_near <= t_far) & (t_near > EPS)
    t = torch.where(hit, t_near, _inf(o))
    sign = -torch.sign(torch.gather(safe, 1, axis[:, None]))
    n_local = torch.zeros_like(o)
    n_local.scatter_(1, axis[:, None], sign)
    local = ol + torch.where(hit, t_near, torch.zeros_like(t_near))[:, None] * dl
    return t, n_local @ rot.T, local


def intersect_sphere(o: Tensor, d: Tensor, center: Tensor, radius: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Ray-sphere. ``center`` (3,) or (N, 3), ``radius`` () or (N,) (radius 0 never hits).

    Returns t (N,), world normal (N, 3), hit point relative to the centre (N, 3)."""
    oc = o - center
    a = (d * d).sum(1)
    b = (oc * d).sum(1)
    cc = (oc * oc).sum(1) - radius * radius
    disc = b * b - a * cc
    sq = disc.clamp_min(0).sqrt()
    t0 = (-b - sq) / a
    t1 = (-b + sq) / a
    t_hit = torch.where(t0 > EPS, t0, t1)
    hit = (disc > 0) & (t_hit > EPS) & (radius > 0)
    t = torch.where(hit, t_hit, _inf(o))
    local = oc + torch.where(hit, t_hit, torch.zeros_like(t_hit))[:, None] * d
    r = torch.as_tensor(radius, device=o.device, dtype=o.dtype).clamp_min(1e-9)
    normal = local / (r[..., None] if r.dim() else r)
    normal = torch.where(((normal * d).sum(1) > 0)[:, None], -normal, normal)
    return t, normal, local


def intersect_cylinder(o: Tensor, d: Tensor, cyl: Cylinder) -> tuple[Tensor, Tensor, Tensor]:
    """Vertical capped cylinder. Returns t (N,), world normal (N, 3), hit relative to the bottom centre (N, 3)."""
    base = torch.tensor((*cyl.center_xy, cyl.z0), device=o.device, dtype=o.dtype)
    oc = o - base
    height = cyl.z1 - cyl.z0
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = oc[:, 0] * d[:, 0] + oc[:, 1] * d[:, 1]
    cc = oc[:, 0] ** 2 + oc[:, 1] ** 2 - cyl.radius**2
    disc = b * b - a * cc
    sq = disc.clamp_min(0).sqrt()
    a_safe = a.clamp_min(1e-12)
    t_side = (-b - sq) / a_safe
    z_side = oc[:, 2] + t_side * d[:, 2]
    side_ok = (disc > 0) & (t_side > EPS) & (z_side >= 0) & (z_side <= height)
    t = torch.where(side_ok, t_side, _inf(o))
    normal = torch.zeros_like(o)
    p_side = oc + t_side.nan_to_num(0.0)[:, None] * d
    normal[:, :2] = p_side[:, :2] / cyl.radius
    dz = torch.where(d[:, 2].abs() < 1e-12, torch.full_like(d[:, 2], 1e-12), d[:, 2])
    for z_cap, nz in ((height, 1.0), (0.0, -1.0)):
        t_cap = (z_cap - oc[:, 2]) / dz
        p = oc + t_cap[:, None] * d
        cap_ok = (t_cap > EPS) & (p[:, 0] ** 2 + p[:, 1] ** 2 <= cyl.radius**2) & (t_cap < t)
        t = torch.where(cap_ok, t_cap, t)
        cap_n = torch.tensor((0.0, 0.0, nz), device=o.device, dtype=o.dtype).expand_as(normal)
        normal = torch.where(cap_ok[:, None], cap_n, normal)
    hit = torch.isfinite(t)
    local = oc + torch.where(hit, t, torch.zeros_like(t))[:, None] * d
    normal = torch.where(((normal * d).sum(1) > 0)[:, None], -normal, normal)
    return t, normal, local


def bounding_sphere(prim: Primitive) -> tuple[tuple[float, float, float], float]:
    """A sphere (centre, radius) enclosing the primitive, for culling."""
    if isinstance(prim, Box):
        return prim.center, math.sqrt(sum(h * h for h in prim.half)) + 1e-3
    if isinstance(prim, Cylinder):
        half = (prim.z1 - prim.z0) / 2
        return (*prim.center_xy, prim.z0 + half), math.hypot(prim.radius, half) + 1e-3
    if isinstance(prim, Sphere):
        return prim.center, prim.radius + 1e-3
    raise TypeError(f"unknown primitive {prim!r}")


def _candidates(o: Tensor, d: Tensor, prim: Primitive, t_max: Tensor) -> Tensor:
    """Indices of rays that may hit ``prim`` before ``t_max`` (bounding-sphere test). Shape: -> (M,)."""
    c, r = bounding_sphere(prim)
    oc = torch.tensor(c, device=o.device, dtype=o.dtype) - o
    a = (d * d).sum(1)
    b = (oc * d).sum(1)
    cc = (oc * oc).sum(1)
    disc = b * b - a * (cc - r * r)  # >= 0 where the line passes within r of the centre
    sq = disc.clamp_min(0).sqrt()
    t_enter = (b - sq) / a
    t_exit = (b + sq) / a
    return ((disc >= 0) & (t_exit > 0) & (t_enter < t_max)).nonzero()[:, 0]


def _intersect_exact(o: Tensor, d: Tensor, prim: Primitive) -> tuple[Tensor, Tensor, Tensor]:
    if isinstance(prim, Box):
        return intersect_box(o, d, prim)
    if isinstance(prim, Cylinder):
        return intersect_cylinder(o, d, prim)
    if isinstance(prim, Sphere):
        c = torch.tensor(prim.center, device=o.device, dtype=o.dtype)
        return intersect_sphere(o, d, c, torch.tensor(prim.radius, device=o.device, dtype=o.dtype))
    raise TypeError(f"unknown primitive {prim!r}")


def _intersect(o: Tensor, d: Tensor, prim: Primitive, t_max: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Exact intersection on the rays that pass the culling test: (indices (M,), t, normal, local)."""
    idx = _candidates(o, d, prim, t_max)
    t, n, loc = _intersect_exact(o[idx], d[idx], prim)
    return idx, t, n, loc


def cast(o: Tensor, d: Tensor, prims: tuple[Primitive, ...], occluder: tuple[Tensor, Tensor] | None = None) -> Hit:
    """Nearest hit of rays starting inside the room. ``occluder`` is per-ray (centre (N, 3), radius (N,))."""
    t, face, normal = room_exit(o, d)
    prim_id = face
    local = o + t[:, None] * d
    for i, prim in enumerate(prims):
        idx, ti, ni, li = _intersect(o, d, prim, t)
        closer = ti < t[idx]
        sel = idx[closer]
        t[sel] = ti[closer]
        normal[sel] = ni[closer]
        local[sel] = li[closer]
        prim_id[sel] = 6 + i
    if occluder is not None:
        ti, ni, li = intersect_sphere(o, d, occluder[0], occluder[1])
        closer = ti < t
        t = torch.where(closer, ti, t)
        normal = torch.where(closer[:, None], ni, normal)
        local = torch.where(closer[:, None], li, local)
        prim_id = torch.where(closer, torch.full_like(prim_id, -1), prim_id)
    return Hit(t=t, normal=normal, prim=prim_id, local=local)


def occluded(o: Tensor, d: Tensor, prims: tuple[Primitive, ...]) -> Tensor:
    """(N,) bool: does any layout primitive block the segment o + t d, t in (EPS, 1)?"""
    blocked = torch.zeros(o.shape[0], dtype=torch.bool, device=o.device)
    one = torch.ones_like(o[:, 0])
    for prim in prims:
        idx, t, _, _ = _intersect(o, d, prim, one)
        blocked[idx[t < 1.0]] = True
    return blocked
