"""DFNet backbones from torchvision: VGG16 (the paper) and EfficientNet-B0 (paper table 7).

A backbone returns the three tapped feature maps that the feature extractor ``G`` adapts, and the
output of its last block, which the pose regressor ``F`` pools.

- **VGG16** (torchvision's ``vgg16().features``, all 31 layers including pool5): taps at conv1_2,
  conv3_3 and conv5_3 (layer indices 2, 14, 28) *after the conv, before the ReLU*, cloned because the
  VGG ReLUs run in place. Strides 1, 4, 16; channels 64, 256, 512 (times ``width_mult``). The last block
  output is pool5 (stride 32, 512 channels).
- **EfficientNet-B0** (torchvision's ``efficientnet_b0().features``, 9 stages): taps after stage 1
  (stride 2, 16 channels), stage 3 (stride 8, 40 channels) and stage 5 (stride 16, 112 channels), i.e.
  one tap in each of the stride bands 1-2, 4-8 and 16-32. The last block output is stage 8, the 1x1
  conv head (stride 32, 1280 channels). MBConv blocks do not modify their input in place, so no clone is
  needed there.

``width_mult`` scales every channel count (1.0 is the exact torchvision architecture, the only width
ImageNet weights exist for); the CPU preset uses a thinner network of the same topology.

Shapes: images (B, 3, H, W) ImageNet-normalised -> taps: tuple of 3 (B, C_l, H/s_l, W/s_l); last
(B, C_last, H/32, W/32) (floor division per stage).
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn
from torchvision.models import efficientnet as tv_efficientnet
from torchvision.models.vgg import make_layers

BackboneName = Literal["vgg16", "efficientnet_b0"]

_VGG16_CFG: list[int | str] = [64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M"]
VGG16_TAPS = (2, 14, 28)
"""Indices in ``vgg16().features`` of conv1_2, conv3_3, conv5_3 (tapped before their ReLU)."""


def _vgg_conv_indices(cfg: list[int | str]) -> tuple[int, ...]:
    """Positions of the convs in ``make_layers(cfg)`` (each conv is followed by a ReLU; "M" is one max-pool)."""
    out, i = [], 0
    for v in cfg:
        if v != "M":
            out.append(i)
        i += 1 if v == "M" else 2
    return tuple(out)


VGG16_CONVS = _vgg_conv_indices(_VGG16_CFG)
"""Indices in ``vgg16().features`` of its 13 convs (0, 2, 5, ..., 28)."""
EFFICIENTNET_B0_TAPS = (1, 3, 5)
"""Stages of ``efficientnet_b0().features`` whose outputs are tapped (strides 2, 8, 16)."""
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _scaled(c: int, width_mult: float) -> int:
    return max(1, int(round(c * width_mult)))


class Backbone(nn.Module):
    """A convolutional trunk (``self.features``, an ``nn.Sequential``) with three tap indices."""

    def __init__(
        self,
        features: nn.Sequential,
        taps: tuple[int, int, int],
        tap_channels: tuple[int, int, int],
        last_channels: int,
        clone_taps: bool,
    ):
        super().__init__()
        self.features = features
        self.taps = taps
        self.tap_channels = tap_channels
        self.last_channels = last_channels
        self.clone_taps = clone_taps

    def forward(
        self, x: Tensor, levels: tuple[int, ...] = (0, 1, 2), run_to_end: bool = True
    ) -> tuple[dict[int, Tensor], Tensor | None]:
        """Run the trunk; return ``{level: tap}`` for the requested levels and the last block output.

        With ``run_to_end=False`` the trunk stops after the deepest requested tap and ``last`` is None.
        """
        wanted = {self.taps[lvl]: lvl for lvl in levels}
        stop = len(self.features) - 1 if run_to_end else max(wanted, default=-1)
        taps: dict[int, Tensor] = {}
        for i, layer in enumerate(self.features):
            if i > stop:
                break
            x = layer(x)
            if i in wanted:
                taps[wanted[i]] = x.clone() if self.clone_taps else x
        return taps, (x if run_to_end else None)


def vgg16_backbone(width_mult: float = 1.0) -> Backbone:
    """torchvision's VGG16 ``features`` (built with torchvision's own ``make_layers``), channels scaled."""
    cfg = [v if v == "M" else _scaled(int(v), width_mult) for v in _VGG16_CFG]
    features = make_layers(cfg, batch_norm=False)
    for m in features.modules():  # torchvision's VGG initialisation (make_layers alone keeps PyTorch's default,
        if isinstance(m, nn.Conv2d):  # whose smaller variance makes the signal vanish through 13 plain convs)
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            nn.init.zeros_(m.bias)
    ch = (cfg[1], cfg[8], cfg[16])
    return Backbone(features, VGG16_TAPS, (int(ch[0]), int(ch[1]), int(ch[2])), int(cfg[16]), clone_taps=True)


def efficientnet_b0_backbone(width_mult: float = 1.0) -> Backbone:
    """torchvision's EfficientNet-B0 ``features`` (width scaled via torchvision's ``MBConvConfig``)."""
    conf = [
        tv_efficientnet.MBConvConfig(e, k, s, i, o, n, width_mult=width_mult, depth_mult=1.0)
        for e, k, s, i, o, n in [
            (1, 3, 1, 32, 16, 1),
            (6, 3, 2, 16, 24, 2),
            (6, 5, 2, 24, 40, 2),
            (6, 3, 2, 40, 80, 3),
            (6, 5, 1, 80, 112, 3),
            (6, 5, 2, 112, 192, 4),
            (6, 3, 1, 192, 320, 1),
        ]
    ]
    net = tv_efficientnet.EfficientNet(conf, dropout=0.2)
    stage_out = [conf[0].input_channels] + [c.out_channels for c in conf] + [4 * conf[-1].out_channels]
    taps = EFFICIENTNET_B0_TAPS
    return Backbone(
        net.features, taps, (stage_out[taps[0]], stage_out[taps[1]], stage_out[taps[2]]), stage_out[8], clone_taps=False
    )


def build_backbone(name: BackboneName, width_mult: float = 1.0) -> Backbone:
    if name == "vgg16":
        return vgg16_backbone(width_mult)
    if name == "efficientnet_b0":
        return efficientnet_b0_backbone(width_mult)
    raise ValueError(f"unknown backbone {name!r}; expected 'vgg16' or 'efficientnet_b0'")


def imagenet_normalize(images: Tensor) -> Tensor:
    """(B, 3, H, W) in [0, 1] -> ImageNet-normalised, same shape."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    return (images - mean) / std
