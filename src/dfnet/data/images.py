"""Image decoding and resizing, and the luma histogram that conditions NeRF-H."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError
from torch import Tensor

from dfnet.errors import DataError


def load_image(path: str | Path, size_hw: tuple[int, int] | None = None) -> np.ndarray:
    """Decode an image as float32 RGB in [0, 1], shape (H, W, 3), optionally resized to ``size_hw``.

    Resizing uses area (box) interpolation, like OpenCV's INTER_AREA used by the official code.
    A missing, truncated or corrupt file raises :class:`DataError` naming it.
    """
    path = Path(path)
    try:
        with Image.open(path) as im:
            im = im.convert("RGB")
            if size_hw is not None and (im.height, im.width) != tuple(size_hw):
                im = im.resize((size_hw[1], size_hw[0]), Image.Resampling.BOX)
            arr = np.asarray(im, dtype=np.float32) / 255.0
    except FileNotFoundError:
        raise DataError(path, "image file not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
        raise DataError(path, f"cannot decode image (truncated or corrupt?): {e}") from None
    return arr


def image_size(path: str | Path) -> tuple[int, int]:
    """(H, W) of an image file without decoding the pixels."""
    path = Path(path)
    try:
        with Image.open(path) as im:
            return im.height, im.width
    except FileNotFoundError:
        raise DataError(path, "image file not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as e:
        raise DataError(path, f"cannot read image header: {e}") from None


def resized_hw(hw: tuple[int, int], short_side: int) -> tuple[int, int]:
    """Size with the shorter side equal to ``short_side``, aspect kept (rounded)."""
    h, w = hw
    s = short_side / min(h, w)
    return max(1, round(h * s)), max(1, round(w * s))


def scale_intrinsics(intrinsics: np.ndarray | Tensor, from_hw, to_hw):
    """Intrinsics (..., 4) of an image of size ``from_hw`` for the same image resized to ``to_hw``.

    With the pixel-centre convention, focal lengths and principal point scale by the same factors.
    """
    sy = to_hw[0] / from_hw[0]
    sx = to_hw[1] / from_hw[1]
    scale = [sx, sy, sx, sy]
    if isinstance(intrinsics, Tensor):
        return intrinsics * torch.tensor(scale, dtype=intrinsics.dtype, device=intrinsics.device)
    return np.asarray(intrinsics) * np.asarray(scale)


def luma_histogram(images: Tensor, bins: int = 10) -> Tensor:
    """Luma histogram of images as fractions summing to 1.

    Y = 0.299 R + 0.587 G + 0.114 B on [0, 1] (values clamped into it), ``bins`` equal bins over
    [0, 1], the last bin closed. Shape: (..., 3, H, W) -> (..., K).
    """
    w = torch.tensor([0.299, 0.587, 0.114], dtype=images.dtype, device=images.device)
    y = (images * w[:, None, None]).sum(-3).clamp(0, 1)
    idx = (y * bins).long().clamp(max=bins - 1).flatten(-2)
    hist = torch.zeros(*idx.shape[:-1], bins, dtype=images.dtype, device=images.device)
    hist.scatter_add_(-1, idx, torch.ones_like(idx, dtype=images.dtype))
    return hist / idx.shape[-1]


def histogram_percent(hist: Tensor) -> Tensor:
    """The official code's integer form: fractions -> rounded percentages (0..100), for the lookup embedding."""
    return torch.round(hist * 100).long().clamp(0, 100)
