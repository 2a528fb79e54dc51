import numpy as np
import pytest

from dfnet.data.loading import detect_format, load_scene
from tests.data._fixtures import (
    COLMAP_CAMERAS,
    SHARED,
    write_colmap,
    write_dsac,
    write_llff,
    write_transforms,
)

CAMB = SHARED / "cambridge-pose-lists"
FOX = SHARED / "instant-ngp-fox"


def _rodrigues_from_quaternion(q):
    """World-to-camera quaternion -> matrix via axis-angle and Rodrigues (the DSAC* setup script's route)."""
    q = np.asarray(q, float) / np.linalg.norm(q)
    angle = 2 * np.arccos(np.clip(q[0], -1, 1))
    axis = q[1:] / max(np.linalg.norm(q[1:]), 1e-12)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.mark.skipif(not CAMB.exists(), reason="shared data absent")
@pytest.mark.parametrize("scene,counts", [("ShopFacade", (231, 103)), ("KingsCollege", (1220, 343))])
def test_cambridge_pose_lists(scene, counts):
    s = load_scene(CAMB / scene)
    assert s.format == "cambridge"
    assert (len(s.split("train")), len(s.split("test"))) == counts
    lines = (CAMB / scene / "dataset_test.txt").read_text().splitlines()[3:]
    f = lines[10].split()
    i = s.split("test")[10]
    assert s.names[i] == f[0]
    v = np.asarray(f[1:], float)
    r_cw = _rodrigues_from_quaternion(v[3:])
    np.testing.assert_allclose(s.world_from_cam_raw[i, :, 3], v[:3], atol=1e-12)
    np.testing.assert_allclose(s.world_from_cam_raw[i, :, :3], r_cw.T, atol=1e-9)
    np.testing.assert_allclose(s.intrinsics[i], [1674.0, 1674.0, 960.0, 540.0])


def test_dsac_layout(tmp_path):
    poses = write_dsac(tmp_path)
    s = load_scene(tmp_path)
    assert s.format == "dsacstar"
    assert {k: len(v) for k, v in s.splits.items()} == {"train": 3, "test": 2, "all": 5}
    np.testing.assert_allclose(s.intrinsics[s.names.index("test/rgb/seq2_frame00000.png")], [33.0, 33.0, 8.0, 6.0])
    name = "train/rgb/seq1_frame00000.png"
    np.testing.assert_allclose(s.world_from_cam_raw[s.names.index(name)], poses[0], atol=1e-8)
    (tmp_path / "train" / "calibration").rename(tmp_path / "x")
    s = load_scene(tmp_path)
    np.testing.assert_allclose(s.intrinsics[0], [744 * 12 / 480, 744 * 12 / 480, 8, 6])


@pytest.mark.skipif(not FOX.exists(), reason="shared data absent")
def test_fox_skip_missing():
    s = load_scene(FOX, skip_missing=True)
    assert s.format == "nerfstudio" and len(s) == 50
    np.testing.assert_allclose(s.intrinsics[0], [1375.52, 1374.49, 554.558, 965.268])
    assert tuple(s.image_hw[0]) == (1920, 1080) and s.camera_model == "OPENCV"
    import json

    frames = {f["file_path"]: f for f in json.loads((FOX / "transforms.json").read_text())["frames"]}
    gl = np.asarray(frames[s.names[3]]["transform_matrix"])[:3]
    np.testing.assert_allclose(s.world_from_cam_raw[3], gl @ np.diag([1, -1, -1, 1]), atol=1e-12)


@pytest.mark.parametrize("per_frame", [False, True])
def test_transforms_json(tmp_path, per_frame):
    poses = write_transforms(tmp_path, per_frame=per_frame)
    s = load_scene(tmp_path)
    assert detect_format(tmp_path) == "nerfstudio"
    np.testing.assert_allclose(s.world_from_cam_raw, poses, atol=1e-12)
    if per_frame:
        np.testing.assert_allclose(s.intrinsics[2], [12.0, 13.0, 8.0, 6.0])
        assert s.distortion is None
    else:
        np.testing.assert_allclose(s.intrinsics[2], [15.0, 16.0, 7.5, 5.5])
        np.testing.assert_allclose(s.distortion[0], [0.1, 0, 0, 0])
    assert s.names[1] == "images/f1.png" and tuple(s.image_hw[0]) == (12, 16)


@pytest.mark.parametrize("binary", [False, True])
def test_colmap(tmp_path, binary):
    poses = write_colmap(tmp_path, binary)
    s = load_scene(tmp_path)
    assert s.format == "colmap" and len(s) == 5
    assert s.names[0] == "images/img000.png"
    np.testing.assert_allclose(s.world_from_cam_raw, poses, atol=1e-9)
    np.testing.assert_allclose(s.intrinsics[0], [20.0, 21.0, 8.0, 6.0])
    np.testing.assert_allclose(s.intrinsics[1], [19.0, 19.0, 8.5, 6.5])
    np.testing.assert_allclose(s.intrinsics[3], [17.0, 17.0, 8.0, 6.0])
    assert s.distortion.shape == (5, 4)
    np.testing.assert_allclose(s.distortion[1], [0.01, 0, 0, 0])
    np.testing.assert_allclose(s.distortion[2], COLMAP_CAMERAS[2][5][4:])
    assert s.points.shape == (7, 3) and s.camera_model == "MIXED"
    # the points (z ~ 2..4 in front of some cameras) drive the automatic far bound: finite and positive
    assert s.normalization.far > s.normalization.near >= 0


def test_colmap_text_equals_binary(tmp_path):
    a = load_scene(_m(tmp_path / "t", False))
    b = load_scene(_m(tmp_path / "b", True))
    np.testing.assert_allclose(a.world_from_cam_raw, b.world_from_cam_raw, atol=1e-12)
    np.testing.assert_allclose(a.points, b.points)


def _m(root, binary):
    write_colmap(root, binary)
    return root


def test_llff(tmp_path):
    poses = write_llff(tmp_path)
    s = load_scene(tmp_path)
    assert s.format == "llff" and len(s) == 4
    np.testing.assert_allclose(s.world_from_cam_raw, poses, atol=1e-12)
    np.testing.assert_allclose(s.intrinsics[0], [20.0, 20.0, 8.0, 6.0])
    # bounds 1..5 m: near = 0.5 * 1st percentile, far = 1.1 * 99th percentile of the (near, far) samples
    n = s.normalization
    samples = np.tile([1.0, 5.0], 4)
    np.testing.assert_allclose(n.far / n.pose_scale, 1.1 * np.percentile(samples, 99))
    np.testing.assert_allclose(n.near / n.pose_scale, 0.5 * np.percentile(samples, 1))
