import numpy as np
import pytest
import torch

from dfnet.data.frames import load_frames
from dfnet.data.loading import detect_format, load_scene
from tests.data._fixtures import SHARED, write_7scenes

STAIRS = SHARED / "7scenes-stairs-sample"
KITCHEN = SHARED / "7scenes-redkitchen-seq01-150-199"


@pytest.mark.skipif(not STAIRS.exists(), reason="shared data absent")
def test_stairs_sample_splits():
    s = load_scene(STAIRS)
    assert s.format == "7scenes"
    assert len(s.split("train")) == 6 and len(s.split("test")) == 6 and len(s) == 12
    assert sorted({s.sequence[i] for i in s.split("train")}) == ["seq-02", "seq-03"]
    assert sorted({s.sequence[i] for i in s.split("test")}) == ["seq-01", "seq-04"]
    np.testing.assert_allclose(s.intrinsics[0], [585, 585, 320, 240])
    assert tuple(s.image_hw[0]) == (480, 640)


@pytest.mark.skipif(not KITCHEN.exists(), reason="shared data absent")
def test_redkitchen_raw_reproduces_pose_files():
    s = load_scene(KITCHEN)
    assert list(s.splits) == ["all"] and len(s) == 50
    for i in (0, 17, 49):
        name = s.names[i]
        m = np.loadtxt(KITCHEN / name.replace(".color.png", ".pose.txt"))
        np.testing.assert_array_equal(s.poses("all", "raw")[i], m[:3])


def test_fixture_splits_skip_and_intrinsics(tmp_path):
    poses = write_7scenes(
        tmp_path,
        {1: 5, 2: 4, 3: 3},
        {"Train": [1, 3], "Test": [2], "Unlabeled": [3]},
        intrinsics=(20.0, 21.0, 8.0, 6.0),
    )
    s = load_scene(tmp_path, trainskip=2, testskip=3)
    assert detect_format(tmp_path) == "7scenes"
    assert set(s.splits) == {"train", "test", "unlabeled", "all"}
    names = lambda sp: [s.names[i] for i in s.split(sp)]  # noqa: E731
    assert names("train") == [f"seq-01/frame-{k:06d}.color.png" for k in (0, 2, 4)] + [
        f"seq-03/frame-{k:06d}.color.png" for k in (0, 2)
    ]
    assert names("test") == ["seq-02/frame-000000.color.png", "seq-02/frame-000003.color.png"]
    assert names("unlabeled") == ["seq-03/frame-000000.color.png"]
    assert len(s) == 7  # union of the selected frames
    np.testing.assert_allclose(s.intrinsics, np.tile([20.0, 21.0, 8.0, 6.0], (7, 1)))
    i = s.names.index("seq-02/frame-000003.color.png")
    np.testing.assert_allclose(s.world_from_cam_raw[i], poses[5 + 3], atol=1e-8)
    assert s.sequence[i] == "seq-02"


def test_default_intrinsics_scale_with_image_size(tmp_path):
    write_7scenes(tmp_path, {1: 2}, hw=(48, 64))
    s = load_scene(tmp_path)
    np.testing.assert_allclose(s.intrinsics[0], [58.5, 58.5, 32.0, 24.0])
    s2 = load_scene(tmp_path, intrinsics=(1, 2, 3, 4))
    np.testing.assert_allclose(s2.intrinsics[1], [1, 2, 3, 4])


def test_load_frames(tmp_path):
    write_7scenes(tmp_path, {1: 3, 2: 2}, {"Train": [1], "Test": [2]}, hw=(24, 32), intrinsics=(30.0, 30.0, 16.0, 12.0))
    s = load_scene(tmp_path)
    f = load_frames(s, "train", (12, 16))
    assert f.images.shape == (3, 3, 12, 16) and f.images.dtype == torch.float32
    assert float(f.images.min()) >= 0 and float(f.images.max()) <= 1
    torch.testing.assert_close(f.intrinsics[0], torch.tensor([15.0, 15.0, 8.0, 6.0]))
    torch.testing.assert_close(f.world_from_cam_apr, torch.as_tensor(s.poses("train", "apr"), dtype=torch.float32))
    torch.testing.assert_close(f.histograms.sum(1), torch.ones(3))
    assert f.hw == (12, 16) and f.names == tuple(s.names[i] for i in s.split("train"))
    # area interpolation: a 2x2 box mean of the full-size image
    full = load_frames(s, "train")
    torch.testing.assert_close(
        f.images, full.images.unflatten(2, (12, 2)).unflatten(4, (16, 2)).mean((3, 5)), atol=1.5 / 255, rtol=0
    )
    short = load_frames(s, "test", 6)
    assert short.hw == (6, 8)


def test_depth_drives_auto_near_far(tmp_path):
    write_7scenes(tmp_path, {1: 3}, depth=True)
    s = load_scene(tmp_path)
    n = s.normalization
    assert n.source == "auto"
    # depths 1.5, 1.6, 1.7 m: near 0.5 * 1.5, far 1.1 * 1.7 (percentiles of the valid pixels)
    np.testing.assert_allclose(n.near / n.pose_scale, 0.75, rtol=1e-6)
    np.testing.assert_allclose(n.far / n.pose_scale, 1.87, rtol=1e-6)
