"""Smooth procedural noise and pattern helpers (pure torch, deterministic for a given seed).

Value noise reads a random lattice table (256 x 256, periodic) with bilinear interpolation and a
quintic fade, so the result is smooth (C2) at every scale; :func:`fbm` sums octaves.
"""

from __future__ import annotations

import torch
from torch import Tensor

TABLE = 256
"""Side of the periodic random lattice."""


class NoiseBank:
    """Random lattice tables; ``bank.noise(u, v, k)`` is value noise in [0, 1] from table ``k``."""

    def __init__(self, seed: int, n_tables: int = 16, device: torch.device | str = "cpu"):
        g = torch.Generator().manual_seed(int(seed) + 7919)
        self.tables = torch.rand((n_tables, TABLE * TABLE), generator=g, dtype=torch.float32).to(device)
        self.offsets = (torch.rand((n_tables, 2), generator=g, dtype=torch.float32) * TABLE).to(device)

    def noise(self, u: Tensor, v: Tensor, k: int) -> Tensor:
        """Value noise with unit lattice spacing. Shape: u, v (N,) -> (N,) in [0, 1]."""
        table = self.tables[k % self.tables.shape[0]]
        u = u + self.offsets[k % self.tables.shape[0], 0]
        v = v + self.offsets[k % self.tables.shape[0], 1]
        iu = torch.floor(u)
        iv = torch.floor(v)
        fu = u - iu
        fv = v - iv
        iu = iu.long() % TABLE
        iv = iv.long() % TABLE
        iu1 = (iu + 1) % TABLE
        iv1 = (iv + 1) % TABLE
        a = table[iv * TABLE + iu]
        b = table[iv * TABLE + iu1]
        c = table[iv1 * TABLE + iu]
        d = table[iv1 * TABLE + iu1]
        wu = fade(fu)
        wv = fade(fv)
        return torch.lerp(torch.lerp(a, b, wu), torch.lerp(c, d, wu), wv)

    def fbm(self, u: Tensor, v: Tensor, k: int, octaves: int = 3, scale: float = 1.0) -> Tensor:
        """Fractal sum of ``octaves`` octaves (lacunarity 2, gain 0.5) at base frequency ``scale`` per metre.

        Shape: (N,) -> (N,) roughly in [0, 1], mean 0.5."""
        total = torch.zeros_like(u)
        amp, norm, f = 1.0, 0.0, scale
        for o in range(octaves):
            total = total + amp * self.noise(u * f, v * f, k + 3 * o)
            norm += amp
            amp *= 0.5
            f *= 2.0
        return total / norm

    def cell(self, iu: Tensor, iv: Tensor, k: int) -> Tensor:
        """A random number in [0, 1) per integer cell (iu, iv). Shape: (N,) -> (N,)."""
        table = self.tables[k % self.tables.shape[0]]
        return table[(iv.long() % TABLE) * TABLE + iu.long() % TABLE]


def fade(x: Tensor) -> Tensor:
    """Quintic smooth step 6x^5 - 15x^4 + 10x^3 on [0, 1]."""
    return x * x * x * (x * (x * 6.0 - 15.0) + 10.0)


def smoothstep(e0: float, e1: float, x: Tensor) -> Tensor:
    """Hermite step from 0 at e0 to 1 at e1."""
    t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def grooves(x: Tensor, period: float, width: float, soft: float = 0.006) -> Tensor:
    """1 on thin lines every ``period`` metres (each ``width`` wide, soft edges), else 0."""
    r = torch.remainder(x, period)
    dist = torch.minimum(r, period - r)
    return 1.0 - smoothstep(width / 2, width / 2 + soft, dist)


def rect(u: Tensor, v: Tensor, u0: float, u1: float, v0: float, v1: float, soft: float = 0.006) -> Tensor:
    """Soft indicator of the rectangle [u0, u1] x [v0, v1]."""
    return (
        smoothstep(u0 - soft, u0 + soft, u)
        * (1 - smoothstep(u1 - soft, u1 + soft, u))
        * smoothstep(v0 - soft, v0 + soft, v)
        * (1 - smoothstep(v1 - soft, v1 + soft, v))
    )


def mix(a: Tensor, b: Tensor, w: Tensor) -> Tensor:
    """Blend colours (N, 3) or (3,) by weights (N,): a where w=0, b where w=1."""
    return a + (b - a) * w[:, None]


def rgb(values: tuple[float, float, float], like: Tensor) -> Tensor:
    """A constant linear colour (3,) on ``like``'s device."""
    return torch.tensor(values, device=like.device, dtype=like.dtype)


def hsv_to_rgb(h: Tensor, s: Tensor, v: Tensor) -> Tensor:
    """Vectorised HSV -> RGB, each (N,) in [0, 1] -> (N, 3)."""
    k = torch.stack([torch.remainder(5 + h * 6, 6), torch.remainder(3 + h * 6, 6), torch.remainder(1 + h * 6, 6)], 1)
    f = v[:, None] - v[:, None] * s[:, None] * torch.clamp(torch.minimum(k, 4 - k), 0, 1)
    return f
