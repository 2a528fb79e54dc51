"""Exponential maps for small pose updates (test-time refinement optimises a twist)."""

from __future__ import annotations

import torch
from torch import Tensor


def _skew(w: Tensor) -> Tensor:
    zero = torch.zeros_like(w[..., 0])
    x, y, z = w.unbind(-1)
    return torch.stack(
        [torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1), torch.stack([-y, x, zero], -1)], -2
    )


def so3_exp(omega: Tensor) -> Tensor:
    """Rotation matrix from an axis-angle vector (radians), Rodrigues' formula, smooth at 0. (..., 3) -> (..., 3, 3)."""
    theta2 = (omega * omega).sum(-1, keepdim=True)[..., None]
    theta = theta2.clamp(min=1e-12).sqrt()
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp(min=1e-12))
    k = _skew(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device).expand_as(k)
    return eye + a * k + b * (k @ k)


def rotation_vee(r: Tensor) -> Tensor:
    """``r - r^T`` of a rotation matrix as a vector: its unit axis times twice the sine of its angle.
    (..., 3, 3) -> (..., 3)."""
    return torch.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)


def so3_log(r: Tensor) -> Tensor:
    """Axis-angle vector (radians) of a rotation matrix, the inverse of :func:`so3_exp` for angles below 180
    degrees. (..., 3, 3) -> (..., 3)."""
    vee = rotation_vee(r)
    sin = vee.norm(dim=-1, keepdim=True) / 2
    cos = ((r.diagonal(dim1=-2, dim2=-1).sum(-1, keepdim=True) - 1) / 2).clamp(-1, 1)
    theta = torch.atan2(sin, cos)
    scale = torch.where(theta < 1e-6, 0.5 + theta * theta / 12, theta / (2 * sin.clamp(min=1e-12)))
    return vee * scale


def se3_exp(xi: Tensor) -> Tensor:
    """Rigid transform from a twist ``(omega, v)`` (rotation first, radians then metres). (..., 6) -> (..., 3, 4).

    The translation uses the left Jacobian so the map is the true SE(3) exponential.
    """
    omega, v = xi[..., :3], xi[..., 3:]
    theta2 = (omega * omega).sum(-1, keepdim=True)[..., None]
    theta = theta2.clamp(min=1e-12).sqrt()
    small = theta2 < 1e-8
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp(min=1e-12))
    c = torch.where(small, 1 / 6 - theta2 / 120, (theta - torch.sin(theta)) / (theta2 * theta).clamp(min=1e-12))
    k = _skew(omega)
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device).expand_as(k)
    jac = eye + b * k + c * (k @ k)
    return torch.cat([so3_exp(omega), (jac @ v.unsqueeze(-1))], dim=-1)


def pivot_update(xi: Tensor, depth: Tensor | float) -> Tensor:
    """Camera-frame update from ``xi = (omega, v)`` that rotates about a point on the optical axis.

    The camera turns by ``so3_exp(omega)`` about the point ``p = (0, 0, -depth)`` (``depth`` metres in
    front of the camera, OpenGL axes), then moves by ``v`` (camera axes, metres). Apply it on the right:
    ``world_from_cam @ pivot_update(xi, d)``. With ``depth`` at the scene's depth the rotation part orbits
    the scene point the camera looks at (it changes only the parallax) and the translation part shifts the
    whole image, so the two are far less correlated in a photometric loss than a rotation about the camera
    centre and a translation are. ``depth`` 0 gives the plain update ``[so3_exp(omega) | v]``.
    Shape: (..., 6) and a scalar or (...) depth -> (..., 3, 4).
    """
    rot = so3_exp(xi[..., :3])
    p = torch.zeros_like(xi[..., 3:])
    p[..., 2] = -torch.as_tensor(depth, dtype=xi.dtype, device=xi.device)
    t = p - (rot @ p.unsqueeze(-1)).squeeze(-1) + xi[..., 3:]
    return torch.cat([rot, t.unsqueeze(-1)], dim=-1)
