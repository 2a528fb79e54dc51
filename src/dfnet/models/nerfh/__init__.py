"""NeRF-H: histogram-assisted NeRF with the official MLP field and a fast factorised-plane field.

Later stages use :func:`load_nerf` and :class:`NerfRenderer` only.
"""

from dfnet.models.nerfh.appearance import (
    Appearance,
    AppearanceCodes,
    apply_exposure,
    histogram_statistics,
    match_exposure,
)
from dfnet.models.nerfh.field import RadianceField, nerfw_loss
from dfnet.models.nerfh.grid import GridField, GridFieldConfig
from dfnet.models.nerfh.mlp import MlpField, NerfW
from dfnet.models.nerfh.renderer import NerfRenderer, build_field, load_nerf

__all__ = [
    "Appearance",
    "AppearanceCodes",
    "GridField",
    "GridFieldConfig",
    "MlpField",
    "NerfRenderer",
    "NerfW",
    "RadianceField",
    "apply_exposure",
    "build_field",
    "histogram_statistics",
    "load_nerf",
    "match_exposure",
    "nerfw_loss",
]
