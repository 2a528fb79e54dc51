"""Data for the DFNet stage: the validation split carved from training data, and NeRF-H views.

The renderer is anything with ``render(world_from_cam_apr (B,3,4), intrinsics (B,4), hw, hist (B,K))
-> (B,3,h,w)`` (:class:`dfnet.models.nerfh.NerfRenderer`, or a stand-in in tests). Views are rendered
the cheap way the paper does: at ``render_hw`` with the intrinsics scaled to it (f/4 for 60x80 from
240x320), then bicubic-upsampled to the network input size.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from dfnet.data.images import scale_intrinsics
from dfnet.errors import ConfigError


class PoseRenderer(Protocol):
    def render(self, world_from_cam_apr: Tensor, intrinsics: Tensor, hw: tuple[int, int], hist: Tensor) -> Tensor: ...


def carve_validation(n: int, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Split ``n`` training frames into (train, val) positions; val is every k-th frame, evenly spread.

    ``fraction`` 0 gives no validation frames. At least 2 frames stay for training.
    """
    if not 0.0 <= fraction < 1.0:
        raise ConfigError(f"val_fraction must be in [0, 1), got {fraction}")
    n_val = int(round(n * fraction))
    if fraction > 0:
        n_val = max(1, n_val)
    n_val = min(n_val, n - 2)
    if n_val <= 0:
        return np.arange(n), np.zeros(0, dtype=np.int64)
    val = np.unique(np.linspace(0, n - 1, n_val + 2)[1:-1].round().astype(np.int64))
    train = np.setdiff1d(np.arange(n), val)
    return train, val


@torch.no_grad()
def render_views(
    renderer: PoseRenderer,
    world_from_cam_apr: Tensor,
    intrinsics: Tensor,
    hist: Tensor,
    input_hw: tuple[int, int],
    render_hw: tuple[int, int],
    batch: int = 8,
    progress=None,
) -> Tensor:
    """Render one view per pose at ``render_hw`` and upsample (bicubic, clamped to [0, 1]) to ``input_hw``.

    ``intrinsics`` are for ``input_hw``. Shape: (n, 3, 4), (n, 4), (n, K) -> (n, 3, H, W) on the poses' device.
    """
    k_low = scale_intrinsics(intrinsics, input_hw, render_hw)
    out = []
    for i in range(0, len(world_from_cam_apr), batch):
        sl = slice(i, i + batch)
        img = renderer.render(world_from_cam_apr[sl], k_low[sl], tuple(render_hw), hist[sl]).to(intrinsics.device)
        if tuple(img.shape[-2:]) != tuple(input_hw):
            img = F.interpolate(img, size=tuple(input_hw), mode="bicubic", align_corners=False)
        out.append(img.clamp(0.0, 1.0).float())
        if progress is not None:
            progress(len(img))
    return torch.cat(out, dim=0)
