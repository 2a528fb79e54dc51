"""Smooth hand-held-like camera paths through the room (numpy, float64).

A path is a Lissajous curve in the horizontal plane with a slow height oscillation; the camera yaws
around the room several times along it (so the training views see every wall from many places) with
small pitch and roll wobbles. Poses are camera-to-world with OpenCV axes (x right, y down, z forward)
in the world frame of :mod:`dfnet.data.synthetic.layout` (z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PathSpec:
    freq: tuple[int, int]
    """Lissajous frequencies (cycles per sequence) in x and y."""
    amp: tuple[float, float]
    """Lissajous amplitudes in x and y, metres."""
    center: tuple[float, float] = (0.0, 0.0)
    """Centre of the curve (x, y), metres."""
    height: tuple[float, float, int] = (1.45, 0.2, 3)
    """Camera height: mean, amplitude (metres), cycles per sequence."""
    turns: float = 3.0
    """Full yaw turns over the sequence (sign gives the direction)."""
    yaw_wobble_deg: float = 20.0
    """Amplitude of the yaw wobble on top of the steady turn, degrees."""
    pitch_deg: tuple[float, float] = (-12.0, 10.0)
    """Pitch mean and amplitude, degrees (negative looks down)."""
    roll_deg: float = 4.0
    """Roll amplitude, degrees."""


def look_rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """World-from-camera rotations, OpenCV axes, from angles in radians. Shape: (N,) x3 -> (N, 3, 3).

    Yaw 0 looks along +x, yaw pi/2 along +y; positive pitch looks up; roll turns about the view axis.
    """
    fwd = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=-1)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    down = np.cross(fwd, right)
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    x_cam = c * right + s * down
    y_cam = -s * right + c * down
    return np.stack([x_cam, y_cam, fwd], axis=-1)


def camera_path(n: int, spec: PathSpec, rng: np.random.Generator) -> np.ndarray:
    """``n`` camera-to-world poses (n, 4, 4) along a closed smooth path; phases drawn from ``rng``."""
    t = np.arange(n, dtype=np.float64) / n
    ph = rng.uniform(0, 2 * math.pi, size=8)
    x = spec.center[0] + spec.amp[0] * np.sin(2 * math.pi * spec.freq[0] * t + ph[0])
    y = spec.center[1] + spec.amp[1] * np.sin(2 * math.pi * spec.freq[1] * t + ph[1])
    z = spec.height[0] + spec.height[1] * np.sin(2 * math.pi * spec.height[2] * t + ph[2])
    wob = math.radians(spec.yaw_wobble_deg)
    yaw = ph[3] + 2 * math.pi * spec.turns * t + wob * np.sin(2 * math.pi * 5 * t + ph[4])
    pitch = math.radians(spec.pitch_deg[0]) + math.radians(spec.pitch_deg[1]) * np.sin(2 * math.pi * 4 * t + ph[5])
    roll = math.radians(spec.roll_deg) * np.sin(2 * math.pi * 3 * t + ph[6])
    pose = np.tile(np.eye(4), (n, 1, 1))
    pose[:, :3, :3] = look_rotation(yaw, pitch, roll)
    pose[:, :3, 3] = np.stack([x, y, z], axis=-1)
    return pose


TRAIN_PATH = PathSpec(freq=(4, 5), amp=(1.3, 0.95), turns=7.0)
"""The training sequence: a wide Lissajous covering the free floor, seven turns."""
TEST_PATH = PathSpec(freq=(3, 2), amp=(1.05, 0.75), center=(0.05, -0.05), height=(1.45, 0.15, 2), turns=-2.0,
                     yaw_wobble_deg=15.0, pitch_deg=(-12.0, 8.0), roll_deg=3.0)
"""The test sequence: another curve inside the training area, turning the other way."""
UNLABELED_PATH = PathSpec(freq=(1, 2), amp=(1.1, 0.8), center=(-0.05, 0.05), height=(1.5, 0.15, 1), turns=2.0,
                          yaw_wobble_deg=25.0, pitch_deg=(-10.0, 8.0), roll_deg=3.0)
"""The unlabeled sequence for semi-supervised fine-tuning: a third curve."""


def nearest_distances(query_N3: np.ndarray, ref_M3: np.ndarray) -> np.ndarray:
    """Distance from each query point to its nearest reference point. Shape: (N, 3), (M, 3) -> (N,)."""
    d = np.linalg.norm(query_N3[:, None, :] - ref_M3[None, :, :], axis=-1)
    return d.min(axis=1)
