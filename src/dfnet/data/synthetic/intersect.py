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


def _near(o: Tensor, d: Tensor, dd: Tensor, center, radius: float, t_max: Tensor) -> Tensor:
    """Indices of rays passing within ``radius`` of ``center`` somewhere in t in (0, t_max). Shape: -> (M,).

    ``dd`` is (d * d).sum(1), precomputed."""
    oc = torch.as_tensor(center, device=o.device, dtype=o.dtype) - o
    b = (oc * d).sum(1)
    disc = b * b - dd * ((oc * oc).sum(1) - radius * radius)  # >= 0 where the line passes within radius
    sq = disc.clamp_min(0).sqrt()
    return ((disc >= 0) & (b + sq > 0) & (b - sq < t_max * dd)).nonzero()[:, 0]


def _merged(a: tuple, b: tuple) -> tuple:
    """The smallest sphere holding spheres a and b, each (centre tuple, radius)."""
    (ca, ra), (cb, rb) = a, b
    dist = math.dist(ca, cb)
    if dist + rb <= ra:
        return a
    if dist + ra <= rb:
        return b
    r = (dist + ra + rb) / 2
    w = (r - ra) / dist
    return tuple(x + w * (y - x) for x, y in zip(ca, cb, strict=True)), r


def clusters(prims: tuple[Primitive, ...], max_radius: float = 1.2) -> list[tuple[tuple, float, list[int]]]:
    """Group nearby primitives under shared bounding spheres (greedy agglomeration).

    Returns [(centre, radius, member indices)]; used to cull rays cheaply."""
    groups = [(*bounding_sphere(p), [i]) for i, p in enumerate(prims)]
    while len(groups) > 1:
        best = None
        for i in range(len(groups)):
            for j in range(i + 1, len(groups)):
                c, r = _merged(groups[i][:2], groups[j][:2])
                if r <= max_radius and (best is None or r < best[0]):
                    best = (r, i, j, c)
        if best is None:
            break
        r, i, j, c = best
        merged = (c, r, groups[i][2] + groups[j][2])
        groups = [g for k, g in enumerate(groups) if k not in (i, j)] + [merged]
    return groups


def _intersect_exact(o: Tensor, d: Tensor, prim: Primitive) -> tuple[Tensor, Tensor, Tensor]:
    if isinstance(prim, Box):
        return intersect_box(o, d, prim)
    if isinstance(prim, Cylinder):
        return intersect_cylinder(o, d, prim)
    if isinstance(prim, Sphere):
        c = torch.tensor(prim.center, device=o.device, dtype=o.dtype)
        return intersect_sphere(o, d, c, torch.tensor(prim.radius, device=o.device, dtype=o.dtype))
    raise TypeError(f"unknown primitive {prim!r}")


def cast_primitives(
    o: Tensor,
    d: Tensor,
    prims: tuple[Primitive, ...],
    t: Tensor,
    normal: Tensor,
    local: Tensor,
    prim_id: Tensor,
    candidates: list[Tensor] | None = None,
) -> None:
    """Update the nearest-hit record (t, normal, local, prim_id), in place, with the layout primitives.

    ``candidates[i]`` (optional) lists the only rays that can hit primitive i (e.g. from its projected
    bounding sphere); without it rays are culled by bounding spheres of primitive clusters."""
    if candidates is not None:
        for i, j in enumerate(candidates):
            if j.numel():
                _update(o, d, prims, i, j, t, normal, local, prim_id)
        return
    dd = (d * d).sum(1)
    for centre, radius, members in clusters(prims):
        idx = _near(o, d, dd, centre, radius, t)
        if idx.numel() == 0:
            continue
        oi, di, ddi = o[idx], d[idx], dd[idx]
        for i in members:
            c, r = bounding_sphere(prims[i])
            sub = _near(oi, di, ddi, c, r, t[idx])
            if sub.numel():
                _update(o, d, prims, i, idx[sub], t, normal, local, prim_id)


def _update(o, d, prims, i: int, j: Tensor, t: Tensor, normal: Tensor, local: Tensor, prim_id: Tensor) -> None:
    ti, ni, li = _intersect_exact(o[j], d[j], prims[i])
    closer = ti < t[j]
    sel = j[closer]
    t[sel] = ti[closer]
    normal[sel] = ni[closer]
    local[sel] = li[closer]
    prim_id[sel] = 6 + i


def cast(
    o: Tensor,
    d: Tensor,
    prims: tuple[Primitive, ...],
    candidates: list[Tensor] | None = None,
    occluder: tuple[Tensor, Tensor, Tensor] | None = None,
) -> Hit:
    """Nearest hit of rays starting inside the room.

    ``candidates``: see :func:`cast_primitives`. ``occluder`` = (ray indices (M,), centres (M, 3),
    radii (M,)): a transient sphere seen only by those rays."""
    t, face, normal = room_exit(o, d)
    prim_id = face
    local = o + t[:, None] * d
    cast_primitives(o, d, prims, t, normal, local, prim_id, candidates)
    if occluder is not None and occluder[0].numel():
        j = occluder[0]
        ti, ni, li = intersect_sphere(o[j], d[j], occluder[1], occluder[2])
        closer = ti < t[j]
        sel = j[closer]
        t[sel] = ti[closer]
        normal[sel] = ni[closer]
        local[sel] = li[closer]
        prim_id[sel] = -1
    return Hit(t=t, normal=normal, prim=prim_id, local=local)


def first_primitive_hit(o: Tensor, d: Tensor, prims: tuple[Primitive, ...]) -> Tensor:
    """(N,) ray parameter of the nearest layout primitive (inf where none; the room is ignored)."""
    t = _inf(o)
    cast_primitives(o, d, prims, t, torch.zeros_like(o), torch.zeros_like(o), torch.zeros_like(t, dtype=torch.long))
    return t
