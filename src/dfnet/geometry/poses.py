"""Pose representations and pose errors (pure torch functions, any leading batch shape)."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from dfnet.geometry.se3 import rotation_vee, so3_log

OPENGL_FROM_OPENCV = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
"""Axis change between OpenCV (right, down, forward) and OpenGL (right, up, backward); its own inverse."""


def pose12_from_matrix(m: Tensor) -> Tensor:
    """Row-major 12-D pose from a 3x4 or 4x4 matrix. Shape: (..., 3|4, 4) -> (..., 12)."""
    return m[..., :3, :4].reshape(*m.shape[:-2], 12)


def matrix_from_pose12(p: Tensor) -> Tensor:
    """3x4 ``[R|t]`` from the row-major 12-D pose. Shape: (..., 12) -> (..., 3, 4)."""
    if p.shape[-1] != 12:
        raise ValueError(f"expected a 12-D pose, got last dimension {p.shape[-1]}")
    return p.reshape(*p.shape[:-1], 3, 4)


def to_homogeneous(m: Tensor) -> Tensor:
    """4x4 from 3x4 (a 4x4 input is returned unchanged). Shape: (..., 3|4, 4) -> (..., 4, 4)."""
    if m.shape[-2] == 4:
        return m
    bottom = torch.zeros(*m.shape[:-2], 1, 4, dtype=m.dtype, device=m.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([m, bottom], dim=-2)


def invert(m: Tensor) -> Tensor:
    """Inverse of a rigid 3x4 ``[R|t]`` (rotation assumed orthonormal). Shape: (..., 3, 4) -> (..., 3, 4)."""
    r = m[..., :3, :3]
    t = m[..., :3, 3:]
    rt = r.transpose(-1, -2)
    return torch.cat([rt, -rt @ t], dim=-1)


def compose(a: Tensor, b: Tensor) -> Tensor:
    """``a @ b`` for 3x4 rigid transforms (``a_from_c = a_from_b @ b_from_c``). Shape: (..., 3, 4)."""
    r = a[..., :3, :3] @ b[..., :3, :3]
    t = a[..., :3, :3] @ b[..., :3, 3:] + a[..., :3, 3:]
    return torch.cat([r, t], dim=-1)


def opencv_from_opengl(m: Tensor) -> Tensor:
    """Change a camera-to-world pose's camera axes between OpenGL and OpenCV (the map is an involution).

    Only the camera axes change (``R -> R @ diag(1, -1, -1)``); the world frame and centre stay.
    Shape: (..., 3, 4) -> (..., 3, 4).
    """
    flip = OPENGL_FROM_OPENCV.to(dtype=m.dtype, device=m.device)
    return torch.cat([m[..., :3, :3] @ flip, m[..., :3, 3:]], dim=-1)


def project_to_so3(r: Tensor) -> Tensor:
    """Nearest rotation (Frobenius norm) to each 3x3 matrix, by SVD, with a det = +1 guard.

    ``R = U diag(1, 1, det(U V^T)) V^T``. Differentiable (through ``torch.linalg.svd``) wherever the
    singular values are distinct. Shape: (..., 3, 3) -> (..., 3, 3).
    """
    u, _, vh = torch.linalg.svd(r)
    det = torch.det(u @ vh)
    ones = torch.ones_like(det)
    d = torch.stack([ones, ones, det], dim=-1)
    return (u * d.unsqueeze(-2)) @ vh


def matrix_from_quaternion(q: Tensor) -> Tensor:
    """Rotation matrix from a quaternion (w, x, y, z); the input is normalised first. (..., 4) -> (..., 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def quaternion_from_matrix(r: Tensor) -> Tensor:
    """Unit quaternion (w, x, y, z) with w >= 0 from a rotation matrix. (..., 3, 3) -> (..., 4).

    Uses the largest of the four diagonal combinations for numerical stability (Shepperd's method).
    """
    m = r
    t = torch.stack(
        [
            1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        dim=-1,
    )
    s = torch.sqrt(t.clamp(min=1e-12)) * 2  # 4 * |component|
    cands = torch.stack(
        [
            torch.stack([s[..., 0] / 4, (m[..., 2, 1] - m[..., 1, 2]) / s[..., 0],
                         (m[..., 0, 2] - m[..., 2, 0]) / s[..., 0], (m[..., 1, 0] - m[..., 0, 1]) / s[..., 0]], -1),
            torch.stack([(m[..., 2, 1] - m[..., 1, 2]) / s[..., 1], s[..., 1] / 4,
                         (m[..., 0, 1] + m[..., 1, 0]) / s[..., 1], (m[..., 0, 2] + m[..., 2, 0]) / s[..., 1]], -1),
            torch.stack([(m[..., 0, 2] - m[..., 2, 0]) / s[..., 2], (m[..., 0, 1] + m[..., 1, 0]) / s[..., 2],
                         s[..., 2] / 4, (m[..., 1, 2] + m[..., 2, 1]) / s[..., 2]], -1),
            torch.stack([(m[..., 1, 0] - m[..., 0, 1]) / s[..., 3], (m[..., 0, 2] + m[..., 2, 0]) / s[..., 3],
                         (m[..., 1, 2] + m[..., 2, 1]) / s[..., 3], s[..., 3] / 4], -1),
        ],
        dim=-2,
    )  # fmt: skip
    best = t.argmax(dim=-1)
    q = torch.take_along_dim(cands, best[..., None, None].expand(*best.shape, 1, 4), dim=-2).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def rotation_angle_deg(r_a: Tensor, r_b: Tensor) -> Tensor:
    """Angle in degrees of ``r_a^T r_b`` for rotation matrices, robust near 0 and 180 degrees. (..., 3, 3) -> (...)."""
    rel = r_a.transpose(-1, -2) @ r_b
    cos = (rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    sin = rotation_vee(rel).norm(dim=-1) / 2
    return torch.rad2deg(torch.atan2(sin, cos))


def _float64_matrices(p: Tensor) -> Tensor:
    """(N, 3, 4) or (N, 12) poses as detached float64 (N, 3, 4) matrices."""
    p = p.detach().to(torch.float64)
    return matrix_from_pose12(p) if p.shape[-1] == 12 else p


def pose_errors(pred: Tensor, gt: Tensor) -> tuple[Tensor, Tensor]:
    """Translation error (L2, in the poses' units, metres) and rotation error (degrees).

    Both rotations are projected onto SO(3) before measuring (released APR poses are not orthonormal).
    Computed in float64. Shape: (N, 3, 4) or (N, 12) each -> ((N,), (N,)).
    """
    pred, gt = _float64_matrices(pred), _float64_matrices(gt)
    t_err = (pred[..., :3, 3] - gt[..., :3, 3]).norm(dim=-1)
    r_err = rotation_angle_deg(project_to_so3(pred[..., :3, :3]), project_to_so3(gt[..., :3, :3]))
    return t_err, r_err


def camera_frame_errors(pred: Tensor, gt: Tensor) -> tuple[Tensor, Tensor]:
    """The errors of :func:`pose_errors` along the ground-truth camera's own axes: the rotation vector of
    ``R_gt^T R_pred`` in degrees, and the predicted centre minus the true one, in metres. Their norms are the
    errors of :func:`pose_errors`; their components show which way a regressor errs (about the camera's y axis
    together with along its x axis: the turn and the sideways step that move an image alike).
    (N, 3, 4) or (N, 12) each -> ((N, 3), (N, 3))."""
    pred, gt = _float64_matrices(pred), _float64_matrices(gt)
    r_gt = project_to_so3(gt[..., :3, :3])
    rot = torch.rad2deg(so3_log(r_gt.transpose(-1, -2) @ project_to_so3(pred[..., :3, :3])))
    step = (r_gt.transpose(-1, -2) @ (pred[..., :3, 3] - gt[..., :3, 3])[..., None])[..., 0]
    return rot, step


def error_medians(t_err_m, r_err_deg) -> tuple[float, float]:
    """Median translation and rotation errors the way the field's tables take them: for an even count, the
    mean of the two middle values (numpy's median; ``torch.median`` returns the lower one). Arrays or tensors."""

    def med(x) -> float:
        x = x.detach().cpu().numpy() if hasattr(x, "detach") else x
        return float(np.median(np.asarray(x, dtype=np.float64)))

    return med(t_err_m), med(r_err_deg)
