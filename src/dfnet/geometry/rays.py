"""Camera rays from poses and per-frame pinhole intrinsics (differentiable in the pose)."""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor


def pixel_grid(height: int, width: int, *, pixel_offset: float = 0.5, device=None, dtype=torch.float32) -> Tensor:
    """Continuous image coordinates of every pixel, row-major. Returns (H*W, 2) as (x, y).

    ``pixel_offset=0.5`` puts each ray through the pixel centre (the project convention); ``0.0``
    reproduces the official DFNet code, which casts rays through the pixel corner.
    """
    ys, xs = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype),
        torch.arange(width, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1) + pixel_offset


def camera_rays(
    world_from_cam: Tensor,
    intrinsics: Tensor,
    pixels_xy: Tensor,
    *,
    convention: Literal["opencv", "opengl"] = "opengl",
) -> tuple[Tensor, Tensor]:
    """Ray origins and directions in the world frame.

    Directions are not normalised: their camera-frame z component is +1 (OpenCV) or -1 (OpenGL), so a
    ray parameter t is the depth along the optical axis, as in the official NeRF-H.
    Gradients flow to ``world_from_cam`` (and ``intrinsics``).

    Shape: world_from_cam (B, 3, 4); intrinsics (B, 4) as (fx, fy, cx, cy); pixels_xy (N, 2) shared
    by every camera or (B, N, 2) -> origins (B, N, 3), directions (B, N, 3).
    """
    if pixels_xy.dim() == 2:
        pixels_xy = pixels_xy.unsqueeze(0).expand(world_from_cam.shape[0], -1, -1)
    fx, fy, cx, cy = (intrinsics[:, i, None] for i in range(4))
    x = (pixels_xy[..., 0] - cx) / fx
    y = (pixels_xy[..., 1] - cy) / fy
    one = torch.ones_like(x)
    if convention == "opencv":
        dirs_cam = torch.stack([x, y, one], dim=-1)
    elif convention == "opengl":
        dirs_cam = torch.stack([x, -y, -one], dim=-1)
    else:
        raise ValueError(f"unknown camera convention {convention!r}; expected 'opencv' or 'opengl'")
    rot = world_from_cam[:, :3, :3]
    dirs = dirs_cam @ rot.transpose(-1, -2)
    origins = world_from_cam[:, None, :3, 3].expand_as(dirs)
    return origins, dirs
