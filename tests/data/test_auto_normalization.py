import math

import numpy as np
import pytest

from dfnet.data.auto_normalization import auto_normalization, average_poses, camera_spread, depths_of_points
from dfnet.data.loading import load_scene
from dfnet.data.normalization import Normalization
from tests.data._fixtures import random_poses, rot, write_7scenes


def test_average_poses_hand_case():
    # two cameras at x = +-1 looking along +z and +x; mean z column (0.5, 0, 0.5) -> z = (1, 0, 1)/sqrt2
    a = np.eye(3, 4)
    a[0, 3] = 1.0
    b = np.zeros((3, 4))
    b[:, :3] = rot(0, math.pi / 2, 0)  # z axis -> +x
    b[0, 3] = -1.0
    avg = average_poses(np.stack([a, b]))
    s = 1 / math.sqrt(2)
    np.testing.assert_allclose(avg[:, 2], [s, 0, s], atol=1e-12)
    np.testing.assert_allclose(avg[:, 1], [0, 1, 0], atol=1e-12)  # mean y column is (0, 1, 0)
    np.testing.assert_allclose(avg[:, 0], np.cross([0, 1, 0], [s, 0, s]), atol=1e-12)
    np.testing.assert_allclose(avg[:, 3], [0, 0, 0], atol=1e-12)
    assert camera_spread(np.stack([a, b])) == pytest.approx(1.0)


def test_average_of_identical_poses_is_that_pose():
    p = random_poses(1, seed=4)
    np.testing.assert_allclose(average_poses(np.repeat(p, 3, axis=0)), p[0], atol=1e-12)


def test_box_rule_without_depth():
    p = random_poses(20, seed=1, spread=2.0)
    n = auto_normalization(p)
    s = camera_spread(p)
    assert n.source == "auto" and n.near == 0.0
    assert n.pose_scale == pytest.approx(math.pi / (3 * s))  # far_m = 2 s
    assert n.far == pytest.approx(2 * s * n.pose_scale)
    t = n.nerf_from_apr(n.apr_from_raw(p))[:, :, 3]
    assert np.abs(t).max() <= math.pi  # every camera in the box, and with its far range too:
    assert np.linalg.norm(t, axis=1).max() + n.far <= math.pi + 1e-9
    np.testing.assert_allclose(n.apr_from_raw(p)[:, :, 3].mean(0), 0, atol=1e-12)  # centred on the mean centre


def test_box_rule_with_depth_samples():
    p = random_poses(5, seed=2, spread=0.5)
    d = np.linspace(0.5, 4.0, 1001)
    n = auto_normalization(p, d)
    near_m, far_m = 0.5 * np.percentile(d, 1), 1.1 * np.percentile(d, 99)
    assert n.pose_scale == pytest.approx(math.pi / (camera_spread(p) + far_m))
    assert (n.near, n.far) == pytest.approx((near_m * n.pose_scale, far_m * n.pose_scale))


def test_depths_of_points_hand_case():
    cam = np.eye(3, 4)[None]  # at the origin looking along +z
    pts = np.array([[0, 0, 2.0], [1, 1, 3.0], [0, 0, -1.0]])
    np.testing.assert_allclose(np.sort(depths_of_points(cam, pts)), [2.0, 3.0])


def test_auto_uses_train_split_and_normalization_override(tmp_path):
    write_7scenes(tmp_path, {1: 4, 2: 3}, {"Train": [1], "Test": [2]})
    s = load_scene(tmp_path)
    np.testing.assert_allclose(
        np.asarray(s.normalization.avg_world_from_cam),
        average_poses(s.world_from_cam_raw[s.split("train")]),
        atol=1e-12,
    )
    fixed = Normalization.identity(near=0.1, far=3.0)
    assert load_scene(tmp_path, normalization=fixed).normalization == fixed
