"""Conventions checked on real third-party data (skipped when ../shared/data is absent)."""

from pathlib import Path

import numpy as np
import pytest

from dfnet.evaluation.compare import evaluate_pose_files
from dfnet.evaluation.posefiles import read_poses, write_poses

SHOP = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "cambridge-pose-lists" / "ShopFacade"


@pytest.mark.skipif(not SHOP.is_dir(), reason="needs ../shared/data")
def test_world_to_camera_quaternions_equal_cambridges_own(tmp_path):
    """Cambridge lists store camera centre + world-to-camera quaternion (W P Q R), the map-free/ACE convention."""
    from dfnet.data.loading import load_scene

    scene = load_scene(SHOP, skip_missing=True)
    idx = scene.split("test")
    names = [scene.names[i] for i in idx]
    out = write_poses(tmp_path / "shop.mapfree", scene.world_from_cam_raw[idx], "mapfree", names)
    rows = (ln.split() for ln in out.read_text().splitlines())
    ours = {tok[0]: np.array([float(x) for x in tok[1:8]]) for tok in rows}
    back = read_poses(out, "mapfree").world_from_cam
    lines = (SHOP / "dataset_test.txt").read_text().splitlines()[3:]
    theirs = {tok[0]: np.array([float(x) for x in tok[1:8]]) for tok in (ln.split() for ln in lines if ln.strip())}
    assert len(ours) == len(theirs) == 103
    for name, (x, y, z, *q) in theirs.items():
        q = np.asarray(q) / np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        np.testing.assert_allclose(ours[name][:4], q, atol=1e-5)
        world_to_cam_r = back[names.index(name), :, :3].T
        np.testing.assert_allclose(ours[name][4:], -world_to_cam_r @ [x, y, z], atol=1e-5)
    # and the file evaluates to zero error against the dataset's poses in the 12col form
    gt = write_poses(tmp_path / "shop.txt", scene.world_from_cam_raw[idx], "12col", names)
    got = evaluate_pose_files(out, gt, "mapfree", "12col")
    assert got["median_t_m"] < 1e-9 and got["median_r_deg"] < 1e-5 and got["n"] == 103
