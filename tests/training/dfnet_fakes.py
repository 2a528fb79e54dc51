"""A tiny on-disk 7-Scenes-layout scene of a textured floor, and an analytic renderer of it (APR frame)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image
from torch import Tensor

from dfnet.data.normalization import Normalization
from dfnet.geometry import camera_rays, pixel_grid

HW = (32, 48)
K = (40.0, 40.0, 24.0, 16.0)


def texture(xy: Tensor) -> Tensor:
    """RGB in [0, 1] on the plane z = 0. (..., 2) -> (..., 3)."""
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack(
        [
            0.5 + 0.4 * torch.sin(3.1 * x + 0.3) * torch.cos(2.7 * y),
            0.5 + 0.4 * torch.cos(2.3 * x - 3.2 * y),
            0.5 + 0.4 * torch.sin(1.9 * x + 2.9 * y + 1.0),
        ],
        dim=-1,
    )


class FloorRenderer:
    """Renders the textured plane z = 0 seen from above (APR frame, OpenGL axes); ``gain`` mimics a domain gap."""

    def __init__(self, gain: float = 0.9):
        self.gain = gain
        self.normalization = Normalization.identity(near=0.1, far=5.0)
        self.calls = 0

    def render(self, world_from_cam_apr: Tensor, intrinsics: Tensor, hw, hist: Tensor) -> Tensor:
        self.calls += 1
        h, w = hw
        px = pixel_grid(h, w, dtype=world_from_cam_apr.dtype, device=world_from_cam_apr.device)
        o, d = camera_rays(world_from_cam_apr, intrinsics.to(world_from_cam_apr.dtype), px, convention="opengl")
        t = -o[..., 2] / d[..., 2]
        rgb = texture((o + t[..., None] * d)[..., :2]) * self.gain
        return rgb.reshape(-1, h, w, 3).permute(0, 3, 1, 2)


def floor_poses(n: int, seed: int) -> Tensor:
    """APR-frame cameras 2 m above the floor looking down, spread over x, y with a small yaw. (n, 3, 4)."""
    g = np.random.default_rng(seed)
    xy = g.uniform(-1.0, 1.0, size=(n, 2))
    yaw = g.uniform(-0.3, 0.3, size=n)
    c, s = np.cos(yaw), np.sin(yaw)
    p = np.zeros((n, 3, 4))
    p[:, 0, 0], p[:, 0, 1], p[:, 1, 0], p[:, 1, 1], p[:, 2, 2] = c, -s, s, c, 1.0
    p[:, :2, 3], p[:, 2, 3] = xy, 2.0
    return torch.from_numpy(p)


def make_floor_scene(root: Path, n_train: int = 16, n_test: int = 6) -> Path:
    """Write seq-01 (train) and seq-02 (test) with PNGs, raw (OpenCV) pose files, K and split files."""
    r = FloorRenderer(gain=1.0)
    norm = r.normalization
    k = torch.tensor([K], dtype=torch.float64)
    for seq, n, seed in ((1, n_train, 0), (2, n_test, 1)):
        d = root / f"seq-{seq:02d}"
        d.mkdir(parents=True)
        apr = floor_poses(n, seed)
        raw = norm.raw_from_apr(apr)
        img = r.render(apr, k.expand(n, 4), HW, torch.zeros(n, 10))
        for i in range(n):
            arr = (img[i].permute(1, 2, 0).clamp(0, 1).numpy() * 255).round().astype(np.uint8)
            Image.fromarray(arr).save(d / f"frame-{i:06d}.color.png")
            m = np.eye(4)
            m[:3] = raw[i].numpy()
            np.savetxt(d / f"frame-{i:06d}.pose.txt", m)
    (root / "TrainSplit.txt").write_text("sequence1\n")
    (root / "TestSplit.txt").write_text("sequence2\n")
    (root / "camera-intrinsics.txt").write_text(f"{K[0]} 0 {K[2]}\n0 {K[1]} {K[3]}\n0 0 1\n")
    return root
