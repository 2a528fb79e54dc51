"""Sampling properties, positional encoding layout and grid lookups."""

import torch

from dfnet.rendering import (
    plane_features,
    positional_encoding,
    positional_encoding_dim,
    sample_pdf,
    stratified_depths,
    total_variation,
    uniform_bins,
    volume_features,
)


def test_stratified_depths_deterministic_and_jittered():
    near, far = torch.tensor([1.0, 2.0]), torch.tensor([3.0, 6.0])
    z = stratified_depths(near, far, 5, perturb=False)
    assert torch.allclose(z[0], torch.tensor([1.0, 1.5, 2.0, 2.5, 3.0]))
    g = torch.Generator().manual_seed(1)
    zp = stratified_depths(near, far, 5, perturb=True, generator=g)
    mids = 0.5 * (z[:, 1:] + z[:, :-1])
    lower = torch.cat([z[:, :1], mids], -1)
    upper = torch.cat([mids, z[:, -1:]], -1)
    assert torch.all(zp >= lower) and torch.all(zp <= upper) and not torch.equal(zp, z)


def test_uniform_bins_cover_range_sorted():
    near, far = torch.zeros(100), torch.full((100,), 2.0)
    e = uniform_bins(near, far, 8, perturb=True, generator=torch.Generator().manual_seed(0))
    assert e.shape == (100, 9)
    assert torch.all(e[:, 0] == 0) and torch.all(e[:, -1] == 2) and torch.all(e.diff(dim=-1) >= 0)


def test_sample_pdf_det_uniform_is_linspace_and_delta_concentrates():
    bins = torch.linspace(0, 1, 11).expand(3, -1)
    s = sample_pdf(bins, torch.ones(3, 10), 5, det=True)
    assert torch.allclose(s[0], torch.linspace(0, 1, 5), atol=1e-5)
    w = torch.zeros(3, 10)
    w[:, 7] = 1.0
    s = sample_pdf(bins, w, 50, det=False, generator=torch.Generator().manual_seed(0))
    inside = ((s >= 0.7) & (s <= 0.8)).float().mean()
    assert inside > 0.99


def test_sample_pdf_matches_histogram():
    bins = torch.linspace(0, 4, 5).unsqueeze(0)
    w = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    s = sample_pdf(bins, w, 40000, det=False, generator=torch.Generator().manual_seed(0), stratified=True)
    counts = torch.histc(s, bins=4, min=0, max=4) / s.numel()
    assert torch.allclose(counts, w[0] / 10, atol=2e-3)
    assert torch.all(s.diff(dim=-1) >= 0)


def test_positional_encoding_official_layout():
    x = torch.tensor([[0.3, -1.0, 2.0]])
    e = positional_encoding(x, 4)
    assert e.shape[-1] == positional_encoding_dim(3, 4) == 27 and positional_encoding_dim(3, 10) == 63
    assert torch.equal(e[:, :3], x)
    assert torch.allclose(e[:, 3:6], torch.sin(x)) and torch.allclose(e[:, 6:9], torch.cos(x))
    assert torch.allclose(e[:, 9:12], torch.sin(2 * x)) and torch.allclose(e[:, 24:27], torch.cos(8 * x))


def test_plane_features_bilinear_exact_on_linear_planes():
    r = 5
    lin = torch.linspace(-1, 1, r)
    # plane value = 2 * first coordinate + 3 * second coordinate of the pair (bilinear reproduces it exactly)
    plane = (2 * lin[:, None] + 3 * lin[None, :]).expand(3, 1, r, r)
    pts = torch.tensor([[0.1, -0.3, 0.7], [-0.9, 0.25, 0.0]])
    f = plane_features(pts, plane.contiguous())
    for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        assert torch.allclose(f[k, :, 0], 2 * pts[:, i] + 3 * pts[:, j], atol=1e-6)
    vol = (lin[:, None, None] + 10 * lin[None, :, None] + 100 * lin[None, None, :]).unsqueeze(0)
    v = volume_features(pts, vol)
    assert torch.allclose(v[:, 0], pts[:, 0] + 10 * pts[:, 1] + 100 * pts[:, 2], atol=1e-4)


def test_total_variation_of_ramp():
    g = torch.arange(4.0).reshape(1, 1, 1, 4).expand(1, 1, 3, 4)  # steps of 1 along the last axis only
    assert torch.allclose(total_variation(g, 2), torch.tensor(1.0))
