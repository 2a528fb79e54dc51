import pytest
import torch

from dfnet.schedules import half_cosine, set_lr


@pytest.mark.parametrize("final", [0.0, 0.01])
def test_half_cosine_falls_from_one_to_final_through_the_midpoint(final):
    assert half_cosine(0.0, final) == pytest.approx(1.0)
    assert half_cosine(0.5, final) == pytest.approx((1.0 + final) / 2)
    assert half_cosine(1.0, final) == pytest.approx(final)
    assert half_cosine(0.25, final) > half_cosine(0.75, final)


def test_set_lr_gives_every_parameter_group_the_rate():
    a, b = torch.nn.Parameter(torch.zeros(1)), torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.Adam([{"params": [a], "lr": 1.0}, {"params": [b], "lr": 2.0}])
    set_lr(opt, 0.5)
    assert [g["lr"] for g in opt.param_groups] == [0.5, 0.5]
    set_lr(opt, [0.1, 0.3])  # refinement: rotation and translation, each its own rate
    assert [g["lr"] for g in opt.param_groups] == [0.1, 0.3]
    with pytest.raises(ValueError):
        set_lr(opt, [0.1])
