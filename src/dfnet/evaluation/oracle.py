"""The nearest-training-camera oracle: the best any image retrieval can do (Sattler et al., CVPR 2019).

Each query frame is given the pose of the training camera whose centre is nearest to its ground-truth
centre. That uses the ground truth, so it is a bound, not a method: a retrieval baseline that always
found the right training image would reach it, and an absolute pose regressor that only interpolates
between training poses lies near it. The one place this is computed (the report's oracle row and the
benchmarks call :func:`oracle_errors`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dfnet.data.scene import Scene
from dfnet.geometry import pose_errors


@dataclass(frozen=True)
class OracleResult:
    """Per query frame: the chosen training frame and the errors of predicting its pose.

    Shape: index (n,) positions in the training poses; t_err_m, r_err_deg (n,).
    """

    index: np.ndarray
    t_err_m: np.ndarray
    r_err_deg: np.ndarray


def nearest_camera(query_world_from_cam: np.ndarray, train_world_from_cam: np.ndarray) -> OracleResult:
    """Nearest training camera centre for every query camera, and the pose errors of taking its pose.

    Shape: (n, 3, 4) and (m, 3, 4) camera-to-world, one metric frame -> :class:`OracleResult`.
    """
    q = np.asarray(query_world_from_cam, dtype=np.float64)[:, :3, :4]
    t = np.asarray(train_world_from_cam, dtype=np.float64)[:, :3, :4]
    d = np.linalg.norm(q[:, None, :, 3] - t[None, :, :, 3], axis=-1)
    index = d.argmin(axis=1)
    t_err, r_err = pose_errors(torch.from_numpy(t[index]), torch.from_numpy(q))
    return OracleResult(index, t_err.numpy(), r_err.numpy())


def oracle_errors(scene: Scene, split: str = "test", train_split: str = "train") -> OracleResult:
    """The oracle of ``split`` against the ``train_split`` cameras of ``scene`` (raw metric frame)."""
    poses = scene.world_from_cam_raw
    return nearest_camera(poses[scene.split(split)], poses[scene.split(train_split)])


def oracle_summary(scene: Scene, split: str = "test", train_split: str = "train") -> dict:
    """:func:`dfnet.evaluation.metrics.summarize_errors` of the oracle (the keys of ``dfnet eval``)."""
    from dfnet.evaluation.metrics import summarize_errors

    r = oracle_errors(scene, split, train_split)
    return {**summarize_errors(r.t_err_m, r.r_err_deg, outdoor=scene.outdoor), "split": split}
