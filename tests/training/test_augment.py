import torch

from dfnet.training.augment import exposure_jitter, jitter_draws


def test_zero_draws_leave_images_unchanged():
    img = torch.rand(3, 3, 4, 5)
    out = exposure_jitter(img, torch.zeros(3), torch.zeros(3))
    torch.testing.assert_close(out, img)


def test_gain_and_power_act_per_image_and_clip():
    img = torch.full((2, 3, 2, 2), 0.25)
    out = exposure_jitter(img, torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(out[0], torch.full((3, 2, 2), 0.5))  # gain 2
    torch.testing.assert_close(out[1], torch.full((3, 2, 2), 0.0625))  # power 2
    bright = exposure_jitter(torch.full((1, 3, 1, 1), 0.8), torch.tensor([2.0]), torch.tensor([0.0]))
    assert float(bright.max()) == 1.0


def test_draws_are_deterministic_bounded_and_vary_with_the_step():
    a, b = jitter_draws(64, 1.0, seed=3, step=7), jitter_draws(64, 1.0, seed=3, step=7)
    torch.testing.assert_close(a[0], b[0])
    torch.testing.assert_close(a[1], b[1])
    assert float(a[0].abs().max()) <= 1.0 and float(a[1].abs().max()) <= 0.25
    assert float(a[0].std()) > 0.4  # uniform on [-1, 1]: std 0.58
    c = jitter_draws(64, 1.0, seed=3, step=8)
    assert not torch.equal(a[0], c[0])
