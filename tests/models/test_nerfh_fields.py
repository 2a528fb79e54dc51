"""NeRF-H fields: the official parameter count, appearance mappings, pose gradients of a render."""

import torch

from dfnet.data.normalization import Normalization
from dfnet.models.nerfh import (
    Appearance,
    GridField,
    GridFieldConfig,
    MlpField,
    NerfRenderer,
    apply_exposure,
    nerfw_loss,
)
from dfnet.rendering import RenderOutput


def _linear(n_in, n_out):
    return n_in * n_out + n_out


def official_nerfh_parameter_count():
    """NeRF-H (NeRF-W in DFNet): computed from the architecture numbers, independently of the code."""
    w, xyz, d, a, t = 128, 63, 27, 50, 20
    trunk = _linear(xyz, w) + 3 * _linear(w, w) + _linear(xyz + w, w) + 3 * _linear(w, w)
    static = _linear(w, 1) + _linear(w, w)  # static_sigma, xyz_encoding_final
    coarse = trunk + static + _linear(w + d, 64) + _linear(64, 3)
    transient = _linear(w + t, 64) + 3 * _linear(64, 64) + _linear(64, 1) + _linear(64, 3) + _linear(64, 1)
    fine = trunk + static + _linear(w + d + a, 64) + _linear(64, 3) + transient
    embeddings = 1000 * 5 + 1000 * 2
    return coarse + fine + embeddings


def test_mlp_parameter_count_equals_official():
    field = MlpField(Appearance("histogram", "lookup"))
    n = sum(p.numel() for p in field.parameters())
    assert n == official_nerfh_parameter_count() == 349_861  # 158,660 coarse + 184,201 fine + 7,000 embeddings


def test_mlp_seed_zero_init_is_deterministic():
    a, b = MlpField(Appearance("none")), MlpField(Appearance("none"))
    assert torch.equal(a.fine.xyz_layers[0].weight, b.fine.xyz_layers[0].weight)


def test_lookup_embedding_is_per_bin_concatenation():
    app = Appearance("histogram", "lookup")
    hist = torch.tensor([[0.5, 0.5] + [0.0] * 8])
    codes = app(hist)
    assert codes.static.shape == (1, 50) and codes.transient.shape == (1, 20)
    assert torch.equal(codes.static[0, :5], app.embedding_a.weight[50])
    assert torch.equal(codes.static[0, 10:15], app.embedding_a.weight[0])


def test_frame_fallback_is_mean_code_and_exposure_transform():
    app = Appearance("frame", n_frames=3)
    mean = app(torch.zeros(2, 10), None).static
    assert torch.allclose(mean[0], app.frame_a.weight.mean(0))
    rgb = torch.tensor([[0.25, 0.5, 1.0]])
    params = torch.tensor([[0.0, 0.0, 0.0, 0.6931471805599453, 0.0, 0.0]])  # gamma 2 on red
    assert torch.allclose(apply_exposure(rgb, params), torch.tensor([[0.0625, 0.5, 1.0]]), atol=1e-6)
    expo = Appearance("histogram", "exposure")
    assert expo(torch.full((4, 10), 0.1)).exposure.abs().max() == 0  # starts as the identity


def test_nerfw_loss_terms_by_hand():
    rgb = torch.tensor([[0.5, 0.5, 0.5]])
    target = torch.tensor([[0.0, 0.5, 0.5]])
    out = RenderOutput(
        rgb=rgb,
        rgb_static=rgb,
        depth=torch.zeros(1),
        opacity=torch.ones(1),
        weights=torch.ones(1, 2),
        z=torch.zeros(1, 2),
        deltas=torch.ones(1, 2),
        beta=torch.tensor([0.5]),
        sigma_t=torch.tensor([[1.0, 3.0]]),
        coarse_rgb=target,
    )
    loss, terms = nerfw_loss(out, target)
    assert torch.isclose(terms["fine"], torch.tensor(0.25 / 3 / (2 * 0.25)))
    assert torch.isclose(terms["beta"], torch.tensor(3 + torch.log(torch.tensor(0.5)).item()))
    assert torch.isclose(terms["sigma_t"], torch.tensor(0.02)) and terms["coarse"] == 0
    assert torch.isclose(loss, terms["fine"] + terms["beta"] + terms["sigma_t"])


def _tiny_renderer(dtype=torch.float64):
    cfg = GridFieldConfig(resolutions=(8,), channels=4, hidden=8, proposal_resolution=8, n_proposal=8, n_samples=6)
    field = GridField(Appearance("histogram", "exposure"), torch.tensor([[-1.0] * 3, [1.0] * 3]), cfg)
    with torch.no_grad():  # a smooth, non-trivial field
        for p in field.planes:
            p.copy_(torch.rand(p.shape, generator=torch.Generator().manual_seed(1)) * 0.5 + 0.5)
    field = field.to(dtype).eval().requires_grad_(False)
    norm = Normalization.identity(near=0.1, far=2.0)
    return NerfRenderer(field, norm)


def test_render_shape_and_finite_difference_pose_gradient():
    r = _tiny_renderer()
    pose = torch.eye(3, 4, dtype=torch.float64).unsqueeze(0)
    pose[0, :, 3] = torch.tensor([0.1, -0.05, 0.6])
    k = torch.tensor([[4.0, 4.0, 2.0, 1.5]], dtype=torch.float64)
    hist = torch.full((1, 10), 0.1, dtype=torch.float64)
    img = r.render(pose, k, (3, 4), hist)
    assert img.shape == (1, 3, 3, 4)
    # deterministic at test time
    assert torch.equal(img, r.render(pose, k, (3, 4), hist))
    weights = torch.rand(1, 3, 3, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    pose.requires_grad_()
    (r.render(pose, k, (3, 4), hist) * weights).sum().backward()
    grad = pose.grad[0, :, 3]
    eps = 1e-6
    for i in range(3):
        dp = torch.zeros_like(pose.detach())
        dp[0, i, 3] = eps
        fd = (
            (r.render(pose.detach() + dp, k, (3, 4), hist) * weights).sum()
            - (r.render(pose.detach() - dp, k, (3, 4), hist) * weights).sum()
        ) / (2 * eps)
        assert abs(fd.item() - grad[i].item()) < 1e-5 * max(1.0, abs(fd.item())), (i, fd.item(), grad[i].item())
    assert grad.abs().max() > 0


def test_match_exposure_recovers_a_known_exposure():
    from dfnet.data.images import luma_histogram
    from dfnet.models.nerfh import match_exposure

    img = torch.rand(2, 3, 30, 40, generator=torch.Generator().manual_seed(0)) ** 2
    true = torch.tensor([[0.4] * 3 + [0.0] * 3, [-0.5] * 3 + [-0.15] * 3])
    flat = lambda x: x.permute(0, 2, 3, 1).reshape(-1, 3)  # noqa: E731
    target = apply_exposure(flat(img), true.repeat_interleave(1200, 0))
    found = match_exposure(img, luma_histogram(target.reshape(2, 30, 40, 3).permute(0, 3, 1, 2)))
    err = (apply_exposure(flat(img), found.repeat_interleave(1200, 0)) - target).square().mean()
    assert -10 * torch.log10(err) > 28


def test_match_mapping_uses_frame_exposure_in_training_and_matching_at_render():
    app = Appearance("histogram", "match", n_frames=4)
    codes = app(torch.full((3, 10), 0.1), torch.tensor([0, 1, 3]))
    assert codes.exposure.shape == (3, 6) and codes.exposure.abs().max() == 0
    assert app(torch.full((3, 10), 0.1)).exposure is None and app.needs_matching
