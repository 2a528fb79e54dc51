"""``Predictions``: a split's predicted and ground-truth poses, what every evaluated method hands on.

Made by :func:`dfnet.evaluation.run_eval.predict_split` (DFNet, DFNet_dm) and
:func:`dfnet.evaluation.retrieval.predict_retrieval`; read by ``evaluate_run`` and ``export_poses``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Predictions:
    """A split's predicted and ground-truth poses, raw metric frame (OpenCV camera axes).

    Shape: world_from_cam (n, 3, 4), gt (n, 3, 4) float64; loss (n,) when refined.
    """

    names: tuple[str, ...]
    world_from_cam: np.ndarray
    gt: np.ndarray
    ms_per_image: float
    """Inference time per image (network forward, plus refinement when asked), milliseconds."""
    loss: np.ndarray | None = None
    """Per-frame matching loss after refinement (None without refinement)."""
    outdoor: bool = False
    """Whether the dataset is outdoor (Cambridge-style thresholds are added)."""
