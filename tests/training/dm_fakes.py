"""Analytic stand-ins for the direct-matching tests: a textured-plane renderer and a fixed-conv feature model."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from dfnet.geometry import camera_rays, pixel_grid


def texture(xy: Tensor) -> Tensor:
    """Smooth RGB texture on the plane z = 0. (..., 2) -> (..., 3) in [0, 1]."""
    x, y = xy[..., 0], xy[..., 1]
    r = 0.5 + 0.4 * torch.sin(2.1 * x + 0.3) * torch.cos(1.7 * y)
    g = 0.5 + 0.4 * torch.cos(1.3 * x - 2.2 * y)
    b = 0.5 + 0.4 * torch.sin(0.9 * x + 1.9 * y + 1.0)
    return torch.stack([r, g, b], dim=-1)


class PlaneRenderer:
    """Renders the textured plane z = 0 (APR frame, OpenGL camera axes); differentiable in the pose.

    ``gain`` scales the colours, to mimic an exposure change that the histogram would explain.
    """

    def __init__(self, gain: float = 1.0):
        self.gain = gain
        self.calls = 0

    def render(self, world_from_cam_apr: Tensor, intrinsics: Tensor, hw, hist: Tensor) -> Tensor:
        self.calls += 1
        h, w = hw
        px = pixel_grid(h, w, dtype=world_from_cam_apr.dtype, device=world_from_cam_apr.device)
        o, d = camera_rays(world_from_cam_apr, intrinsics, px, convention="opengl")
        t = -o[..., 2] / d[..., 2]
        p = o + t[..., None] * d
        rgb = texture(p[..., :2]) * self.gain
        return rgb.reshape(-1, h, w, 3).permute(0, 3, 1, 2)

    @torch.no_grad()
    def median_depth(self, world_from_cam_apr: Tensor, intrinsics: Tensor, hw, hist: Tensor) -> Tensor:
        """Depth of the plane along each camera's optical axis (the median over pixels of a plane is close)."""
        view = -world_from_cam_apr[:, :3, 2]  # OpenGL: the camera looks along its -z axis
        return -world_from_cam_apr[:, 2, 3] / view[:, 2]


@dataclass
class FakeOutput:
    pose: Tensor
    features: list[Tensor]


class ConvFeatures(nn.Module):
    """A fixed random conv feature extractor with the DFNet call signature ``(images, levels) -> output``."""

    def __init__(self, channels: int = 8, seed: int = 0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.conv = nn.Conv2d(3, channels, 5, padding=2)
        with torch.no_grad():
            self.conv.weight.copy_(torch.randn(self.conv.weight.shape, generator=g) * 0.2)
            self.conv.bias.zero_()
        self.bn = nn.BatchNorm2d(channels)

    def forward(self, images: Tensor, levels=(0,)) -> FakeOutput:
        f = self.bn(self.conv(images - 0.5))
        pose = torch.zeros(images.shape[0], 12, dtype=images.dtype, device=images.device)
        return FakeOutput(pose=pose, features=[f for _ in levels])


def look_down(x: float, y: float, z: float, dtype=torch.float64) -> Tensor:
    """Camera at (x, y, z) looking straight down at the plane (OpenGL axes: camera -z is world -z). (3, 4)."""
    return torch.tensor([[1.0, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z]], dtype=dtype)
