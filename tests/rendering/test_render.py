"""render_rays and compositing against analytic fields whose renders are known in closed form."""

import math

import torch

from dfnet.rendering import FieldOutput, composite_nerfw, deltas_from_depths, render_rays

A, B, S, COLOUR = 2.0, 3.0, 1.5, (0.2, 0.6, 0.9)


def slab_field(points, viewdirs, cond):
    """Density S between depths A and B along z (rays run along +z from the origin), colour COLOUR."""
    inside = (points[..., 2] >= A) & (points[..., 2] <= B)
    sigma = torch.where(inside, torch.full_like(points[..., 2], S), torch.zeros_like(points[..., 2]))
    rgb = torch.tensor(COLOUR, dtype=points.dtype).expand(*points.shape[:-1], 3)
    return FieldOutput(sigma=sigma, rgb=rgb)


def _rays(n=4, dtype=torch.float64):
    o = torch.zeros(n, 3, dtype=dtype)
    d = torch.zeros(n, 3, dtype=dtype)
    d[:, 2] = 1.0
    return o, d


def test_slab_opacity_colour_depth_interval_rendering_exact():
    o, d = _rays()
    # bins of width 0.01 over [0, 5]: the slab [2, 3] is a union of whole bins, so the integral is exact.
    out = render_rays(o, d, 0.0, 5.0, slab_field, n_samples=500, hierarchy="proposal")
    opacity = 1 - math.exp(-S * (B - A))
    assert torch.allclose(out.opacity, torch.full((4,), opacity, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(out.rgb, torch.tensor(COLOUR, dtype=torch.float64) * opacity, atol=1e-9)
    length = B - A
    depth = A * opacity + (1 / S - math.exp(-S * length) * (length + 1 / S))
    assert torch.allclose(out.depth, torch.full((4,), depth, dtype=torch.float64), atol=1e-4)


def test_slab_official_point_sampling_converges():
    o, d = _rays()
    out = render_rays(o, d, 0.0, 5.0, slab_field, n_samples=2001, hierarchy="nerf")
    assert abs(out.opacity[0].item() - (1 - math.exp(-S * (B - A)))) < 5e-3


def test_empty_field_renders_nothing_and_last_delta_makes_far_wall_opaque():
    o, d = _rays()

    def far_wall(p, v, c):
        sigma = (p[..., 2] >= 4.999).to(p.dtype) * 1.0
        return FieldOutput(sigma=sigma, rgb=torch.ones(*p.shape[:-1], 3, dtype=p.dtype))

    out = render_rays(o, d, 0.0, 5.0, far_wall, n_samples=11)
    # only the last sample (z = 5) has density; its spacing is the official 100 -> alpha = 1 - e^-100
    assert torch.allclose(out.opacity, torch.ones(4, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(out.depth, torch.full((4,), 5.0, dtype=torch.float64))
    empty = render_rays(
        o,
        d,
        0.0,
        5.0,
        lambda p, v, c: FieldOutput(
            sigma=torch.zeros(p.shape[:-1], dtype=p.dtype), rgb=torch.ones(*p.shape[:-1], 3, dtype=p.dtype)
        ),
    )
    assert empty.opacity.abs().max() == 0 and empty.rgb.abs().max() == 0


def test_nerfw_transient_only_beta_composited_then_beta_min():
    z = torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    deltas = deltas_from_depths(z, 100.0)  # [1, 100]
    zero = torch.zeros(1, 2, dtype=torch.float64)
    sigma_t = torch.tensor([[math.log(2.0), 0.0]], dtype=torch.float64)  # alpha_t = 0.5 at the first sample
    rgb_t = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]], dtype=torch.float64)
    beta = torch.tensor([[2.0, 7.0]], dtype=torch.float64)
    out = composite_nerfw(
        zero, torch.zeros(1, 2, 3, dtype=torch.float64), sigma_t, rgb_t, beta, z, deltas, beta_min=0.1
    )
    assert torch.allclose(out.rgb, torch.tensor([[0.5, 0.0, 0.0]], dtype=torch.float64))
    assert torch.allclose(out.beta, torch.tensor([0.5 * 2.0 + 0.1], dtype=torch.float64))
    assert out.rgb_static.abs().max() == 0


def test_nerfw_static_and_transient_share_transmittance():
    z = torch.tensor([[1.0, 2.0]], dtype=torch.float64)
    deltas = torch.tensor([[1.0, 1.0]], dtype=torch.float64)
    ln2 = math.log(2.0)
    sigma_s = torch.tensor([[ln2, 0.0]], dtype=torch.float64)  # static opacity 0.5 in front
    sigma_t = torch.tensor([[0.0, 1e9]], dtype=torch.float64)  # opaque transient behind
    rgb_s = torch.tensor([[[0.0, 1.0, 0.0]] * 2], dtype=torch.float64)
    rgb_t = torch.tensor([[[1.0, 0.0, 0.0]] * 2], dtype=torch.float64)
    out = composite_nerfw(sigma_s, rgb_s, sigma_t, rgb_t, torch.ones(1, 2, dtype=torch.float64), z, deltas)
    assert torch.allclose(out.rgb, torch.tensor([[0.5, 0.5, 0.0]], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(out.beta, torch.tensor([0.5 + 0.1], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(out.depth, torch.tensor([0.5 * 1 + 0.5 * 2], dtype=torch.float64), atol=1e-9)


def _random_field(points, viewdirs, cond):
    s = torch.sin(points.sum(-1) * 3.0) + 1.0
    rgb = torch.sigmoid(points * cond[:, None, :1])
    return FieldOutput(sigma=s, rgb=rgb, sigma_t=0.3 * s, rgb_t=1 - rgb, beta=s + 0.5)


def test_chunking_equals_single_pass_both_hierarchies():
    g = torch.Generator().manual_seed(0)
    o = torch.randn(37, 3, generator=g, dtype=torch.float64)
    d = torch.randn(37, 3, generator=g, dtype=torch.float64)
    cond = torch.rand(37, 2, generator=g, dtype=torch.float64)
    for hierarchy in ("nerf", "proposal"):
        kw = dict(cond=cond, coarse_fn=_random_field, n_samples=16, n_importance=8, hierarchy=hierarchy)
        full = render_rays(o, d, 0.5, 3.0, _random_field, **kw)
        chunked = render_rays(o, d, 0.5, 3.0, _random_field, chunk=10, **kw)
        for name in ("rgb", "depth", "opacity", "beta", "weights", "z", "coarse_weights"):
            assert torch.allclose(getattr(full, name), getattr(chunked, name), atol=1e-12), (hierarchy, name)
        assert full.weights.shape == ((37, 24) if hierarchy == "nerf" else (37, 8))


def test_importance_samples_concentrate_on_the_slab():
    o, d = _rays(2)
    out = render_rays(o, d, 0.0, 5.0, slab_field, coarse_fn=slab_field, n_samples=64, n_importance=64)
    z = out.z[:, :]
    fine_inside = ((z >= A - 0.1) & (z <= B + 0.1)).float().mean()
    assert fine_inside > 0.5  # 64 of 128 are uniform (1/5 inside); the importance half lands on the slab
    assert torch.all(z.diff(dim=-1) >= 0)
