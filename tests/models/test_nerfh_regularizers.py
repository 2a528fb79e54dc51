"""Interval regularisers by hand, and the grid box from depth maps."""

import torch

from dfnet.models.nerfh.regularizers import distortion_loss, interlevel_loss, outer_measure


def test_distortion_two_bins_by_hand():
    edges = torch.tensor([[0.0, 1.0, 2.0]])
    w = torch.tensor([[0.5, 0.5]])
    # cross term 2 * 0.5 * 0.5 * |0.5 - 1.5| = 0.5; self term (0.25 + 0.25) / 3
    assert torch.isclose(distortion_loss(edges, w), torch.tensor(0.5 + 0.5 / 3))
    # brute force on random bins
    e = torch.sort(torch.rand(3, 9), -1).values
    w = torch.rand(3, 8) / 8
    m = 0.5 * (e[:, 1:] + e[:, :-1])
    brute = (w[:, :, None] * w[:, None, :] * (m[:, :, None] - m[:, None, :]).abs()).sum((1, 2))
    brute = (brute + (w.square() * e.diff(dim=-1)).sum(-1) / 3).mean()
    assert torch.isclose(distortion_loss(e, w), brute, atol=1e-6)


def test_outer_measure_and_interlevel_by_hand():
    coarse_e = torch.tensor([[0.0, 1.0, 2.0]])
    fine_e = torch.tensor([[0.0, 0.5, 1.5]])
    fine_w = torch.tensor([[0.2, 0.8]])
    assert torch.allclose(outer_measure(fine_e, coarse_e, torch.tensor([[0.3, 0.7]])), torch.tensor([[0.3, 1.0]]))
    assert interlevel_loss(fine_e, fine_w, coarse_e, torch.tensor([[1.0, 0.0]])) == 0
    cw = torch.tensor([[0.0, 1.0]], requires_grad=True)
    loss = interlevel_loss(fine_e, fine_w, coarse_e, cw)
    assert torch.isclose(loss, torch.tensor(0.2), atol=1e-6)  # first fine bin unbounded: 0.2^2 / 0.2
    loss.backward()
    assert cw.grad[0, 0] < 0  # raising the first proposal weight lowers the loss
