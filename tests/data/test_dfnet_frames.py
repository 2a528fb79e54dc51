"""The DFNet APR and NeRF frames on redkitchen, against the official chain written out in numpy."""

import json

import numpy as np
import pytest

from dfnet.cli.main import main
from dfnet.data.dfnet_setup import load_dfnet_setup
from dfnet.data.loading import load_scene
from dfnet.errors import DataError
from tests.data._fixtures import SHARED

KITCHEN = SHARED / "7scenes-redkitchen-seq01-150-199"
SETUP = SHARED / "dfnet-scene-setup" / "7Scenes" / "redkitchen"
pytestmark = pytest.mark.skipif(not (KITCHEN.exists() and SETUP.exists()), reason="shared data absent")


def official_chain(pose_files):
    """fix_coord then fix_coord_supp, by hand: inv(pose_avg) @ P, then M P M, then (t * s + move) * s2."""
    avg = np.eye(4)
    avg[:3] = np.loadtxt(SETUP / "pose_avg_stats.txt")
    ws = json.loads((SETUP / "world_setup.json").read_text())
    m = np.diag([1.0, -1.0, -1.0, 1.0])
    apr, nerf = [], []
    for f in pose_files:
        p = np.loadtxt(f)
        a = m @ (np.linalg.inv(avg) @ p) @ m
        apr.append(a[:3])
        n = a[:3].copy()
        n[:, 3] = (n[:, 3] * ws["pose_scale"] + np.asarray(ws["move_all_cam_vec"])) * ws["pose_scale2"]
        nerf.append(n)
    return np.asarray(apr), np.asarray(nerf)


def test_apr_and_nerf_frames_match_official_chain():
    s = load_scene(KITCHEN, dfnet_setup=SETUP)
    assert s.normalization.source == "dfnet-setup" and len(s.split("all")) == 50
    files = [KITCHEN / n.replace(".color.png", ".pose.txt") for n in s.names]
    apr, nerf = official_chain(files)
    assert np.abs(s.poses("all", "apr") - apr).max() < 1e-6
    assert np.abs(s.poses("all", "nerf") - nerf).max() < 1e-6
    assert (s.normalization.near, s.normalization.far) == (0.0, 2.0)
    back = s.normalization.raw_from_apr(s.poses("all", "apr"))
    np.testing.assert_allclose(back, s.poses("all", "raw"), atol=1e-12)


def test_cli_poses_apr_and_raw(tmp_path, capsys):
    out = tmp_path / "apr.txt"
    assert (
        main(
            [
                "data",
                "poses",
                str(KITCHEN),
                "--split",
                "all",
                "--frame",
                "apr",
                "--dfnet-setup",
                str(SETUP),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    rows = [ln.split() for ln in out.read_text().splitlines()]
    assert len(rows) == 50 and all(len(r) == 13 for r in rows)
    apr, _ = official_chain([KITCHEN / r[0].replace(".color.png", ".pose.txt") for r in rows])
    got = np.asarray([[float(v) for v in r[1:]] for r in rows]).reshape(-1, 3, 4)
    assert np.abs(got - apr).max() < 1e-6
    raw = tmp_path / "raw.txt"
    assert main(["data", "poses", str(KITCHEN), "--frame", "raw", "--out", str(raw)]) == 0
    for r in [ln.split() for ln in raw.read_text().splitlines()][::7]:
        np.testing.assert_array_equal(
            np.asarray(r[1:], float), np.loadtxt(KITCHEN / r[0].replace(".color.png", ".pose.txt"))[:3].ravel()
        )


def test_setup_folder_errors(tmp_path):
    with pytest.raises(DataError, match="setup folder not found"):
        load_dfnet_setup(tmp_path / "nope")
    (tmp_path / "pose_avg_stats.txt").write_text((SETUP / "pose_avg_stats.txt").read_text())
    (tmp_path / "world_setup.json").write_text('{"near": 0, "far": "x"}')
    with pytest.raises(DataError, match=r"world_setup.json: key 'far': expected a finite number"):
        load_dfnet_setup(tmp_path)
    (tmp_path / "world_setup.json").write_text('{"near": 0, "far": 2')
    with pytest.raises(DataError, match=r"world_setup.json:1: invalid JSON"):
        load_dfnet_setup(tmp_path)


CAMB = SHARED / "cambridge-pose-lists" / "ShopFacade"


@pytest.mark.skipif(not CAMB.exists(), reason="shared data absent")
def test_cli_poses_cambridge_pose_list(tmp_path):
    out = tmp_path / "shop.txt"
    assert main(["data", "poses", str(CAMB), "--split", "test", "--frame", "raw", "--out", str(out)]) == 0
    rows = [ln.split() for ln in out.read_text().splitlines()]
    src = [ln.split() for ln in (CAMB / "dataset_test.txt").read_text().splitlines()[3:] if ln.strip()]
    assert len(rows) == len(src) == 103
    assert [r[0] for r in rows] == [r[0] for r in src]
    # the camera centre (X, Y Z of the list) is the translation column of camera-to-world
    got = np.asarray([[float(v) for v in r[1:]] for r in rows]).reshape(-1, 3, 4)
    np.testing.assert_allclose(got[:, :, 3], np.asarray([r[1:4] for r in src], float), atol=1e-12)
