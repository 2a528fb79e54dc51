"""Datasets: one frozen :class:`Scene` type, one thin parser per on-disk format, images and histograms."""

from dfnet.data.images import histogram_percent, load_image, luma_histogram, resized_hw, scale_intrinsics
from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene

__all__ = [
    "Normalization",
    "Scene",
    "histogram_percent",
    "load_image",
    "luma_histogram",
    "resized_hw",
    "scale_intrinsics",
]
