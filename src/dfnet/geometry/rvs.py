"""Random view synthesis (paper section 3.3): perturbed virtual camera poses around training poses."""

from __future__ import annotations

import torch
from torch import Tensor


def rotation_about_world_axes(angles_deg: Tensor) -> Tensor:
    """``R_z(c) @ R_y(b) @ R_x(a)`` for angles (a, b, c) in degrees: x first, then y, then z.

    Shape: (..., 3) -> (..., 3, 3).
    """
    a, b, c = torch.deg2rad(angles_deg).unbind(-1)
    zero, one = torch.zeros_like(a), torch.ones_like(a)

    def mat(rows):
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    rx = mat([[one, zero, zero], [zero, a.cos(), -a.sin()], [zero, a.sin(), a.cos()]])
    ry = mat([[b.cos(), zero, b.sin()], [zero, one, zero], [-b.sin(), zero, b.cos()]])
    rz = mat([[c.cos(), -c.sin(), zero], [c.sin(), c.cos(), zero], [zero, zero, one]])
    return rz @ ry @ rx


def perturb_poses(
    world_from_cam: Tensor,
    *,
    trans_max: float,
    rot_max_deg: float,
    d_max: float,
    generator: torch.Generator | None = None,
    bounds: tuple[Tensor, Tensor] | None = None,
) -> Tensor:
    """One virtual pose per input pose, as the paper's RVS draws them.

    Rotation: three angles uniform in [-rot_max_deg, rot_max_deg], applied about the *world* axes
    (left-multiplied onto the camera rotation; the camera centre is kept). Translation: uniform per
    axis in [-trans_max, trans_max], then clamped per axis to the box of ``bounds`` (min, max camera
    centres; default: those of the input poses) grown by ``d_max``.

    Shape: (N, 3, 4) -> (N, 3, 4), same dtype and device.
    """
    n = world_from_cam.shape[0]
    dev, dt = world_from_cam.device, world_from_cam.dtype
    unit = torch.rand(n, 6, generator=generator, dtype=torch.float64).to(device=dev, dtype=dt) * 2 - 1
    rot = rotation_about_world_axes(unit[:, :3] * rot_max_deg)
    centres = world_from_cam[:, :3, 3]
    lo, hi = bounds if bounds is not None else (centres.min(0).values, centres.max(0).values)
    t = centres + unit[:, 3:] * trans_max
    t = torch.maximum(torch.minimum(t, hi.to(dt) + d_max), lo.to(dt) - d_max)
    r = rot @ world_from_cam[:, :3, :3]
    return torch.cat([r, t.unsqueeze(-1)], dim=-1)
