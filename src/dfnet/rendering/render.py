"""``render_rays``: the pure volume renderer. The radiance field is passed in as a callable.

A field is ``field_fn(points (N, S, 3), viewdirs (N, 3), cond (N, C) | None) -> FieldOutput``:
``viewdirs`` are unit ray directions, ``cond`` is an optional per-ray conditioning tensor (for
example a histogram or an appearance code) that :func:`render_rays` slices along with the rays when
it renders in chunks. Two hierarchies are offered:

- ``"nerf"`` (the official NeRF-H): ``n_samples`` stratified depths for the coarse field, then
  ``n_importance`` depths drawn from the coarse weights; the fine field sees all of them sorted;
  spacings ``z[i+1] - z[i]`` with the last one ``last_delta``.
- ``"proposal"`` (interval rendering, mip-NeRF 360 style): ``n_samples`` equal bins for a
  density-only proposal field, then ``n_importance`` bins resampled from its weights; the fine
  field is evaluated at the bin centres only and each sample's spacing is its bin width.

Shapes: N rays, S samples, C conditioning channels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Literal

import torch
from torch import Tensor

from dfnet.rendering.compositing import Composite, composite, composite_nerfw, deltas_from_depths
from dfnet.rendering.sampling import midpoints, sample_pdf, stratified_depths, uniform_bins


@dataclass(frozen=True)
class FieldOutput:
    """What a field returns for a set of samples. Shape: (N, S) densities and beta; (N, S, 3) colours."""

    sigma: Tensor
    """Static density (non-negative)."""
    rgb: Tensor | None = None
    """Static colour in [0, 1]; None for a density-only pass (a proposal field, a coarse net at test time)."""
    sigma_t: Tensor | None = None
    """Transient density (NeRF-W), or None for a static-only field."""
    rgb_t: Tensor | None = None
    """Transient colour."""
    beta: Tensor | None = None
    """Transient uncertainty per sample (before compositing, without ``beta_min``)."""


FieldFn = Callable[[Tensor, Tensor, Tensor | None], FieldOutput]


@dataclass(frozen=True)
class RenderOutput:
    """Per-ray results of :func:`render_rays`. Shape: (N, 3) colours, (N,) scalars, (N, S) per sample."""

    rgb: Tensor
    rgb_static: Tensor
    depth: Tensor
    opacity: Tensor
    weights: Tensor
    """Fine weights (N, S)."""
    z: Tensor
    """Fine sample depths (N, S)."""
    deltas: Tensor
    """Fine sample spacings (N, S)."""
    beta: Tensor | None = None
    """(N,) NeRF-W uncertainty with ``beta_min``, when the field has a transient part."""
    sigma_t: Tensor | None = None
    """(N, S) transient densities of the fine samples (for the NeRF-W density penalty)."""
    coarse_rgb: Tensor | None = None
    """(N, 3) coarse colour, when the coarse field returned colours."""
    coarse_weights: Tensor | None = None
    """(N, Sc) coarse / proposal weights."""
    coarse_edges: Tensor | None = None
    """(N, Sc + 1) proposal bin edges (``"proposal"`` hierarchy)."""
    edges: Tensor | None = None
    """(N, S + 1) fine bin edges (``"proposal"`` hierarchy)."""


def _points(origins: Tensor, dirs: Tensor, z: Tensor) -> Tensor:
    return origins[:, None, :] + dirs[:, None, :] * z[..., None]


def _composite_field(out: FieldOutput, z: Tensor, deltas: Tensor, beta_min: float) -> Composite:
    rgb = out.rgb if out.rgb is not None else torch.zeros(*out.sigma.shape, 3, dtype=z.dtype, device=z.device)
    if out.sigma_t is None:
        return composite(out.sigma, rgb, z, deltas)
    return composite_nerfw(out.sigma, rgb, out.sigma_t, out.rgb_t, out.beta, z, deltas, beta_min=beta_min)


def _render_chunk(
    origins,
    dirs,
    near,
    far,
    field_fn,
    cond,
    *,
    coarse_fn,
    n_samples,
    n_importance,
    hierarchy,
    perturb,
    generator,
    last_delta,
    beta_min,
) -> RenderOutput:
    viewdirs = dirs / dirs.norm(dim=-1, keepdim=True)
    extra: dict = {}
    if hierarchy == "nerf":
        z = stratified_depths(near, far, n_samples, perturb=perturb, generator=generator)
        if coarse_fn is not None:
            out_c = coarse_fn(_points(origins, dirs, z), viewdirs, cond)
            comp_c = _composite_field(out_c, z, deltas_from_depths(z, last_delta), beta_min)
            extra.update(coarse_weights=comp_c.weights, coarse_rgb=comp_c.rgb if out_c.rgb is not None else None)
            if n_importance > 0:
                z_f = sample_pdf(
                    midpoints(z), comp_c.weights[:, 1:-1], n_importance, det=not perturb, generator=generator
                )
                z = torch.cat([z, z_f], dim=-1).sort(dim=-1).values
        deltas = deltas_from_depths(z, last_delta)
    elif hierarchy == "proposal":
        edges = uniform_bins(near, far, n_samples, perturb=perturb, generator=generator)
        if coarse_fn is not None:
            z_c = midpoints(edges)
            out_c = coarse_fn(_points(origins, dirs, z_c), viewdirs, cond)
            comp_c = _composite_field(out_c, z_c, edges.diff(dim=-1), beta_min)
            extra.update(coarse_weights=comp_c.weights, coarse_edges=edges)
            edges = sample_pdf(
                edges, comp_c.weights, n_importance + 1, det=not perturb, generator=generator, stratified=True
            )
        z, deltas = midpoints(edges), edges.diff(dim=-1)
        extra["edges"] = edges
    else:
        raise ValueError(f"unknown hierarchy {hierarchy!r}; expected 'nerf' or 'proposal'")
    out = field_fn(_points(origins, dirs, z), viewdirs, cond)
    comp = _composite_field(out, z, deltas, beta_min)
    return RenderOutput(
        rgb=comp.rgb,
        rgb_static=comp.rgb_static,
        depth=comp.depth,
        opacity=comp.opacity,
        weights=comp.weights,
        z=z,
        deltas=deltas,
        beta=comp.beta,
        sigma_t=out.sigma_t,
        **extra,
    )


def _as_ray_tensor(v: float | Tensor, like: Tensor) -> Tensor:
    if isinstance(v, Tensor):
        return v.to(dtype=like.dtype, device=like.device).expand(like.shape[0])
    return torch.full((like.shape[0],), float(v), dtype=like.dtype, device=like.device)


def render_rays(
    origins: Tensor,
    dirs: Tensor,
    near: float | Tensor,
    far: float | Tensor,
    field_fn: FieldFn,
    *,
    cond: Tensor | None = None,
    coarse_fn: FieldFn | None = None,
    n_samples: int = 64,
    n_importance: int = 0,
    hierarchy: Literal["nerf", "proposal"] = "nerf",
    perturb: bool = False,
    generator: torch.Generator | None = None,
    chunk: int | None = None,
    last_delta: float = 100.0,
    beta_min: float = 0.1,
) -> RenderOutput:
    """Render rays through ``field_fn`` (see the module docstring for the two hierarchies).

    ``perturb`` jitters the samples (training); without it rendering is deterministic (test time).
    ``chunk`` renders that many rays at a time and concatenates the results (same values as one
    pass; gradients still flow). ``near``/``far`` are ray parameters: floats or per-ray tensors.
    Shape: origins, dirs (N, 3); near, far scalar or (N,); cond (N, C) or None -> :class:`RenderOutput`.
    """
    near_n, far_n = _as_ray_tensor(near, origins), _as_ray_tensor(far, origins)
    kw = dict(
        coarse_fn=coarse_fn,
        n_samples=n_samples,
        n_importance=n_importance,
        hierarchy=hierarchy,
        perturb=perturb,
        generator=generator,
        last_delta=last_delta,
        beta_min=beta_min,
    )
    n = origins.shape[0]
    if chunk is None or chunk >= n:
        return _render_chunk(origins, dirs, near_n, far_n, field_fn, cond, **kw)
    parts = []
    for s in range(0, n, chunk):
        sl = slice(s, s + chunk)
        parts.append(
            _render_chunk(
                origins[sl], dirs[sl], near_n[sl], far_n[sl], field_fn, None if cond is None else cond[sl], **kw
            )
        )
    merged = {}
    for f in fields(RenderOutput):
        vals = [getattr(p, f.name) for p in parts]
        merged[f.name] = None if vals[0] is None else torch.cat(vals, dim=0)
    return RenderOutput(**merged)
