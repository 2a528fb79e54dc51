"""DFNet (paper section 3.1): a pose regressor F and a feature extractor G sharing one backbone.

- ``F``: backbone -> global average pool after the last block -> ``Linear(C_last, 12)``: the row-major
  3x4 camera-to-world pose in the APR frame (raw regression output; project the rotation onto SO(3)
  with :func:`dfnet.geometry.project_to_so3` wherever a pose leaves the model).
- ``G``: for each tapped level, ``Conv1x1(C_l -> adapt_channels) -> ReLU -> Conv5x5(-> feature_channels,
  padding 2) -> BatchNorm2d``, then bilinear upsampling (``align_corners=True``) to the input size.

Images enter in [0, 1]; the ImageNet normalisation happens inside the model.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from dfnet.models.dfnet.backbones import BackboneName, build_backbone, imagenet_normalize

LEVELS = (0, 1, 2)


@dataclass(frozen=True)
class DFNetArch:
    """What the network looks like (saved with every checkpoint so it can be rebuilt)."""

    backbone: BackboneName = "vgg16"
    """Backbone trunk: 'vgg16' (the paper) or 'efficientnet_b0' (paper table 7)."""
    width_mult: float = 1.0
    """Channel multiplier of the backbone; 1.0 is the exact torchvision network (needed for ImageNet weights)."""
    adapt_channels: int = 64
    """Channels after the 1x1 adaptation conv (paper: 64)."""
    feature_channels: int = 128
    """Channels of each output feature map (paper: 128)."""

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> DFNetArch:
        return DFNetArch(
            backbone=d["backbone"],
            width_mult=float(d["width_mult"]),
            adapt_channels=int(d["adapt_channels"]),
            feature_channels=int(d["feature_channels"]),
        )


class DFNetOutput(NamedTuple):
    """What :meth:`DFNet.forward` returns, whatever the levels asked for.

    Shape: pose (B, 12); features: one (B, C_M, H, W) map per requested level, in the order asked.
    """

    pose: Tensor
    features: tuple[Tensor, ...]


class AdaptLayer(nn.Sequential):
    """Conv1x1 -> ReLU -> Conv5x5 -> BatchNorm (one per feature level). (B, C_in, h, w) -> (B, C_M, h, w)."""

    def __init__(self, in_channels: int, adapt_channels: int, out_channels: int):
        super().__init__(
            nn.Conv2d(in_channels, adapt_channels, kernel_size=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(adapt_channels, out_channels, kernel_size=5, padding=2),
            nn.BatchNorm2d(out_channels),
        )


class DFNet(nn.Module):
    """Pose regressor and feature extractor on one backbone (see the module docstring)."""

    def __init__(self, arch: DFNetArch = DFNetArch()):
        super().__init__()
        self.arch = arch
        self.backbone = build_backbone(arch.backbone, arch.width_mult)
        self.adapt = nn.ModuleList(
            AdaptLayer(c, arch.adapt_channels, arch.feature_channels) for c in self.backbone.tap_channels
        )
        self.pose_head = nn.Linear(self.backbone.last_channels, 12)

    def _check(self, images: Tensor, levels: tuple[int, ...]) -> None:
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"expected images of shape (B, 3, H, W), got {tuple(images.shape)}")
        bad = [lvl for lvl in levels if lvl not in LEVELS]
        if bad:
            raise ValueError(f"feature levels must be among {LEVELS}, got {bad}")

    def _features(self, taps: dict[int, Tensor], levels: tuple[int, ...], hw: tuple[int, int]) -> tuple[Tensor, ...]:
        return tuple(
            F.interpolate(self.adapt[lvl](taps[lvl]), size=hw, mode="bilinear", align_corners=True) for lvl in levels
        )

    def _pose(self, last: Tensor) -> Tensor:
        return self.pose_head(torch.flatten(F.adaptive_avg_pool2d(last, 1), 1))

    def forward(self, images: Tensor, levels: tuple[int, ...] = LEVELS) -> DFNetOutput:
        """Pose and the requested feature levels. Shape: (B, 3, H, W) in [0, 1] -> DFNetOutput."""
        levels = tuple(levels)
        self._check(images, levels)
        taps, last = self.backbone(imagenet_normalize(images), levels, run_to_end=True)
        return DFNetOutput(self._pose(last), self._features(taps, levels, images.shape[-2:]))

    def predict_pose(self, images: Tensor) -> Tensor:
        """Only the pose head (the feature heads are skipped). Shape: (B, 3, H, W) -> (B, 12)."""
        self._check(images, ())
        _, last = self.backbone(imagenet_normalize(images), (), run_to_end=True)
        return self._pose(last)

    def extract_features(self, images: Tensor, levels: tuple[int, ...] = (0,)) -> tuple[Tensor, ...]:
        """Only the feature maps (the trunk stops after the deepest requested tap; no pose head).

        Shape: (B, 3, H, W) -> one (B, C_M, H, W) per level.
        """
        levels = tuple(levels)
        self._check(images, levels)
        taps, _ = self.backbone(imagenet_normalize(images), levels, run_to_end=False)
        return self._features(taps, levels, images.shape[-2:])
