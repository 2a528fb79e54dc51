"""The two pose frames derived from a dataset's raw frame, and their conversions.

- ``apr`` frame (what DFNet regresses; metric): ``P_apr = M @ inv(A) @ P_raw @ M`` with ``A`` the
  average camera-to-world pose (4x4) and ``M = diag(1, -1, -1, 1)``. This re-centres on ``A``, rotates
  the world 180 degrees about x and turns the camera axes from OpenCV to OpenGL, exactly as the official
  ``fix_coord``. Rigid, so errors measured here equal errors in the raw frame.
- ``nerf`` frame (what NeRF-H renders): the APR frame with translation-only rescaling
  ``t_nerf = (t_apr * pose_scale + move_vec) * pose_scale2`` (the official ``fix_coord_supp``);
  rotations are unchanged. ``near``/``far`` are ray bounds in NeRF units.

With DFNet's alignment files the values come from ``pose_avg_stats.txt`` and ``world_setup.json``;
without them :func:`dfnet.data.auto_normalization.auto_normalization` computes them.

A normalisation may also carry the camera (``intrinsics``) that replaces the dataset's own, when the dataset's
is wrong for its colour images (7-Scenes: its published intrinsics are the depth camera's). Each run saves its
normalisation, and every stage that reads the dataset with it sees the same camera.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import Tensor

from dfnet.atomic import atomic_write_json
from dfnet.geometry.poses import compose, invert

Frame = Literal["raw", "apr", "nerf"]
"""Pose frames: the dataset's raw metric frame, the APR frame (recentred, OpenGL axes), the NeRF frame (scaled)."""

_M = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))


def _as_tensor(p) -> tuple[Tensor, bool]:
    if isinstance(p, np.ndarray):
        return torch.from_numpy(np.asarray(p, dtype=np.float64)), True
    return p, False


def _back(p: Tensor, was_numpy: bool):
    return p.detach().cpu().numpy() if was_numpy else p


def _conjugate_m(p: Tensor) -> Tensor:
    m = _M.to(dtype=p.dtype, device=p.device)
    return torch.cat([m @ p[..., :3, :3] @ m, m @ p[..., :3, 3:]], dim=-1)


@dataclass(frozen=True)
class Normalization:
    """How the APR and NeRF frames derive from the raw frame, and the camera that replaces the dataset's (see the
    module docstring)."""

    avg_world_from_cam: tuple[tuple[float, ...], ...]
    """``A``: the 3x4 average camera-to-world pose, raw frame."""
    pose_scale: float = 1.0
    move_vec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pose_scale2: float = 1.0
    near: float = 0.0
    """NeRF ray bound, NeRF units (depth along the optical axis)."""
    far: float = 1.0
    source: Literal["dfnet-setup", "auto", "identity"] = "auto"
    """Where the values came from."""
    intrinsics: tuple[float, float, float, float] | None = None
    """(fx, fy, cx, cy) of the full-size images that replace the dataset's (None: the dataset's own)."""

    @staticmethod
    def identity(near: float = 0.0, far: float = 1.0) -> Normalization:
        eye = tuple(tuple(float(v) for v in row) for row in np.eye(3, 4))
        return Normalization(avg_world_from_cam=eye, near=near, far=far, source="identity")

    @property
    def metres_per_nerf_unit(self) -> float:
        return 1.0 / (self.pose_scale * self.pose_scale2)

    def _avg(self, like: Tensor) -> Tensor:
        return torch.tensor(self.avg_world_from_cam, dtype=like.dtype, device=like.device)

    def apr_from_raw(self, world_from_cam_raw):
        """Raw-frame poses (..., 3, 4) (OpenCV axes) -> APR frame (OpenGL axes). Tensor or ndarray."""
        p, was_np = _as_tensor(world_from_cam_raw)
        centred = compose(invert(self._avg(p)).expand(*p.shape[:-2], 3, 4), p)
        return _back(_conjugate_m(centred), was_np)

    def raw_from_apr(self, world_from_cam_apr):
        """Inverse of :meth:`apr_from_raw`."""
        p, was_np = _as_tensor(world_from_cam_apr)
        return _back(compose(self._avg(p).expand(*p.shape[:-2], 3, 4), _conjugate_m(p)), was_np)

    def nerf_from_apr(self, world_from_cam_apr):
        """APR-frame poses -> NeRF frame (translation rescaled). Differentiable for tensors."""
        p, was_np = _as_tensor(world_from_cam_apr)
        move = torch.tensor(self.move_vec, dtype=p.dtype, device=p.device)
        t = (p[..., :3, 3] * self.pose_scale + move) * self.pose_scale2
        return _back(torch.cat([p[..., :3, :3], t.unsqueeze(-1)], dim=-1), was_np)

    def apr_from_nerf(self, world_from_cam_nerf):
        """Inverse of :meth:`nerf_from_apr`."""
        p, was_np = _as_tensor(world_from_cam_nerf)
        move = torch.tensor(self.move_vec, dtype=p.dtype, device=p.device)
        t = (p[..., :3, 3] / self.pose_scale2 - move) / self.pose_scale
        return _back(torch.cat([p[..., :3, :3], t.unsqueeze(-1)], dim=-1), was_np)

    def to_frame(self, world_from_cam_raw, frame: Frame):
        """Raw-frame poses expressed in ``frame``."""
        if frame == "raw":
            return world_from_cam_raw
        apr = self.apr_from_raw(world_from_cam_raw)
        return apr if frame == "apr" else self.nerf_from_apr(apr)

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> Normalization:
        return Normalization(
            avg_world_from_cam=tuple(tuple(float(v) for v in row) for row in d["avg_world_from_cam"]),
            pose_scale=float(d["pose_scale"]),
            move_vec=tuple(float(v) for v in d["move_vec"]),
            pose_scale2=float(d["pose_scale2"]),
            near=float(d["near"]),
            far=float(d["far"]),
            source=d.get("source", "auto"),
            intrinsics=None if d.get("intrinsics") is None else tuple(float(v) for v in d["intrinsics"]),
        )

    def save(self, path: str | Path) -> None:
        atomic_write_json(path, self.to_dict())

    @staticmethod
    def load(path: str | Path) -> Normalization:
        return Normalization.from_dict(json.loads(Path(path).read_text()))
