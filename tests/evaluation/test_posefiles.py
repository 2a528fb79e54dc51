import math

import numpy as np
import pytest
import torch

from dfnet.errors import DataError
from dfnet.evaluation.posefiles import FORMATS, read_poses, write_poses
from dfnet.geometry import matrix_from_quaternion


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    r = matrix_from_quaternion(torch.from_numpy(q)).numpy()
    t = rng.uniform(-3, 3, size=(n, 3))
    return np.concatenate([r, t[:, :, None]], axis=2)


NAMES = [f"seq-02/frame-{i:06d}.color.png" for i in range(7)]


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_every_format(tmp_path, fmt):
    poses = random_poses(7)
    path = write_poses(tmp_path / f"p.{fmt}", poses, fmt, NAMES, header="written by a test")
    pf = read_poses(path, fmt)
    assert pf.names == tuple(NAMES) and pf.format == fmt and len(pf) == 7
    np.testing.assert_allclose(pf.world_from_cam, poses, atol=1e-12)


def test_12col_without_names_and_exact_text(tmp_path):
    pose = np.array([[[1.0, 0, 0, 0.5], [0, 1.0, 0, -2.0], [0, 0, 1.0, 3.25]]])
    path = write_poses(tmp_path / "a.txt", pose)
    assert path.read_text() == "1.0 0.0 0.0 0.5 0.0 1.0 0.0 -2.0 0.0 0.0 1.0 3.25\n"
    pf = read_poses(path)
    assert pf.names is None
    np.testing.assert_array_equal(pf.world_from_cam, pose)


def test_12col_accepts_flattened_4x4(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("f.png 1 0 0 0.5 0 1 0 -2 0 0 1 3 0 0 0 1\n")
    np.testing.assert_array_equal(read_poses(p).world_from_cam[0, :, 3], [0.5, -2, 3])
    p.write_text("1 0 0 0.5 0 1 0 -2 0 0 1 3 0 0 1 1\n")
    with pytest.raises(DataError, match="0 0 0 1"):
        read_poses(p)


def test_12col_keeps_non_orthonormal_rotations(tmp_path):
    pose = random_poses(3)
    pose[:, :3, :3] *= 1.001  # an APR output, not a rotation
    pf = read_poses(write_poses(tmp_path / "a.txt", pose), "12col")
    np.testing.assert_array_equal(pf.world_from_cam, pose)


def test_ace_is_world_to_camera_with_scalar_first_quaternion(tmp_path):
    # camera at c = (1, 2, 3) looking along world +x: R maps cam z to world x (a 90 deg turn about y)
    r = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    c = np.array([1.0, 2.0, 3.0])
    pose = np.concatenate([r, c[:, None]], axis=1)[None]
    path = write_poses(
        tmp_path / "ace.txt",
        pose,
        "ace",
        ["seq-01-frame-000000.color.png"],
        rot_err_deg=[1.5],
        tr_err_m=[0.02],
        inliers=[321],
    )
    tok = path.read_text().split()
    q = np.array([float(x) for x in tok[1:5]])
    t = np.array([float(x) for x in tok[5:8]])
    # world-to-camera rotation is R^T, a -90 deg turn about y: q = (cos 45, 0, -sin 45, 0)
    np.testing.assert_allclose(q, [math.sqrt(0.5), 0, -math.sqrt(0.5), 0], atol=1e-12)
    np.testing.assert_allclose(t, -r.T @ c, atol=1e-12)
    assert tok[8:] == ["1.5", "0.02", "321"]
    pf = read_poses(path, "ace")
    np.testing.assert_allclose(pf.world_from_cam[0], pose[0], atol=1e-12)
    assert pf.extras["inliers"][0] == 321 and pf.extras["tr_err_m"][0] == 0.02


def test_tum_is_camera_to_world_scalar_last(tmp_path):
    pose = random_poses(1)
    path = write_poses(tmp_path / "t.txt", pose, "tum")
    tok = path.read_text().split()
    assert tok[0] == "0"
    np.testing.assert_allclose([float(x) for x in tok[1:4]], pose[0, :, 3], atol=1e-12)
    qx, qy, qz, qw = (float(x) for x in tok[4:8])
    r = matrix_from_quaternion(torch.tensor([qw, qx, qy, qz], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(r, pose[0, :, :3], atol=1e-12)


def test_tum_numeric_keys_normalised(tmp_path):
    p = tmp_path / "t.txt"
    p.write_text("# ts tx ty tz qx qy qz qw\n1.5 0 0 0 0 0 0 1\n2 1 0 0 0 0 0 1\n")
    pf = read_poses(p, "tum")
    assert pf.numeric_names and pf.names == ("1.500000", "2.000000")


def test_mapfree_ground_truth_without_confidence(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("seq1/frame_00000.jpg 1 0 0 0 0.5 0 0\nseq1/frame_00005.jpg 1 0 0 0 0 0 0 0.7\n")
    pf = read_poses(p, "mapfree")
    np.testing.assert_allclose(pf.world_from_cam[0, :, 3], [-0.5, 0, 0])
    assert math.isnan(pf.extras["confidence"][0]) and pf.extras["confidence"][1] == 0.7


@pytest.mark.parametrize(
    ("fmt", "text", "needle"),
    [
        ("12col", "1 0 0 0 0 1 0 0 0 0 1\n", "bad.txt:1: expected 12 numbers"),
        ("12col", "a 1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 0\n", "some rows have an image name"),
        ("12col", "1 0 0 0 0 1 0 x 0 0 1 0\n", "non-numeric"),
        ("12col", "1 0 0 0 0 1 0 nan 0 0 1 0\n", "finite"),
        ("tum", "0 0 0 0 0 0 0 1\n0 0 0 0 0 0 1\n", "bad.txt:2: expected 8 fields"),
        ("ace", "f.png 1 0 0 0 0 0 0 0.1 0.2\n", "11 fields"),
        ("mapfree", "f.png 0 0 0 0 1 2 3 0.5\n", "zero norm"),
        ("12col", "# only a comment\n", "no pose rows"),
    ],
)
def test_malformed_rows_name_file_and_line(tmp_path, fmt, text, needle):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(DataError) as e:
        read_poses(p, fmt)
    assert str(p) in str(e.value) and needle in str(e.value)


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(DataError, match="not found"):
        read_poses(tmp_path / "nope.txt")
    (tmp_path / "a.txt").write_text("x\n")
    with pytest.raises(DataError, match="unknown pose format"):
        read_poses(tmp_path / "a.txt", "kitti")  # type: ignore[arg-type]


def test_writer_rejects_bad_names(tmp_path):
    with pytest.raises(ValueError, match="needs an image name"):
        write_poses(tmp_path / "a.txt", random_poses(1), "ace")
    with pytest.raises(ValueError, match="cannot be written"):
        write_poses(tmp_path / "a.txt", random_poses(1), "12col", ["has space.png"])
