"""Procedural textures of the room's faces: walls, floor and ceiling.

Each function maps surface points to a linear albedo (N, 3) and an emission (N, 3) (lamps, window,
screen). Colours are functions of the 3-D point only, so every view sees the same colours.
Detail spans several scales: room-scale paint variation (~1 m), panels and furniture features
(10-50 cm), pattern elements (3-10 cm) and a faint fine grain (~1 cm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from dfnet.data.synthetic.layout import LIGHTS
from dfnet.data.synthetic.noise import NoiseBank, grooves, hsv_to_rgb, mix, rect, rgb, smoothstep


@dataclass(frozen=True)
class Surf:
    p: Tensor
    """(N, 3) world hit points."""
    local: Tensor
    """(N, 3) hit points in the primitive's frame."""
    n: Tensor
    """(N, 3) world normals."""
    bank: NoiseBank
    """Noise tables of this scene's seed."""

    def take(self, idx: Tensor) -> Surf:
        """The points at ``idx``."""
        return Surf(p=self.p[idx], local=self.local[idx], n=self.n[idx], bank=self.bank)


Shaded = tuple[Tensor, Tensor]


def _zeros(s: Surf) -> Tensor:
    return torch.zeros_like(s.p)


def _paint(s: Surf, u: Tensor, v: Tensor, base: tuple[float, float, float], k: int) -> Tensor:
    b = s.bank
    low = b.fbm(u, v, k, octaves=3, scale=0.8)
    fine = b.noise(u * 25, v * 25, k + 1)
    shade = 0.82 + 0.3 * low + 0.06 * fine
    return rgb(base, s.p) * shade[:, None]


def _baseboard(s: Surf, u: Tensor, col: Tensor) -> Tensor:
    z = s.p[:, 2]
    board = 1 - smoothstep(0.11, 0.12, z)
    edge = 1 - smoothstep(0.004, 0.012, (z - 0.1).abs())
    white = rgb((0.75, 0.73, 0.68), s.p) * (1 - 0.35 * edge)[:, None]
    return mix(col, white, board)


def _mosaic(s: Surf, u: Tensor, v: Tensor, cell: float, k: int) -> Tensor:
    """A poster of coloured tiles with a smooth shade inside each tile."""
    iu, iv = torch.floor(u / cell), torch.floor(v / cell)
    b = s.bank
    hue = b.cell(iu, iv, k)
    sat = 0.45 + 0.5 * b.cell(iu, iv, k + 1)
    val = 0.25 + 0.6 * b.cell(iu, iv, k + 2)
    shade = 0.8 + 0.4 * b.noise(u * 8, v * 8, k + 3)
    col = hsv_to_rgb(hue, sat, (val * shade).clamp(0, 1))
    seam = grooves(u, cell, 0.008) + grooves(v, cell, 0.008)
    return col * (1 - 0.6 * seam.clamp(0, 1))[:, None]


def _in_region(s: Surf, col: Tensor, u: Tensor, v: Tensor, box: tuple[float, ...], fn) -> Tensor:
    """``col`` with ``fn(surf, u, v, col) -> col`` applied only to the points whose (u, v) is in ``box``
    (u0, u1, v0, v1) widened by 2 cm; ``fn`` must leave points outside ``box`` unchanged."""
    u0, u1, v0, v1 = box
    m = 0.02
    idx = ((u > u0 - m) & (u < u1 + m) & (v > v0 - m) & (v < v1 + m)).nonzero()[:, 0]
    if idx.numel() == 0:
        return col
    out = col.clone()
    out[idx] = fn(s.take(idx), u[idx], v[idx], col[idx])
    return out


def _framed(s: Surf, col: Tensor, u: Tensor, v: Tensor, box: tuple[float, ...], inner) -> Tensor:
    """A picture ``inner(surf, u, v) -> colour`` in a dark 4 cm frame occupying ``box`` (u0, u1, v0, v1)."""
    u0, u1, v0, v1 = box

    def paint(s: Surf, u: Tensor, v: Tensor, col: Tensor) -> Tensor:
        frame = rect(u, v, u0, u1, v0, v1)
        picture = rect(u, v, u0 + 0.04, u1 - 0.04, v0 + 0.04, v1 - 0.04)
        col = mix(col, rgb((0.08, 0.06, 0.05), s.p).expand_as(col), frame)
        return mix(col, inner(s, u, v), picture)

    return _in_region(s, col, u, v, box, paint)


def wall_west(s: Surf) -> Shaded:
    """Striped wallpaper with a small diamond motif."""
    u, v = s.p[:, 1], s.p[:, 2]
    stripe = torch.remainder(u, 0.3) < 0.15
    shade = _paint(s, u, v, (1.0, 1.0, 1.0), 0)
    col = torch.where(stripe[:, None], rgb((0.36, 0.45, 0.32), s.p), rgb((0.72, 0.68, 0.55), s.p)) * shade
    du = torch.remainder(u, 0.3) - 0.225
    dv = torch.remainder(v, 0.3) - 0.15
    diamond = 1 - smoothstep(0.035, 0.045, du.abs() + dv.abs())
    col = mix(col, rgb((0.55, 0.22, 0.16), s.p).expand_as(col), diamond * (~stripe).float())
    return _baseboard(s, u, col), _zeros(s)


def wall_east(s: Surf) -> Shaded:
    """Blue-grey paint, two mosaic posters, a panelled door."""
    u, v = s.p[:, 1], s.p[:, 2]
    col = _paint(s, u, v, (0.42, 0.48, 0.55), 2)
    col = _framed(s, col, u, v, (-0.55, 0.25, 1.25, 1.95), lambda s, u, v: _mosaic(s, u, v, 0.1, 4))
    col = _framed(s, col, u, v, (0.45, 1.05, 1.35, 1.85), lambda s, u, v: _mosaic(s, u + 3.0, v, 0.15, 8))
    col = _baseboard(s, u, col)
    return _in_region(s, col, u, v, (-1.85, -1.0, -0.1, 2.05), _door), _zeros(s)


def _door(s: Surf, u: Tensor, v: Tensor, col: Tensor) -> Tensor:
    door = rect(u, v, -1.85, -1.0, -0.1, 2.05)
    wood = _wood(s, v, u, (0.45, 0.28, 0.15), 5)
    panel = rect(u, v, -1.75, -1.1, 1.1, 1.95) + rect(u, v, -1.75, -1.1, 0.15, 0.95)
    rim = panel - rect(u, v, -1.72, -1.13, 1.13, 1.92) - rect(u, v, -1.72, -1.13, 0.18, 0.92)
    wood = wood * (1 - 0.35 * rim.clamp(0, 1))[:, None]
    knob = 1 - smoothstep(0.025, 0.032, torch.hypot(u + 1.1 - 0.03, v - 1.0))
    wood = mix(wood, rgb((0.7, 0.6, 0.3), s.p).expand_as(wood), knob)
    return mix(col, wood, door)


def _stone(s: Surf, u: Tensor, v: Tensor) -> Tensor:
    row = torch.floor(v / 0.25)
    shifted = u + 0.25 * torch.remainder(row, 2)
    block = torch.floor(shifted / 0.5)
    b = s.bank
    tint = 0.75 + 0.35 * b.cell(block, row, 9)
    hue = b.cell(block, row, 10)
    n = u.shape[0]
    base = mix(rgb((0.55, 0.42, 0.33), s.p).expand(n, 3), rgb((0.5, 0.5, 0.47), s.p).expand(n, 3), hue)
    grain = 0.85 + 0.25 * b.fbm(u, v, 11, octaves=3, scale=6.0)
    mortar = (grooves(shifted, 0.5, 0.015) + grooves(v, 0.25, 0.015)).clamp(0, 1)
    col = base * (tint * grain)[:, None]
    return mix(col, rgb((0.7, 0.68, 0.62), s.p).expand_as(col), mortar)


def wall_south(s: Surf) -> Shaded:
    """Stone-block wall with a bright window (the sky is emissive)."""
    u, v = s.p[:, 0], s.p[:, 2]
    col = _baseboard(s, u, _stone(s, u, v))
    win = rect(u, v, -0.6, 0.8, 0.95, 2.05)
    glass = rect(u, v, -0.55, 0.75, 1.0, 2.0)
    bars = (1 - smoothstep(0.02, 0.026, (u - 0.1).abs())) + (1 - smoothstep(0.02, 0.026, (v - 1.55).abs()))
    glass = glass * (1 - bars.clamp(0, 1))
    frame = rgb((0.8, 0.8, 0.78), s.p).expand_as(col)
    col = mix(col, frame, win)
    cloud = s.bank.fbm(u, v, 12, octaves=3, scale=1.5)
    sky = mix(
        rgb((0.35, 0.55, 0.9), s.p).expand_as(col),
        rgb((0.9, 0.92, 0.95), s.p).expand_as(col),
        smoothstep(0.45, 0.7, cloud) * 0.8 + 0.2 * (2.0 - v),
    )
    col = mix(col, torch.zeros_like(col), glass)
    return col, sky * (0.8 * glass)[:, None]


def _landscape(s: Surf, u: Tensor, v: Tensor) -> Tensor:
    b = s.bank
    hill = 1.3 + 0.25 * b.fbm(u, u * 0.0, 13, octaves=3, scale=2.0)
    n = u.shape[0]
    dusk, blue = rgb((0.85, 0.55, 0.3), s.p).expand(n, 3), rgb((0.3, 0.45, 0.75), s.p).expand(n, 3)
    sky = mix(dusk, blue, smoothstep(1.3, 1.8, v))
    land = rgb((0.2, 0.35, 0.12), s.p) * (0.7 + 0.6 * b.fbm(u, v, 14, octaves=3, scale=8.0))[:, None]
    col = mix(land, sky, smoothstep(-0.01, 0.01, v - hill))
    sun = 1 - smoothstep(0.06, 0.07, torch.hypot(u - 1.35, v - 1.62))
    return mix(col, rgb((1.0, 0.9, 0.5), s.p).expand_as(col), sun)


def _clock(s: Surf, col: Tensor, u: Tensor, v: Tensor, cu: float, cv: float, radius: float) -> Tensor:
    """A round wall clock: white face, dark rim, hour ticks and two hands."""
    du, dv = u - cu, v - cv
    r = torch.hypot(du, dv)
    ang = torch.atan2(dv, du)
    n = u.shape[0]
    face = mix(col, rgb((0.8, 0.78, 0.72), s.p).expand(n, 3), 1 - smoothstep(radius - 0.005, radius, r))
    rim = smoothstep(radius - 0.025, radius - 0.018, r) * (1 - smoothstep(radius - 0.005, radius, r))
    ticks = (torch.cos(ang * 12) > 0.96).float() * smoothstep(radius * 0.7, radius * 0.75, r) * (r < radius * 0.85)
    hands = torch.zeros_like(r)
    for a, length in ((1.1, 0.5), (2.6, 0.75)):
        along = du * math.cos(a) + dv * math.sin(a)
        across = -du * math.sin(a) + dv * math.cos(a)
        hands = hands + (along > 0) * (along < radius * length) * (1 - smoothstep(0.006, 0.01, across.abs()))
    dark = (rim + ticks + hands).clamp(0, 1)
    return mix(face, rgb((0.05, 0.05, 0.06), s.p).expand(n, 3), dark)


def wall_north(s: Surf) -> Shaded:
    """Two-tone paint with a dado rail, a framed landscape painting, a clock and a small photo."""
    u, v = s.p[:, 0], s.p[:, 2]
    upper = _paint(s, u, v, (0.7, 0.6, 0.45), 15)
    lower = _paint(s, u, v, (0.45, 0.3, 0.22), 42)
    col = mix(lower, upper, smoothstep(0.895, 0.905, v))
    rail = rect(v, v, 0.88, 0.93, -1, 1, soft=0.004)
    col = mix(
        col, rgb((0.78, 0.75, 0.68), s.p).expand_as(col) * (0.85 + 0.15 * smoothstep(0.88, 0.93, v))[:, None], rail
    )
    col = _framed(s, col, u, v, (0.45, 1.65, 1.05, 1.85), _landscape)
    col = _in_region(s, col, u, v, (-0.22, 0.12, 1.83, 2.17), lambda s, u, v, c: _clock(s, c, u, v, -0.05, 2.0, 0.17))
    col = _framed(s, col, u, v, (-2.2, -1.75, 1.45, 1.95), lambda s, u, v: _mosaic(s, u * 0.7 + 7.0, v * 0.7, 0.07, 43))
    return _baseboard(s, u, col), _zeros(s)


def _wood(s: Surf, along: Tensor, across: Tensor, base: tuple[float, float, float], k: int) -> Tensor:
    b = s.bank
    streak = b.noise(along * 1.5, across * 20.0, k)
    ring = 0.5 + 0.5 * torch.sin(across * 45.0 + 6.0 * b.noise(along * 2.0, across * 4.0, k + 1))
    shade = 0.75 + 0.3 * streak + 0.12 * ring
    return rgb(base, s.p) * shade[:, None]


def floor(s: Surf) -> Shaded:
    """Wooden planks along x, with a patterned rug in the middle of the room."""
    x, y = s.p[:, 0], s.p[:, 1]
    row = torch.floor(y / 0.16)
    shifted = x + 1.1 * s.bank.cell(row, row * 0, 16)
    plank = torch.floor(shifted / 1.1)
    tint = 0.75 + 0.45 * s.bank.cell(plank, row, 17)
    col = _wood(s, shifted, y, (0.42, 0.26, 0.13), 18) * tint[:, None]
    seam = (grooves(y, 0.16, 0.008) + grooves(shifted, 1.1, 0.008)).clamp(0, 1)
    col = col * (1 - 0.6 * seam)[:, None]
    return _in_region(s, col, x, y, (-1.3, 0.7, -0.8, 0.9), _rug), _zeros(s)


def _rug(s: Surf, x: Tensor, y: Tensor, col: Tensor) -> Tensor:
    rug = rect(x, y, -1.3, 0.7, -0.8, 0.9, soft=0.01)
    rx, ry = x + 0.3, y - 0.05
    border = rug - rect(x, y, -1.18, 0.58, -0.68, 0.78, soft=0.008)
    lattice = torch.remainder(rx + ry, 0.28), torch.remainder(rx - ry, 0.28)
    diamonds = ((lattice[0] < 0.14) ^ (lattice[1] < 0.14)).float()
    red = rgb((0.45, 0.08, 0.07), s.p).expand_as(col)
    cream = rgb((0.7, 0.6, 0.42), s.p).expand_as(col)
    rug_col = mix(red, cream * 0.8, diamonds * 0.55)
    rug_col = mix(rug_col, rgb((0.1, 0.12, 0.3), s.p).expand_as(col), border.clamp(0, 1))
    rug_col = rug_col * (0.85 + 0.3 * s.bank.fbm(x, y, 19, octaves=2, scale=20.0))[:, None]
    return mix(col, rug_col, rug)


def ceiling(s: Surf) -> Shaded:
    """Off-white tiles on a 0.6 m grid and two glowing lamp panels."""
    x, y = s.p[:, 0], s.p[:, 1]
    col = _paint(s, x, y, (0.72, 0.72, 0.7), 20)
    grid = (grooves(x + 0.1, 0.6, 0.015) + grooves(y, 0.6, 0.015)).clamp(0, 1)
    col = col * (1 - 0.4 * grid)[:, None]
    glow = torch.zeros_like(x)
    for lx, ly, _, _ in LIGHTS:
        glow = glow + rect(x, y, lx - 0.3, lx + 0.3, ly - 0.2, ly + 0.2, soft=0.01)
    return col, rgb((1.0, 0.95, 0.85), s.p) * (2.0 * glow)[:, None]


ROOM_SURFACES = (wall_west, wall_east, wall_south, wall_north, floor, ceiling)
"""Texture functions of the room faces, in the order of ``layout.WALL_MATERIALS``."""
