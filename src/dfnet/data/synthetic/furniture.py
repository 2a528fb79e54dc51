"""Procedural textures of the furniture (see :mod:`dfnet.data.synthetic.surfaces` for the contract).

``s.local`` is the hit point in the primitive's own frame; box faces are told apart by the local
normal, which is the world normal turned back by the box's yaw.
"""

from __future__ import annotations

import torch
from torch import Tensor

from dfnet.data.synthetic.noise import grooves, hsv_to_rgb, mix, rect, rgb, smoothstep
from dfnet.data.synthetic.surfaces import Shaded, Surf, _mosaic, _wood, _zeros


def _face_uv(s: Surf) -> tuple[Tensor, Tensor]:
    """Planar coordinates on a box face (or a cylinder cap): the two local axes the face spans."""
    lx, ly, lz = s.local.unbind(1)
    n = s.n.abs()
    vertical = n[:, 2] > 0.5
    u = torch.where(vertical, lx, torch.where(n[:, 0] > n[:, 1], ly, lx))
    v = torch.where(vertical, ly, lz)
    return u, v


def _triplanar(s: Surf, k: int, scale: float, octaves: int = 3) -> Tensor:
    """Noise on a curved surface: three planar fbm blended by the normal. Returns (N,) in ~[0, 1]."""
    x, y, z = s.local.unbind(1)
    w = s.n.abs() ** 2
    w = w / w.sum(1, keepdim=True)
    b = s.bank
    return (
        w[:, 0] * b.fbm(y, z, k, octaves, scale)
        + w[:, 1] * b.fbm(x, z, k + 1, octaves, scale)
        + w[:, 2] * b.fbm(x, y, k + 2, octaves, scale)
    )


def cabinet(s: Surf) -> Shaded:
    u, v = _face_uv(s)
    col = _wood(s, u, v, (0.3, 0.17, 0.09), 21)
    front = s.n[:, 1] < -0.5
    lx, lz = s.local[:, 0], s.local[:, 2]
    seams = (grooves(lx + 0.75, 0.5, 0.01) + grooves(lz + 0.42, 0.28, 0.01)).clamp(0, 1)
    knobs = 1 - smoothstep(
        0.015, 0.02, torch.hypot(torch.remainder(lx + 0.75, 0.5) - 0.25, torch.remainder(lz + 0.42, 0.28) - 0.2)
    )
    col = col * (1 - 0.55 * seams * front)[:, None]
    return mix(col, rgb((0.75, 0.65, 0.35), s.p).expand_as(col), knobs * front), _zeros(s)


def screen(s: Surf) -> Shaded:
    """A television showing a colourful still picture (emissive)."""
    lx, lz = s.local[:, 0], s.local[:, 2]
    front = (s.n[:, 1] < -0.5).float()
    picture = rect(lx, lz, -0.44, 0.44, -0.24, 0.24) * front
    col = rgb((0.03, 0.03, 0.035), s.p).expand(lx.shape[0], 3)
    img = _mosaic(s, lx * 1.3 + 5.0, lz * 1.3, 0.12, 22)
    glow = s.bank.fbm(lx, lz, 23, octaves=2, scale=3.0)
    img = img * (0.6 + 0.8 * glow)[:, None]
    return col * (1 - picture)[:, None], img * (0.8 * picture)[:, None]


def dark_plastic(s: Surf) -> Shaded:
    return rgb((0.05, 0.05, 0.05), s.p) * (0.9 + 0.2 * _triplanar(s, 24, 10.0, 2))[:, None], _zeros(s)


def bookshelf(s: Surf) -> Shaded:
    """A wooden case; its front shows shelves of books with random widths, heights and colours."""
    u, v = _face_uv(s)
    case = _wood(s, v, u, (0.38, 0.24, 0.12), 25)
    front = (s.n[:, 0] > 0.5).float()
    ly, lz = s.local[:, 1], s.local[:, 2] + 0.95
    shelf_row = torch.floor(lz / 0.38)
    in_row = lz - shelf_row * 0.38
    b = s.bank
    slot = torch.floor((ly + 0.55) / 0.045 + 3.0 * b.cell(shelf_row, shelf_row, 26))
    hue = b.cell(slot, shelf_row, 27)
    height = 0.22 + 0.1 * b.cell(slot, shelf_row, 28)
    book = hsv_to_rgb(hue, 0.35 + 0.5 * b.cell(slot, shelf_row, 29), 0.2 + 0.5 * b.cell(slot, shelf_row, 30))
    label = rect(in_row, in_row, 0.1, 0.14, -1.0, 2.0) * (b.cell(slot, shelf_row, 31) > 0.5).float()
    book = mix(book, rgb((0.75, 0.7, 0.5), s.p).expand_as(book), label)
    gap = grooves(ly + 0.55 + 0.045 * 3.0 * b.cell(shelf_row, shelf_row, 26), 0.045, 0.004)
    book = book * (1 - 0.7 * gap)[:, None]
    inside = rect(ly, in_row, -0.5, 0.5, 0.03, 0.38) * (lz < 1.85).float()
    is_book = inside * (1 - smoothstep(height - 0.005, height + 0.005, in_row - 0.03))
    back = rgb((0.12, 0.07, 0.04), s.p).expand_as(book)
    face = mix(case, back, inside)
    face = mix(face, book, is_book)
    return mix(case, face, front), _zeros(s)


def sofa(s: Surf) -> Shaded:
    u, v = _face_uv(s)
    weave = 0.85 + 0.25 * s.bank.fbm(u, v, 32, octaves=3, scale=5.0) + 0.05 * s.bank.noise(u * 30, v * 30, 33)
    seams = (grooves(s.local[:, 1] + 0.95, 0.633, 0.01)).clamp(0, 1)
    col = rgb((0.1, 0.3, 0.32), s.p) * weave[:, None]
    return col * (1 - 0.5 * seams)[:, None], _zeros(s)


def pot(s: Surf) -> Shaded:
    z = s.local[:, 2]
    bands = grooves(z, 0.14, 0.02)
    col = rgb((0.55, 0.25, 0.12), s.p) * (0.8 + 0.3 * _triplanar(s, 34, 6.0))[:, None]
    return mix(col, rgb((0.25, 0.1, 0.05), s.p).expand_as(col), bands), _zeros(s)


def foliage(s: Surf) -> Shaded:
    leaf = _triplanar(s, 35, 5.0, 3)
    n = leaf.shape[0]
    col = mix(
        rgb((0.04, 0.12, 0.03), s.p).expand(n, 3), rgb((0.2, 0.42, 0.1), s.p).expand(n, 3), smoothstep(0.35, 0.65, leaf)
    )
    return col, _zeros(s)


def bin_(s: Surf) -> Shaded:
    ang = torch.atan2(s.local[:, 1], s.local[:, 0])
    ribs = 0.5 + 0.5 * torch.cos(ang * 24)
    col = rgb((0.35, 0.37, 0.4), s.p) * (0.75 + 0.25 * ribs + 0.1 * _triplanar(s, 36, 8.0, 2))[:, None]
    r = torch.hypot(s.local[:, 0], s.local[:, 1])
    inside = (s.n[:, 2] > 0.5).float() * (1 - smoothstep(0.15, 0.155, r))  # the open top: a dark interior
    return mix(col, rgb((0.06, 0.06, 0.07), s.p).expand_as(col), inside), _zeros(s)


def pillar(s: Surf) -> Shaded:
    col = rgb((0.7, 0.68, 0.64), s.p) * (0.85 + 0.25 * _triplanar(s, 37, 1.5, 3))[:, None]
    band = rect(s.local[:, 2], s.local[:, 2], 1.0, 1.2, -1, 1) + (1 - smoothstep(0.1, 0.11, s.local[:, 2]))
    return mix(col, rgb((0.25, 0.2, 0.18), s.p).expand_as(col), band.clamp(0, 1)), _zeros(s)


def globe(s: Surf) -> Shaded:
    land = smoothstep(0.5, 0.53, _triplanar(s, 38, 4.0, 3))
    lat = s.local[:, 2] / 0.16
    n = lat.shape[0]
    col = mix(rgb((0.05, 0.15, 0.45), s.p).expand(n, 3), rgb((0.35, 0.45, 0.15), s.p).expand(n, 3), land)
    ice = smoothstep(0.85, 0.88, lat.abs())
    return mix(col, rgb((0.85, 0.85, 0.85), s.p).expand(n, 3), ice), _zeros(s)


def crate(s: Surf) -> Shaded:
    u, v = _face_uv(s)
    col = _wood(s, u, v, (0.6, 0.45, 0.25), 39)
    boards = grooves(v + 0.2, 0.1, 0.008)
    edges = 1 - rect(u, v, -0.19, 0.19, -0.17, 0.17, soft=0.004) * (s.n[:, 2].abs() < 0.5).float()
    return col * (1 - 0.5 * boards - 0.3 * edges).clamp(0.2, 1)[:, None], _zeros(s)


def table_top(s: Surf) -> Shaded:
    return _wood(s, s.local[:, 0], s.local[:, 1], (0.55, 0.38, 0.2), 40), _zeros(s)


def table_leg(s: Surf) -> Shaded:
    return _wood(s, s.local[:, 2], s.local[:, 0] + s.local[:, 1], (0.2, 0.12, 0.06), 41), _zeros(s)


FURNITURE = {
    "cabinet": cabinet,
    "screen": screen,
    "dark_plastic": dark_plastic,
    "bookshelf": bookshelf,
    "sofa": sofa,
    "pot": pot,
    "foliage": foliage,
    "bin": bin_,
    "pillar": pillar,
    "globe": globe,
    "crate": crate,
    "table_top": table_top,
    "table_leg": table_leg,
}
"""Texture function of each furniture material name used in :func:`layout.default_layout`."""
