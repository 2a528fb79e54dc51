"""Input encodings: NeRF positional encoding (as the official ``Embedder``) and factorised-plane grids.

Shapes: ... any leading shape, P points, C channels, R grid resolution, L frequencies.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def positional_encoding_dim(in_dim: int, n_freqs: int) -> int:
    """Output width of :func:`positional_encoding`: the raw input plus sin and cos per frequency."""
    return in_dim * (1 + 2 * n_freqs)


def positional_encoding(x: Tensor, n_freqs: int) -> Tensor:
    """The official NeRF-H ``Embedder``: ``[x, sin(2^0 x), cos(2^0 x), ..., sin(2^(L-1) x), cos(2^(L-1) x)]``.

    Frequencies are log-spaced powers of two with no pi factor; the raw input is kept first.
    Shape: (..., D) -> (..., D * (1 + 2 L)).
    """
    parts = [x]
    for k in range(n_freqs):
        scaled = x * (2.0**k)
        parts.append(torch.sin(scaled))
        parts.append(torch.cos(scaled))
    return torch.cat(parts, dim=-1)


PLANE_AXES = ((0, 1), (0, 2), (1, 2))
"""Coordinate pairs of the three factorised planes: xy, xz, yz."""

# grid_sample's grid is (x = width index, y = height index); each plane's first coordinate runs along
# its height axis, so the pair is passed swapped.
_GRID_INDEX = [1, 0, 2, 0, 2, 1]


def plane_coords(x_unit: Tensor) -> Tensor:
    """The ``grid_sample`` grid of the xy, xz, yz planes for points in [-1, 1]^3 (computed once, reused
    for every scale). Shape: (P, 3) -> (3, 1, P, 2)."""
    return x_unit[:, _GRID_INDEX].reshape(-1, 3, 2).transpose(0, 1).unsqueeze(1)


def plane_sample(coords: Tensor, planes: Tensor) -> Tensor:
    """Bilinear lookup in three stacked planes at :func:`plane_coords`; zero outside [-1, 1].

    Shape: coords (3, 1, P, 2), planes (3, C, R, R) -> (3, C, P).
    """
    out = F.grid_sample(planes, coords, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out[:, :, 0, :]


def plane_features(x_unit: Tensor, planes: Tensor) -> Tensor:
    """Bilinear lookup of points in three axis-aligned feature planes (TensoRF / K-Planes style).

    ``x_unit`` are coordinates normalised to [-1, 1] (outside it the planes read zero). ``planes``
    holds the xy, xz and yz planes stacked, each (C, R, R) with the first grid axis along the first
    coordinate of the pair. Returns the per-plane features, so a caller can combine them (product,
    sum or concatenation).
    Shape: x_unit (P, 3), planes (3, C, R, R) -> (3, P, C).
    """
    return plane_sample(plane_coords(x_unit), planes).transpose(1, 2)


def volume_features(x_unit: Tensor, volume: Tensor) -> Tensor:
    """Trilinear lookup of points in a dense feature volume; coordinates in [-1, 1], zero outside.

    Shape: x_unit (P, 3), volume (C, R, R, R) indexed [c, x, y, z] -> (P, C).
    """
    # grid_sample reads the last grid coordinate along D (our x), then H (y), then W (z): pass (z, y, x).
    grid = x_unit.flip(-1).reshape(1, 1, 1, -1, 3)
    out = F.grid_sample(volume.unsqueeze(0), grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out[0, :, 0, 0, :].transpose(0, 1)


def total_variation(grid: Tensor, spatial_dims: int) -> Tensor:
    """Sum over the last ``spatial_dims`` axes of the mean squared difference between neighbouring cells.

    Shape: (..., *spatial) -> scalar. Use 2 for a stack of planes (3, C, R, R), 3 for a volume (C, R, R, R).
    """
    total = grid.new_zeros(())
    for axis in range(grid.dim() - spatial_dims, grid.dim()):
        total = total + grid.diff(dim=axis).square().mean()
    return total
