"""The NeRF-frame box a grid field covers, from the best geometry a dataset offers.

In order of preference: sparse 3-D points (COLMAP-like formats), back-projected depth maps of some
training frames (7-Scenes layout, the synthetic scene), or the training cameras' view frusta out to
``far`` (always valid but loose: in a room the frusta reach far beyond the walls). Robust percentiles
and a margin keep outliers from inflating the box; it never exceeds the frustum box.
"""

from __future__ import annotations

import importlib
import logging

import numpy as np
import torch
from torch import Tensor

from dfnet.data.frames import Frames
from dfnet.data.scene import Scene
from dfnet.errors import DataError
from dfnet.geometry import camera_rays

log = logging.getLogger(__name__)


def _points_to_nerf(points_raw: np.ndarray, normalization) -> Tensor:
    poses = np.zeros((len(points_raw), 3, 4))
    poses[:, :, :3] = np.eye(3)
    poses[:, :, 3] = points_raw
    apr = normalization.apr_from_raw(poses)  # the right factor only touches rotations: t maps as a point
    return torch.as_tensor(np.asarray(normalization.nerf_from_apr(apr))[:, :, 3])


def frustum_box(frames: Frames, normalization) -> Tensor:
    """Box of every training camera and its frustum corners at ``far`` (NeRF frame). Shape: (2, 3)."""
    poses = normalization.nerf_from_apr(frames.world_from_cam_apr.double())
    h, w = frames.hw
    corners = torch.tensor([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]], dtype=torch.float64)
    o, d = camera_rays(poses, frames.intrinsics.double(), corners, convention="opengl")
    pts = torch.cat([o.reshape(-1, 3), (o + d * normalization.far).reshape(-1, 3)], dim=0)
    return torch.stack([pts.min(0).values, pts.max(0).values])


def depth_points(scene: Scene, indices: np.ndarray, max_frames: int = 16) -> np.ndarray | None:
    """Raw-frame 3-D points back-projected from the depth maps of up to ``max_frames`` frames (about 30 x 40
    pixels of each), or None."""
    from dfnet.data.formats.sevenscenes import read_depth_m, spread_picks
    from dfnet.data.loading import FORMATS

    if scene.format not in FORMATS:
        return None
    try:
        mod = importlib.import_module(FORMATS[scene.format])
    except ModuleNotFoundError:
        return None
    depth_path = getattr(mod, "depth_path", None)
    if depth_path is None:
        return None
    out = []
    for i in spread_picks(indices, max_frames):
        path = depth_path(scene, i)
        if not path.exists():
            continue
        try:
            full = read_depth_m(path)
        except DataError:
            continue
        stride = max(1, min(full.shape) // 30)
        d = full[::stride, ::stride]
        hh, ww = (int(v) for v in scene.image_hw[i])
        fx, fy, cx, cy = scene.intrinsics[i]
        sy, sx = hh / full.shape[0], ww / full.shape[1]
        v, u = np.mgrid[0 : d.shape[0], 0 : d.shape[1]]
        u = (u * stride + 0.5) * sx
        v = (v * stride + 0.5) * sy
        ok = (d > 0) & (d < 65.0)
        cam = np.stack([(u - cx) / fx * d, (v - cy) / fy * d, d], -1)[ok]
        pose = scene.world_from_cam_raw[i]
        out.append(cam @ pose[:, :3].T + pose[:, 3])
    return np.concatenate(out) if out else None


def scene_box(scene: Scene, frames: Frames, normalization, *, margin: float = 0.05, pct: float = 0.5) -> Tensor:
    """The grid field's box in the NeRF frame (see the module docstring). Shape: (2, 3) float32."""
    frustum = frustum_box(frames, normalization)
    pts = None
    if scene.points is not None and len(scene.points) >= 100:
        pts, source = scene.points, "sparse points"
    else:
        pts, source = depth_points(scene, frames.indices), "depth maps"
    if pts is None or len(pts) < 100:
        lo, hi, source = frustum[0], frustum[1], "camera frusta"
    else:
        p = _points_to_nerf(np.asarray(pts, dtype=np.float64), normalization)
        centres = normalization.nerf_from_apr(frames.world_from_cam_apr.double())[:, :, 3]
        lo = torch.minimum(torch.quantile(p, pct / 100, dim=0), centres.min(0).values)
        hi = torch.maximum(torch.quantile(p, 1 - pct / 100, dim=0), centres.max(0).values)
    pad = (hi - lo) * margin
    lo, hi = torch.maximum(lo - pad, frustum[0]), torch.minimum(hi + pad, frustum[1])
    log.info("grid box from %s: %s .. %s (NeRF units)", source, lo.tolist(), hi.tolist())
    return torch.stack([lo, hi]).float()
