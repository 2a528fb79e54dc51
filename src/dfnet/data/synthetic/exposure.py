"""Per-frame auto-exposure and transient occluders (numpy, deterministic from a ``Generator``).

Exposure: a frame's stored colour is ``clip(gain * linear, 0, 1) ** (1 / gamma)``, quantised to 8 bits.
``log2(gain)`` follows a smooth random curve over the sequence, rescaled to span exactly
``[-stops/2, +stops/2]`` around ``BASE_LOG2_GAIN``; gamma likewise spans its range. The test and
unlabeled sequences use wider ranges than the training sequence, so some of their frames are darker
and some brighter than any training frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BASE_LOG2_GAIN = 0.5
"""Mean exposure, stops above 1 (the linear render has a mean around 0.25)."""


@dataclass(frozen=True)
class ExposureRange:
    stops: float
    """Peak-to-peak span of log2(gain) over the sequence, stops."""
    gamma: tuple[float, float]
    """Smallest and largest display gamma."""


TRAIN_EXPOSURE = ExposureRange(stops=1.0, gamma=(2.0, 2.4))
"""Training frames: one stop of gain variation, gamma 2.0-2.4."""
TEST_EXPOSURE = ExposureRange(stops=2.0, gamma=(1.8, 2.6))
"""Test and unlabeled frames: two stops, gamma 1.8-2.6 (half outside the training range)."""


def _smooth_curve(n: int, rng: np.random.Generator, cycles: int = 4) -> np.ndarray:
    """A smooth random curve over n frames, rescaled to span exactly [-1, 1]."""
    t = np.arange(n) / max(n, 1)
    curve = np.zeros(n)
    for k in range(1, cycles + 1):
        curve += rng.normal() / k * np.sin(2 * math.pi * k * t + rng.uniform(0, 2 * math.pi))
    if n < 2 or np.ptp(curve) < 1e-12:
        return np.linspace(-1.0, 1.0, n)
    return 2 * (curve - curve.min()) / np.ptp(curve) - 1


def exposure_schedule(n: int, spec: ExposureRange, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (gain (n,), gamma (n,))."""
    log2_gain = BASE_LOG2_GAIN + 0.5 * spec.stops * _smooth_curve(n, rng)
    lo, hi = spec.gamma
    gamma = (lo + hi) / 2 + (hi - lo) / 2 * _smooth_curve(n, rng)
    return 2.0**log2_gain, gamma


def apply_exposure(linear: np.ndarray, gain: float, gamma: float) -> np.ndarray:
    """8-bit colour from linear radiance. Shape: (H, W, 3) float -> (H, W, 3) uint8."""
    out = np.clip(linear * gain, 0.0, 1.0) ** (1.0 / gamma)
    return np.round(out * 255.0).astype(np.uint8)


@dataclass(frozen=True)
class Transients:
    flags: np.ndarray
    """(n,) bool: frames with a transient occluder."""
    offset_cam: np.ndarray
    """(n, 3) occluder centre in the camera frame (OpenCV axes), metres (zeros where absent)."""
    radius: np.ndarray
    """(n,) occluder radius, metres (0 where absent)."""
    hue: np.ndarray
    """(n,) occluder hue in [0, 1)."""


def draw_transients(n: int, fraction: float, rng: np.random.Generator) -> Transients:
    """Pick ``round(fraction * n)`` frames and a sphere near the camera for each (0.35-0.9 m ahead, off-centre)."""
    flags = np.zeros(n, dtype=bool)
    flags[rng.permutation(n)[: int(round(fraction * n))]] = True
    depth = rng.uniform(0.35, 0.9, size=n)
    side = rng.uniform(-0.35, 0.35, size=(n, 2)) * depth[:, None]
    offset = np.concatenate([side, depth[:, None]], axis=1)
    radius = rng.uniform(0.08, 0.2, size=n) * (0.6 + 0.4 * depth)
    hue = rng.uniform(0.0, 1.0, size=n)
    return Transients(
        flags=flags, offset_cam=np.where(flags[:, None], offset, 0.0), radius=np.where(flags, radius, 0.0), hue=hue
    )
