"""DFNet: pose regressor and domain-invariant feature extractor on one backbone (paper section 3.1)."""

from dfnet.models.dfnet.backbones import BackboneName, build_backbone
from dfnet.models.dfnet.model import LEVELS, DFNet, DFNetArch, DFNetOutput
from dfnet.models.dfnet.weights import (
    build_dfnet,
    imagenet_cache_path,
    initialize_weights,
    load_dfnet,
    load_weights_file,
    model_payload,
)

__all__ = [
    "LEVELS",
    "BackboneName",
    "DFNet",
    "DFNetArch",
    "DFNetOutput",
    "build_backbone",
    "build_dfnet",
    "imagenet_cache_path",
    "initialize_weights",
    "load_dfnet",
    "load_weights_file",
    "model_payload",
]
