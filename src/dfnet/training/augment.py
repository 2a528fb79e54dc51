"""Photometric augmentation of training images: random exposure (gain) and tone curve (gamma).

Not in the paper or the official code (both train without augmentation); offered because an APR
otherwise learns the exposure of its training images, and query images are taken at others. The draws
for a step come from a generator seeded by (seed, step), so they do not depend on how the batch is
split over processes or on where a run was resumed.
"""

from __future__ import annotations

import torch
from torch import Tensor


def exposure_jitter(images: Tensor, log2_gain: Tensor, log2_power: Tensor) -> Tensor:
    """``clip(gain * images ** power, 0, 1)`` per image. Shape: (B, 3, H, W), (B,), (B,) -> (B, 3, H, W)."""
    gain = torch.exp2(log2_gain).to(images)[:, None, None, None]
    power = torch.exp2(log2_power).to(images)[:, None, None, None]
    return (images.clamp_min(0.0).pow(power) * gain).clamp(0.0, 1.0)


def jitter_draws(n: int, strength: float, seed: int, step: int) -> tuple[Tensor, Tensor]:
    """(log2 gain, log2 power), each (n,): uniform in [-strength, strength] and [-strength/4, strength/4]."""
    g = torch.Generator().manual_seed((int(seed) * 1_000_003 + int(step)) % (1 << 62))
    u = torch.rand(2, n, generator=g, dtype=torch.float64) * 2.0 - 1.0
    return u[0] * strength, u[1] * (strength / 4.0)
