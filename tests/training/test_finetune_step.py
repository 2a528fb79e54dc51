import copy

import numpy as np
import pytest
import torch

from dfnet.data.frames import Frames
from dfnet.geometry import pose12_from_matrix
from dfnet.models.dfnet import DFNetArch, build_dfnet
from dfnet.training.finetune_config import FinetuneConfig, matching_config
from dfnet.training.finetune_step import LabelledBatch, batch_loss, finetune_step, freeze, freeze_batchnorm
from dfnet.training.unlabeled import holdout_positions, parse_data_split
from tests.training.dm_fakes import PlaneRenderer, look_down

pytestmark = pytest.mark.usefixtures("one_thread")

HW = (32, 32)


def _frames(n: int = 2) -> Frames:
    ren = PlaneRenderer()
    gt = torch.stack([look_down(0.1 * i, -0.1 * i, 2.0, dtype=torch.float32) for i in range(n)])
    k = torch.tensor([[16.0, 16.0, 16.0, 16.0]]).expand(n, 4)
    hist = torch.ones(n, 10) / 10
    imgs = ren.render(gt, k, HW, hist).clamp(0, 1)
    return Frames(tuple(f"f{i}" for i in range(n)), np.arange(n), imgs, gt, k, hist, HW)


def _tiny_dfnet():
    torch.manual_seed(0)
    model = build_dfnet(DFNetArch(width_mult=0.0625, adapt_channels=8, feature_channels=8))
    with torch.no_grad():  # a pose head that looks down at the plane from about 2 m
        model.pose_head.bias.copy_(torch.tensor([1.0, 0, 0, 0.05, 0, 1, 0, -0.05, 0, 0, 1, 2.0]))
        model.pose_head.weight.mul_(0.01)
    for m in model.modules():  # non-trivial BN statistics, so a BN update would show
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    return model


@pytest.mark.parametrize("matching", ["feature", "photometric"])
def test_one_step_changes_only_the_regressor_and_keeps_bn_frozen(matching):
    frames = _frames()
    model = _tiny_dfnet()
    extractor = copy.deepcopy(model)
    freeze(extractor)
    ext_before = {k: v.clone() for k, v in extractor.state_dict().items()}
    model.train()
    bns = freeze_batchnorm(model)
    assert bns and all(not m.training for m in bns)
    assert all(not p.requires_grad for m in bns for p in m.parameters())
    before = {k: v.clone() for k, v in model.state_dict().items()}
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=1e-3)
    mc = matching_config(FinetuneConfig(matching=matching, render_scale=0.5))
    loss = finetune_step(
        model, extractor if matching == "feature" else None, PlaneRenderer(), frames, torch.tensor([1]), mc, opt, params
    )
    assert loss is not None and 0.0 < loss < 2.0
    after = model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    # the pose regressor (trunk and pose head) moved ...
    assert "pose_head.weight" in changed and "pose_head.bias" in changed
    assert any(k.startswith("backbone.") for k in changed)
    # ... but no BatchNorm weight or statistic, nor the unused feature heads
    assert not [k for k in changed if k.startswith("adapt.")]
    assert all(not m.training for m in bns)
    # the frozen extractor is untouched and holds no gradients
    assert all(torch.equal(ext_before[k], v) for k, v in extractor.state_dict().items())
    assert all(p.grad is None for p in extractor.parameters())


def test_labelled_frames_add_their_weight_times_the_pose_error_of_each_image():
    """``label_weight``: the i-th unlabeled image's loss gains weight x the 12-D pose MSE of the labelled frame
    drawn for it, and nothing else changes (the matching part is the same number)."""
    frames, labelled = _frames(2), _frames(3)
    model = _tiny_dfnet().eval()
    extractor = copy.deepcopy(model)
    mc = matching_config(FinetuneConfig(render_scale=0.5))
    idx, draw = torch.tensor([1, 0]), torch.tensor([2, 2])
    with torch.no_grad():
        plain = batch_loss(model, extractor, PlaneRenderer(), frames, idx, mc)
        both = batch_loss(model, extractor, PlaneRenderer(), frames, idx, mc, LabelledBatch(labelled, draw, 4.0))
        err = model.predict_pose(labelled.images[2:3]) - pose12_from_matrix(labelled.world_from_cam_apr[2:3])
    assert both.shape == plain.shape == (2,)
    torch.testing.assert_close(both - plain, 4.0 * err.square().mean().expand(2))
    assert float(err.square().mean()) > 1e-4  # the tiny DFNet is not at the labels, so the term is not empty
    halves = [LabelledBatch(labelled, torch.tensor([0, 1, 2]), 1.0).part(i, 2).idx.tolist() for i in range(2)]
    assert halves == [[0, 1], [2]]  # each rank's draws are the ones of its part of the batch


def test_unlabeled_helpers():
    assert holdout_positions(10, 4, 12).tolist() == [0, 4, 8]
    assert holdout_positions(100, 2, 3).tolist() == [0, 48, 98]
    assert holdout_positions(5, 0, 3).tolist() == [0, 2, 4]  # nothing held out: trained frames to score
    assert parse_data_split("/no/such/dir:unlabeled") == (parse_data_split("/no/such/dir")[0], "unlabeled")
    assert parse_data_split("/no/such/dir")[1] is None
