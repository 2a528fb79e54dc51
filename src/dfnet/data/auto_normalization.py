"""Automatic normalisation for scenes without DFNet's alignment files.

The rule (deterministic, from the training cameras only):

1. **Average pose** ``A``: nerf_pl's ``average_poses`` over the ``train`` split (every frame when
   there is no train split): centre = mean camera centre; z = normalised mean of the z columns;
   x = normalise(mean y column x z); y = z x x. The APR frame is then ``M inv(A) P M`` (metric).
2. **Depth range** in metres along the optical axis:
   - from depth samples (depth maps, sparse points seen by train cameras, LLFF bounds) when given:
     ``near_m = 0.5 * (1st percentile)``, ``far_m = 1.1 * (99th percentile)``;
   - otherwise from the camera spread ``s`` (largest distance of a train camera from the mean
     centre): ``near_m = 0``, ``far_m = max(2 s, 1 m)``.
3. **NeRF scale**: ``pose_scale = BOX / (s + far_m)`` with ``BOX = pi``, so every camera and every
   point within ``far_m`` of a camera lies inside the cube ``[-pi, pi]^3`` of the NeRF frame (the box the
   official setups were tuned to by hand). ``move_vec = 0``, ``pose_scale2 = 1``;
   ``near = near_m * pose_scale``, ``far = far_m * pose_scale`` in NeRF units.
"""

from __future__ import annotations

import math

import numpy as np

from dfnet.data.normalization import Normalization

BOX = math.pi
"""Half-width of the NeRF-frame cube the cameras and their far range must fit in."""
MIN_FAR_M = 1.0
"""Smallest far bound in metres when there are no depth samples."""


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


def average_poses(world_from_cam: np.ndarray) -> np.ndarray:
    """nerf_pl's average pose of (N, 3, 4) camera-to-world poses -> (3, 4). See the module docstring."""
    p = np.asarray(world_from_cam, dtype=np.float64)
    centre = p[:, :, 3].mean(0)
    z = _normalize(p[:, :, 2].mean(0))
    y_ = p[:, :, 1].mean(0)
    x = _normalize(np.cross(y_, z))
    y = np.cross(z, x)
    if np.linalg.norm(x) < 0.5:  # degenerate (y parallel to z on average): fall back to identity axes
        x, y, z = np.eye(3)
    return np.stack([x, y, z, centre], axis=1)


def camera_spread(world_from_cam: np.ndarray) -> float:
    """Largest distance (metres) of a camera centre from the mean centre."""
    c = np.asarray(world_from_cam)[:, :, 3]
    return float(np.linalg.norm(c - c.mean(0), axis=1).max()) if len(c) else 0.0


def depths_of_points(world_from_cam: np.ndarray, points: np.ndarray, max_cams: int = 20) -> np.ndarray:
    """Positive depths (along each camera's optical axis, OpenCV +z) of ``points`` (P, 3) in a few cameras."""
    p = np.asarray(world_from_cam, dtype=np.float64)
    pick = p[np.linspace(0, len(p) - 1, min(max_cams, len(p))).astype(int)]
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) > 20000:
        pts = pts[:: len(pts) // 20000]
    z = np.einsum("ck,pk->cp", pick[:, :, 2], pts) - np.einsum("ck,ck->c", pick[:, :, 2], pick[:, :, 3])[:, None]
    return z[z > 0]


def auto_normalization(world_from_cam_train: np.ndarray, depth_samples_m: np.ndarray | None = None) -> Normalization:
    """The automatic :class:`Normalization` of the module docstring.

    Shape: world_from_cam_train (N, 3, 4) raw frame; depth_samples_m (D,) metres or None.
    """
    p = np.asarray(world_from_cam_train, dtype=np.float64)
    avg = average_poses(p)
    s = camera_spread(p)
    d = None if depth_samples_m is None else np.asarray(depth_samples_m, dtype=np.float64)
    if d is not None:
        d = d[np.isfinite(d) & (d > 0)]
    if d is not None and d.size:
        near_m = 0.5 * float(np.percentile(d, 1))
        far_m = 1.1 * float(np.percentile(d, 99))
    else:
        near_m, far_m = 0.0, max(2.0 * s, MIN_FAR_M)
    scale = BOX / (s + far_m)
    return Normalization(
        avg_world_from_cam=tuple(tuple(float(v) for v in row) for row in avg),
        pose_scale=scale,
        move_vec=(0.0, 0.0, 0.0),
        pose_scale2=1.0,
        near=near_m * scale,
        far=far_m * scale,
        source="auto",
    )
