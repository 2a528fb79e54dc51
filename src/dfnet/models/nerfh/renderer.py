"""``NerfRenderer``: a trained NeRF-H behind the interface later stages use, and ``load_nerf``.

``render(world_from_cam_apr (B, 3, 4), intrinsics (B, 4), hw, hist (B, K)) -> (B, 3, H, W)``: poses in
the **APR frame** (converted with ``normalization.nerf_from_apr`` inside autograd), intrinsics for an
image of size ``hw``, rays through pixel centres with OpenGL camera axes. Rendering is deterministic;
gradients reach the pose (the field's own parameters are frozen by :func:`load_nerf`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor

from dfnet.checkpoint import load_checkpoint
from dfnet.data.normalization import Normalization
from dfnet.errors import CheckpointError
from dfnet.geometry import camera_rays, pixel_grid
from dfnet.models.nerfh.appearance import Appearance, apply_exposure, match_exposure
from dfnet.models.nerfh.field import RadianceField
from dfnet.models.nerfh.grid import GridField, GridFieldConfig
from dfnet.models.nerfh.mlp import MlpField
from dfnet.rendering import RenderOutput

FieldKind = Literal["grid", "mlp"]


def build_field(spec: dict[str, Any]) -> RadianceField:
    """A fresh field from its spec: ``field`` ('grid' | 'mlp'), ``appearance``, ``mapping``, ``n_bins``,
    ``n_frames``, and for the grid ``aabb`` ((2, 3) NeRF-frame box) and ``grid`` (GridFieldConfig fields)."""
    app = Appearance(
        spec["appearance"],
        spec.get("mapping", "lookup"),
        n_bins=int(spec.get("n_bins", 10)),
        n_frames=int(spec.get("n_frames", 0)),
    )
    if spec["field"] == "mlp":
        return MlpField(app, width=int(spec.get("width", 128)))
    if spec["field"] == "grid":
        raw = dict(spec.get("grid", {}))
        names = {f.name: f for f in dataclasses.fields(GridFieldConfig)}
        cfg = GridFieldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items() if k in names})
        return GridField(app, torch.tensor(spec["aabb"], dtype=torch.float32), cfg)
    raise CheckpointError(f"unknown field kind {spec['field']!r}; expected 'grid' or 'mlp'")


class NerfRenderer:
    """A trained field plus its frame normalisation (see the module docstring)."""

    def __init__(
        self, field: RadianceField, normalization: Normalization, *, chunk: int = 16384, transient_at_test: bool = True
    ):
        self.field = field
        self.normalization = normalization
        self.chunk = chunk
        self.transient_at_test = transient_at_test
        """Return static + transient colour (the official behaviour) rather than the static part only."""

    @property
    def device(self) -> torch.device:
        return next(self.field.parameters()).device

    def render_rays_nerf(
        self, world_from_cam_nerf: Tensor, intrinsics: Tensor, hw: tuple[int, int], hist: Tensor
    ) -> RenderOutput:
        """Render every pixel of B cameras given in the NeRF frame; results flattened to (B * H * W) rays."""
        h, w = int(hw[0]), int(hw[1])
        px = pixel_grid(h, w, device=world_from_cam_nerf.device, dtype=world_from_cam_nerf.dtype)
        o, d = camera_rays(world_from_cam_nerf, intrinsics.to(world_from_cam_nerf.dtype), px, convention="opengl")
        b = world_from_cam_nerf.shape[0]
        hist_rays = hist.to(world_from_cam_nerf.dtype)[:, None, :].expand(b, h * w, -1).reshape(b * h * w, -1)
        norm = self.normalization
        return self.field.render(
            o.reshape(-1, 3),
            d.reshape(-1, 3),
            hist_rays,
            None,
            near=norm.near,
            far=norm.far,
            perturb=False,
            chunk=self.chunk,
        )

    def render(self, world_from_cam_apr: Tensor, intrinsics: Tensor, hw: tuple[int, int], hist: Tensor) -> Tensor:
        """Images of B cameras. Shape: (B, 3, 4) APR poses, (B, 4) intrinsics at ``hw``, (B, K) histograms
        -> (B, 3, H, W) in [0, 1]. Differentiable in the pose."""
        if world_from_cam_apr.dim() != 3 or world_from_cam_apr.shape[-2:] != (3, 4):
            raise ValueError(f"expected poses of shape (B, 3, 4), got {tuple(world_from_cam_apr.shape)}")
        pose_nerf = self.normalization.nerf_from_apr(world_from_cam_apr)
        out = self.render_rays_nerf(pose_nerf, intrinsics, hw, hist)
        rgb = out.rgb if self.transient_at_test else out.rgb_static
        b, (h, w) = world_from_cam_apr.shape[0], hw
        img = rgb.reshape(b, int(h), int(w), 3).permute(0, 3, 1, 2)
        if self.field.appearance.needs_matching:
            params = match_exposure(img, hist.to(img.dtype))  # a constant: gradients flow through the render
            img = apply_exposure(
                img.permute(0, 2, 3, 1).reshape(-1, 3), params.repeat_interleave(int(h) * int(w), 0)
            ).reshape(b, int(h), int(w), 3)
            img = img.permute(0, 3, 1, 2)
        return img

    @torch.no_grad()
    def median_depth(self, world_from_cam_apr: Tensor, intrinsics: Tensor, hw: tuple[int, int], hist: Tensor) -> Tensor:
        """Median rendered depth along the optical axis of each camera, in APR-frame units (metres).
        Shape: (B, 3, 4), (B, 4) at ``hw``, (B, K) -> (B,)."""
        out = self.render_rays_nerf(self.normalization.nerf_from_apr(world_from_cam_apr), intrinsics, hw, hist)
        depth = out.depth.reshape(world_from_cam_apr.shape[0], -1).median(-1).values
        return depth * self.normalization.metres_per_nerf_unit


def load_nerf(run: str | Path, device: str | torch.device = "cpu") -> NerfRenderer:
    """Load ``RUN/model.pt`` (or ``RUN/checkpoint.pt`` when training has not finished) and
    ``RUN/normalization.json`` as a frozen, eval-mode :class:`NerfRenderer` on ``device``."""
    run = Path(run)
    path = run / "model.pt"
    if not path.is_file():
        path = run / "checkpoint.pt"
    payload = load_checkpoint(path, map_location="cpu")
    if "field_spec" not in payload or "model" not in payload:
        raise CheckpointError(f"{path}: not a NeRF-H checkpoint (no field_spec/model)")
    field = build_field(payload["field_spec"])
    try:
        field.load_state_dict(payload["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit the saved field spec: {e}") from None
    norm_path = run / "normalization.json"
    if not norm_path.is_file():
        raise CheckpointError(f"{run}: no normalization.json")
    field.to(device).eval().requires_grad_(False)
    return NerfRenderer(
        field,
        Normalization.load(norm_path),
        transient_at_test=bool(payload["field_spec"].get("transient_at_test", True)),
    )
