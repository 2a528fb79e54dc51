"""DFNet weights: ImageNet initialisation (torchvision weights API), local state dicts, and run folders.

``--weights`` takes one of:

- ``imagenet``: the backbone from torchvision's ImageNet weights (``VGG16_Weights.IMAGENET1K_V1`` or
  ``EfficientNet_B0_Weights.IMAGENET1K_V1``). A cached file under ``$TORCH_HOME/hub/checkpoints/`` is
  used as is; otherwise torchvision downloads it. Offline and uncached, a :class:`ConfigError` says
  which file to place where. Only the exact architecture (``width_mult=1``) has ImageNet weights.
- ``random``: torchvision's default initialisation (for tests and the CPU preset).
- a path: a local state dict: a whole DFNet (``model.pt`` of a run, or a bare DFNet state dict) or a
  torchvision classifier state dict of the same backbone (its ``features.*`` go into the backbone).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
from torchvision.models import EfficientNet_B0_Weights, VGG16_Weights

from dfnet.errors import CheckpointError, ConfigError
from dfnet.models.dfnet.model import DFNet, DFNetArch

log = logging.getLogger(__name__)

IMAGENET_WEIGHTS = {"vgg16": VGG16_Weights.IMAGENET1K_V1, "efficientnet_b0": EfficientNet_B0_Weights.IMAGENET1K_V1}


def imagenet_cache_path(backbone: str) -> Path:
    """Where torchvision keeps (and looks for) the ImageNet file of ``backbone``."""
    url = IMAGENET_WEIGHTS[backbone].url
    return Path(torch.hub.get_dir()) / "checkpoints" / url.rsplit("/", 1)[-1]


def _read_state_file(path: Path) -> dict[str, Any]:
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: weights file not found") from None
    except Exception as e:  # unsafe pickle, truncated or not a torch file
        raise CheckpointError(f"{path}: not a readable state dict (weights_only load failed): {e}") from None
    if not isinstance(obj, dict):
        raise CheckpointError(f"{path}: expected a state dict, found {type(obj).__name__}")
    return obj


def imagenet_state_dict(backbone: str) -> dict[str, Any]:
    """The torchvision ImageNet state dict of ``backbone`` (cached file, else a download)."""
    weights = IMAGENET_WEIGHTS[backbone]
    cached = imagenet_cache_path(backbone)
    if cached.is_file():
        return _read_state_file(cached)
    try:
        return weights.get_state_dict(progress=False)
    except Exception as e:  # offline: URLError, socket errors, HTTP errors
        raise ConfigError(
            f"ImageNet weights for {backbone} are not cached and could not be downloaded ({type(e).__name__}: {e}). "
            f"Place the file {cached.name} (from {weights.url}) at {cached} "
            f"(set $TORCH_HOME to use another cache folder), or pass --weights PATH or --weights random."
        ) from None


def _load_backbone_features(model: DFNet, state: dict[str, Any], source: str) -> None:
    feats = {k[len("features.") :]: v for k, v in state.items() if k.startswith("features.")}
    own = model.backbone.features.state_dict()
    missing = sorted(set(own) - set(feats))
    bad_shape = [k for k in own if k in feats and tuple(feats[k].shape) != tuple(own[k].shape)]
    if missing or bad_shape:
        raise CheckpointError(
            f"{source}: does not fit the {model.arch.backbone} backbone (width {model.arch.width_mult}): "
            f"missing {missing[:3]}, wrong shape {bad_shape[:3]}"
        )
    model.backbone.features.load_state_dict({k: feats[k] for k in own})


def load_weights_file(model: DFNet, path: str | Path) -> None:
    """Load a local state dict into ``model`` (a whole DFNet, or a torchvision backbone's ``features.*``)."""
    path = Path(path)
    state = _read_state_file(path)
    if isinstance(state.get("model"), dict):
        state = state["model"]
    own = model.state_dict()
    if set(state) == set(own):
        bad = [k for k in own if tuple(state[k].shape) != tuple(own[k].shape)]
        if bad:
            raise CheckpointError(f"{path}: DFNet state dict with different shapes, e.g. {bad[:3]}")
        model.load_state_dict(state)
        return
    if any(k.startswith("features.") for k in state):
        _load_backbone_features(model, state, str(path))
        return
    raise CheckpointError(
        f"{path}: expected a DFNet state dict (keys like {sorted(own)[:2]}) or a torchvision "
        f"{model.arch.backbone} state dict (keys 'features.*'); found keys like {sorted(state)[:3]}"
    )


def initialize_weights(model: DFNet, weights: str) -> None:
    """Apply a ``--weights`` value (``imagenet``, ``random`` or a path) to a freshly built model."""
    if weights == "random":
        return
    if weights == "imagenet":
        if model.arch.width_mult != 1.0:
            raise ConfigError(
                f"--weights imagenet needs the exact {model.arch.backbone} (width_mult 1.0), "
                f"not width_mult {model.arch.width_mult}; use --weights random or a local file"
            )
        _load_backbone_features(model, imagenet_state_dict(model.arch.backbone), f"ImageNet {model.arch.backbone}")
        log.info("backbone initialised from ImageNet weights (%s)", imagenet_cache_path(model.arch.backbone).name)
        return
    load_weights_file(model, weights)
    log.info("weights loaded from %s", weights)


def build_dfnet(arch: DFNetArch, weights: str = "random") -> DFNet:
    """A new DFNet with the given architecture and initial weights (on the CPU)."""
    model = DFNet(arch)
    initialize_weights(model, weights)
    return model


def model_payload(model: DFNet, **extra: Any) -> dict[str, Any]:
    """What ``RUN/model.pt`` holds: the architecture (to rebuild) and the state dict (CPU tensors)."""
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    return {"kind": "dfnet", "arch": model.arch.to_dict(), "model": state, **extra}


def load_dfnet(run: str | Path, device: str | torch.device = "cpu") -> DFNet:
    """The selected DFNet of a run folder (``RUN/model.pt``), in eval mode on ``device``."""
    path = Path(run) / "model.pt"
    if not path.is_file():
        raise CheckpointError(f"{run}: not a DFNet run folder (no model.pt)")
    payload = _read_state_file(path)
    if payload.get("kind") != "dfnet" or "arch" not in payload or "model" not in payload:
        raise CheckpointError(f"{path}: not a DFNet model file (expected keys 'kind'='dfnet', 'arch', 'model')")
    try:
        arch = DFNetArch.from_dict(payload["arch"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: unreadable architecture entry: {e}") from None
    model = DFNet(arch)
    try:
        model.load_state_dict(payload["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the saved architecture: {e}") from None
    return model.to(device).eval()
