"""``load_frames``: one split of a :class:`Scene` decoded once into tensors (images, APR poses, ...)."""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from dfnet.data.images import load_image, luma_histogram, resized_hw, scale_intrinsics
from dfnet.data.loading import require_split
from dfnet.data.scene import Scene
from dfnet.errors import DataError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Frames:
    """A split's frames, decoded once. Tensors are on the CPU; move them with ``.to(device)``.

    Shape: images (n, 3, H, W) float32 in [0, 1]; world_from_cam_apr (n, 3, 4) float32;
    intrinsics (n, 4) float32 (fx, fy, cx, cy) for size ``hw``; histograms (n, K) float32 fractions.
    """

    names: tuple[str, ...]
    """Image paths relative to the scene root."""
    indices: np.ndarray
    """Frame indices into the scene, (n,) int64."""
    images: Tensor
    world_from_cam_apr: Tensor
    """Camera-to-world in the APR frame (OpenGL axes, metric)."""
    intrinsics: Tensor
    histograms: Tensor
    """Luma histograms (:func:`dfnet.data.images.luma_histogram`) of the resized images."""
    hw: tuple[int, int]
    """(H, W) of ``images``."""
    split: str = "all"

    def __len__(self) -> int:
        return len(self.names)

    def to(self, device) -> Frames:
        return Frames(
            self.names,
            self.indices,
            self.images.to(device),
            self.world_from_cam_apr.to(device),
            self.intrinsics.to(device),
            self.histograms.to(device),
            self.hw,
            self.split,
        )


def target_hw(scene: Scene, indices: np.ndarray, size_hw: tuple[int, int] | int | None) -> tuple[int, int]:
    """The output size: given (H, W); an int is the short side (aspect of the first frame kept);
    None keeps the full size, which must then be the same for every frame."""
    if isinstance(size_hw, tuple | list):
        h, w = (int(v) for v in size_hw)
        if h < 1 or w < 1:
            raise ValueError(f"size_hw must be positive, got {size_hw}")
        return h, w
    hws = {tuple(int(v) for v in scene.image_hw[i]) for i in indices}
    first = tuple(int(v) for v in scene.image_hw[indices[0]])
    if size_hw is None:
        if len(hws) > 1:
            raise DataError(scene.root, f"images have different sizes {sorted(hws)}; pass size_hw to resize them")
        return first
    if int(size_hw) < 1:
        raise ValueError(f"short side must be positive, got {size_hw}")
    return resized_hw(first, int(size_hw))


def load_frames(
    scene: Scene,
    split: str = "all",
    size_hw: tuple[int, int] | int | None = None,
    bins: int = 10,
    workers: int | None = None,
) -> Frames:
    """Decode the images of ``split`` once, resized (area interpolation) to ``size_hw``.

    ``size_hw``: (H, W), or an int short side, or None for the full size. ``bins`` histogram bins.
    A missing, truncated or corrupt image raises :class:`DataError` naming it (and the frame).
    """
    indices = np.asarray(require_split(scene, split), dtype=np.int64)
    if len(indices) == 0:
        raise DataError(scene.root, f"split {split!r} has no frames")
    hw = target_hw(scene, indices, size_hw)

    def decode(i: int) -> np.ndarray:
        try:
            return load_image(scene.image_path(int(i)), hw)
        except DataError as e:
            raise DataError(e.path, f"frame {int(i)} of split {split!r}: {str(e).split(': ', 1)[-1]}") from None

    n_workers = workers or min(4, os.cpu_count() or 1)
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        arrays = list(pool.map(decode, indices))
    images = torch.from_numpy(np.stack(arrays)).permute(0, 3, 1, 2).contiguous()
    k = np.stack([scale_intrinsics(scene.intrinsics[i], tuple(scene.image_hw[i]), hw) for i in indices])
    poses = scene.poses(split, "apr")
    log.debug("%s: decoded %d frames of split %r at %dx%d", scene.root, len(indices), split, hw[0], hw[1])
    return Frames(
        names=tuple(scene.names[i] for i in indices),
        indices=indices,
        images=images,
        world_from_cam_apr=torch.as_tensor(np.asarray(poses), dtype=torch.float32),
        intrinsics=torch.as_tensor(k, dtype=torch.float32),
        histograms=luma_histogram(images, bins),
        hw=hw,
        split=split,
    )
