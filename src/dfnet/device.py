"""Device selection, done once per process: CUDA when present, else CPU."""

from __future__ import annotations

import os

import torch


def pick_device(requested: str | None = None) -> torch.device:
    """The device to run on: ``requested`` if given ('cpu', 'cuda', 'cuda:1'), else ``$DFNET_DEVICE``,
    else CUDA (the rank's local GPU under torchrun) when available, else CPU."""
    name = requested or os.environ.get("DFNET_DEVICE")
    if name:
        return torch.device(name)
    if torch.cuda.is_available():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    return torch.device("cpu")
