"""DFNet losses on hand-made tensors with values worked out by hand."""

import pytest
import torch

from dfnet.training.losses import (
    feature_loss,
    feature_spread,
    map_distance,
    mine_triplet,
    pose_loss,
    triplet_margin,
)


def scalars(values):
    """L=1, C=1, H=W=1 feature maps with one scalar per batch item: (1, B, 1, 1, 1)."""
    return torch.tensor(values, dtype=torch.float64).view(1, -1, 1, 1, 1)


def test_pose_loss_mse_and_l1():
    pred = torch.zeros(2, 12)
    target = torch.zeros(2, 12)
    target[0, 3] = 2.0  # tx of item 0
    target[1, 0] = -1.0  # R00 of item 1
    assert pose_loss(pred, target).item() == pytest.approx((4 + 1) / 24)
    assert pose_loss(pred, target, "l1").item() == pytest.approx((2 + 1) / 24)
    assert pose_loss(pred, target, per_image=True).tolist() == pytest.approx([4 / 12, 1 / 12])
    assert pose_loss(pred, target, "l1", per_image=True).tolist() == pytest.approx([2 / 12, 1 / 12])
    with pytest.raises(ValueError):
        pose_loss(pred, target[:, :6])


@pytest.mark.parametrize("distance", ["paper", "official"])
def test_mining_picks_closest_negative_pair_choice2(distance):
    # A=syn=[1,3], P=real=[0,10], N=roll(P)=[10,0], A'=roll(A)=[3,1]
    # MSE(A,N)=45, MSE(P,A')=45, MSE(A,A')=4, MSE(P,N)=100 -> choice 2: (A, P, A')
    real, syn = scalars([0.0, 10.0]), scalars([1.0, 3.0])
    t = mine_triplet(real, syn)
    assert t.choice == 2
    assert t.anchor.flatten().tolist() == [1.0, 3.0]
    assert t.negative.flatten().tolist() == [3.0, 1.0]
    # d(A,P) = 1, 7; d(A,A') = 2, 2; hinges max(0, 1-2+1)=0, 7-2+1=6 -> mean 3
    out = feature_loss(real, syn, "mining", distance=distance)
    assert out.choice == 2
    assert out.loss.item() == pytest.approx(3.0, abs=1e-5)


def test_mining_choice3_and_choice0_tie_break():
    # real=[0,1], syn=[5,8]: MSE(A,N)=(16+64)/2=40, MSE(P,A')=40, MSE(A,A')=9, MSE(P,N)=1 -> choice 3 (P, A, N)
    real, syn = scalars([0.0, 1.0]), scalars([5.0, 8.0])
    out = feature_loss(real, syn, "mining", distance="paper")
    assert out.choice == 3
    # d(P,A) = 5, 7; d(P,N) = 1, 1 -> hinges 5, 7 -> 6
    assert out.loss.item() == pytest.approx(6.0, abs=1e-5)
    # With B=2 rolling is a swap, so MSE(A,N) == MSE(P,A'); a tie goes to the lower index 0.
    assert mine_triplet(scalars([0.0, 10.0]), scalars([9.0, 1.5])).choice == 0


def test_mining_choice1_with_three_frames():
    # real=[0,10,20], syn=[10,20,0] -> A'=roll(syn)=[0,10,20]=P: MSE(P,A')=0, the other three are 200
    real, syn = scalars([0.0, 10.0, 20.0]), scalars([10.0, 20.0, 0.0])
    out = feature_loss(real, syn, "mining", distance="official")
    assert out.choice == 1
    # (P, A, A'): d(P,A) = 10, 10, 20; d(P,A') = 0 -> hinges 11, 11, 21
    assert out.loss.item() == pytest.approx(43 / 3, abs=1e-4)


def test_plain_triplet_eq3():
    # anchor real=[0,1], positive syn=[2,4], negative roll(syn)=[4,2]: d(P,A)=2,3; d(P,A')=4,1 -> 0 and 3
    out = feature_loss(scalars([0.0, 1.0]), scalars([2.0, 4.0]), "plain", distance="paper")
    assert out.choice == -1
    assert out.loss.item() == pytest.approx(1.5, abs=1e-5)


def test_official_distance_runs_over_width_paper_over_channels():
    zero = torch.zeros(1, 1, 1, 1, 2, dtype=torch.float64)
    pos = torch.tensor([3.0, 4.0], dtype=torch.float64).view(1, 1, 1, 1, 2)  # two locations along W, one channel
    # official: one norm over W: ||(3,4)|| = 5 -> 1 + 5 - 0 = 6; paper: per-location |.| mean = 3.5 -> 4.5
    assert triplet_margin(zero, pos, zero, distance="official").item() == pytest.approx(6.0, abs=1e-5)
    assert triplet_margin(zero, pos, zero, distance="paper").item() == pytest.approx(4.5, abs=2e-4)
    zero_c = torch.zeros(1, 1, 2, 1, 1, dtype=torch.float64)
    pos_c = pos.view(1, 1, 2, 1, 1)  # one location, two channels
    # official: per channel, norm over W=1: d = 3, 4 -> hinges 4, 5 -> 4.5; paper: ||(3,4)|| = 5 -> 6
    assert triplet_margin(zero_c, pos_c, zero_c, distance="official").item() == pytest.approx(4.5, abs=1e-5)
    assert triplet_margin(zero_c, pos_c, zero_c, distance="paper").item() == pytest.approx(6.0, abs=2e-4)


def test_map_distance_shape_and_value():
    x = torch.zeros(3, 2, 4, 5, 6)
    y = torch.ones(3, 2, 4, 5, 6)
    d = map_distance(x, y)
    assert d.shape == (3, 2)
    assert torch.allclose(d, torch.full((3, 2), 2.0))  # sqrt(4 channels * 1)


def test_feature_loss_mse_none_levels_and_gradient():
    real = [torch.zeros(2, 3, 4, 4, requires_grad=True), torch.zeros(2, 3, 4, 4)]
    syn = [torch.full((2, 3, 4, 4), 2.0), torch.zeros(2, 3, 4, 4)]
    out = feature_loss(real, syn, "mse")
    assert out.loss.item() == pytest.approx(2.0)  # half the entries differ by 2 -> 4 / 2
    out.loss.backward()
    assert real[0].grad is not None and real[0].grad.abs().sum() > 0
    assert feature_loss(real, syn, "none").loss.item() == 0.0
    with pytest.raises(ValueError):
        feature_loss([torch.zeros(1, 3, 4, 4)], [torch.zeros(1, 3, 4, 4)], "mining")


def test_feature_spread():
    assert feature_spread([torch.full((2, 3, 4, 4), 5.0)]) == pytest.approx(0.0)
    f = torch.zeros(2, 1, 1, 2)
    f[0, 0, 0, 0] = 1.0  # one channel, values (1, 0, 0, 0): unbiased std = sqrt(0.25)
    assert feature_spread([f]) == pytest.approx(0.5)
