import math

import pytest
import torch

from dfnet.errors import ConfigError
from dfnet.localization.matching import (
    MatchingConfig,
    check_photometric_weight,
    cosine_loss_per_channel,
    cosine_loss_per_pixel,
    feature_loss,
    low_res_hw,
    matching_loss,
    photometric_loss,
    render_for_matching,
)
from tests.training.dm_fakes import ConvFeatures

pytestmark = pytest.mark.usefixtures("one_thread")


def test_identical_inputs_give_zero_for_both_forms():
    a = torch.randn(2, 5, 4, 6, dtype=torch.float64)
    assert torch.allclose(cosine_loss_per_pixel(a, a.clone()), torch.zeros(2, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(cosine_loss_per_channel(a, a.clone()), torch.zeros(2, dtype=torch.float64), atol=1e-12)
    # scale invariance: cosine ignores the magnitude
    assert torch.allclose(cosine_loss_per_pixel(a, 3.0 * a), torch.zeros(2, dtype=torch.float64), atol=1e-12)


def test_orthogonal_inputs_give_one():
    # per pixel: channel vectors (1, 0) against (0, 1) at every location
    a = torch.zeros(1, 2, 3, 3)
    b = torch.zeros(1, 2, 3, 3)
    a[:, 0] = 1.0
    b[:, 1] = 1.0
    assert cosine_loss_per_pixel(a, b).item() == pytest.approx(1.0)
    # per channel: each channel's spatial map lives on disjoint pixels
    c = torch.zeros(1, 2, 2, 4)
    d = torch.zeros(1, 2, 2, 4)
    c[..., :2] = 1.0
    d[..., 2:] = 1.0
    assert cosine_loss_per_channel(c, d).item() == pytest.approx(1.0)
    # anti-parallel gives 2
    assert cosine_loss_per_pixel(a, -a).item() == pytest.approx(2.0)


def test_hand_computed_values_and_the_two_forms_differ():
    # two locations, two channels: real m = (1,0), (0,1); rendered m~ = (1,1), (0,1)
    real = torch.tensor([[1.0, 0.0], [0.0, 1.0]]).T.reshape(1, 2, 1, 2)
    rend = torch.tensor([[1.0, 1.0], [0.0, 1.0]]).T.reshape(1, 2, 1, 2)
    # per pixel: cos = 1/sqrt(2) and 1 -> loss 1 - (1/sqrt(2) + 1)/2
    assert cosine_loss_per_pixel(real, rend).item() == pytest.approx(1 - (1 / math.sqrt(2) + 1) / 2)
    # per channel: channel 0 maps (1, 0) vs (1, 0) -> 1; channel 1 maps (0, 1) vs (1, 1) -> 1/sqrt(2)
    assert cosine_loss_per_channel(real, rend).item() == pytest.approx(1 - (1 + 1 / math.sqrt(2)) / 2)
    # a per-pixel brightness change: per-pixel cosine is blind to it, per-channel is not
    scale = torch.tensor([1.0, 4.0]).reshape(1, 1, 1, 2)
    a = torch.tensor([[1.0, 2.0], [3.0, 1.0]]).reshape(1, 2, 1, 2)
    assert cosine_loss_per_pixel(a, a * scale).item() == pytest.approx(0.0, abs=1e-7)
    assert cosine_loss_per_channel(a, a * scale).item() > 0.05


def test_zero_features_are_finite():
    z = torch.zeros(1, 3, 2, 2)
    assert cosine_loss_per_pixel(z, z).item() == pytest.approx(1.0)
    assert cosine_loss_per_channel(z, torch.ones_like(z)).item() == pytest.approx(1.0)


def test_feature_loss_averages_levels():
    a = torch.zeros(1, 2, 1, 1)
    a[:, 0] = 1
    b = torch.zeros(1, 2, 1, 1)
    b[:, 1] = 1
    out = feature_loss([a, a], [a, b], form="per_pixel")
    assert out.shape == (1,) and out.item() == pytest.approx(0.5)
    with pytest.raises(ValueError):
        feature_loss([a], [a, b])


def test_photometric_loss_values():
    real = torch.zeros(2, 3, 2, 2)
    rend = torch.full((2, 3, 2, 2), 0.5)
    rend[1] = -1.0
    assert photometric_loss(real, rend).tolist() == pytest.approx([0.25, 1.0])
    assert photometric_loss(real, rend, "l1").tolist() == pytest.approx([0.5, 1.0])


def test_render_for_matching_renders_small_and_upsamples():
    seen = {}

    def render(pose, k, hw, hist):
        seen["k"], seen["hw"] = k, hw
        return torch.full((pose.shape[0], 3, *hw), 0.3)

    k = torch.tensor([[80.0, 80.0, 40.0, 30.0]])
    out = render_for_matching(render, torch.eye(3, 4)[None], k, (60, 80), torch.ones(1, 10) / 10, 0.25)
    assert seen["hw"] == (15, 20) == low_res_hw((60, 80), 0.25)
    assert torch.allclose(seen["k"], torch.tensor([[20.0, 20.0, 10.0, 7.5]]))
    assert out.shape == (1, 3, 60, 80) and torch.allclose(out, torch.full_like(out, 0.3), atol=1e-6)


def test_matching_loss_feature_and_photometric():
    model = ConvFeatures().eval()
    img = torch.rand(2, 3, 8, 8)
    cfg = MatchingConfig()
    assert torch.allclose(matching_loss(model, img, img.clone(), cfg), torch.zeros(2), atol=1e-5)
    other = torch.rand(2, 3, 8, 8)
    assert (matching_loss(model, img, other, cfg) > 0.01).all()
    photo = MatchingConfig(matching="photometric")
    assert torch.allclose(matching_loss(None, img, other, photo), (img - other).square().flatten(1).mean(1))


def test_photometric_weight_adds_the_rgb_error_to_feature_matching_only():
    model = ConvFeatures().eval()
    img, other = torch.rand(2, 3, 8, 8), torch.rand(2, 3, 8, 8)
    feature = matching_loss(model, img, other, MatchingConfig())
    combined = matching_loss(model, img, other, MatchingConfig(photometric_weight=30.0))
    assert torch.allclose(combined, feature + 30.0 * photometric_loss(img, other))
    check_photometric_weight(0.0, "photometric")
    with pytest.raises(ConfigError, match="feature matching, not photometric"):
        check_photometric_weight(1.0, "photometric")
    with pytest.raises(ConfigError, match="-1"):
        check_photometric_weight(-1.0, "feature")
