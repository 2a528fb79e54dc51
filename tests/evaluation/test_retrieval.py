"""``dfnet retrieval`` (nearest training image by a global descriptor) and the nearest-camera oracle."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from dfnet.cli.main import main
from dfnet.data.loading import load_scene
from dfnet.evaluation.oracle import nearest_camera, oracle_summary
from dfnet.evaluation.posefiles import read_poses
from dfnet.runs import load_run
from tests.data._fixtures import write_7scenes

pytestmark = pytest.mark.usefixtures("one_thread")

COPIED = {0: 1, 1: 4, 2: 2}
"""Test frame -> the training frame whose image it is a copy of."""


@pytest.fixture
def scene(tmp_path):
    root = tmp_path / "scene"
    poses = write_7scenes(
        root, {1: 6, 2: 3}, {"Train": [1], "Test": [2]}, hw=(32, 32), intrinsics=(30.0, 30.0, 16.0, 16.0)
    )
    rng = np.random.default_rng(0)
    for f in range(6):  # distinct 4x4 colour blocks (the fixture's noise images all look alike to a random VGG16)
        blocks = rng.integers(0, 256, (4, 4, 3), dtype=np.uint8)
        Image.fromarray(np.kron(blocks, np.ones((8, 8, 1), np.uint8))).save(root / f"seq-01/frame-{f:06d}.color.png")
    for t, s in COPIED.items():
        shutil.copy(root / f"seq-01/frame-{s:06d}.color.png", root / f"seq-02/frame-{t:06d}.color.png")
    return root, poses


def test_retrieval_run_predicts_the_copied_training_pose_and_reads_like_a_run(tmp_path, scene, capsys):
    root, poses = scene
    run = tmp_path / "retrieval"
    assert (
        main(
            ["retrieval", str(root), "--out", str(run), "--weights", "random", "--size", "32", "32", "--device", "cpu"]
        )
        == 0
    )
    assert "median" in capsys.readouterr().out
    info = load_run(run)
    assert info.stage == "retrieval" and info.input_hw == (32, 32) and "retrieval" in info.method
    got = read_poses(run / "predictions-test.txt", "12col")
    want = poses[[COPIED[t] for t in range(3)]]
    np.testing.assert_allclose(np.asarray(got.world_from_cam), want, atol=1e-6)
    # dfnet eval and export-poses take the run folder like a DFNet run's
    assert main(["eval", str(run), "--json", "--device", "cpu"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["n"] == 3 and r["median_t_m"] == pytest.approx(
        float(np.median(np.linalg.norm(want[:, :, 3] - poses[6:, :, 3], axis=1))), abs=1e-6
    )
    assert main(["export-poses", str(run), "--out", str(tmp_path / "p.txt")]) == 0
    assert len(read_poses(tmp_path / "p.txt", "12col").names) == 3


def test_oracle_takes_the_nearest_training_centre(scene):
    root, poses = scene
    res = nearest_camera(poses[6:], poses[:6])
    d = np.linalg.norm(poses[6:, None, :, 3] - poses[None, :6, :, 3], axis=-1)
    np.testing.assert_array_equal(res.index, d.argmin(1))
    np.testing.assert_allclose(res.t_err_m, d.min(1), atol=1e-9)
    s = oracle_summary(load_scene(root), "test")
    assert s["n"] == 3 and s["median_t_m"] == pytest.approx(float(np.median(d.min(1))), abs=1e-9)
    assert nearest_camera(poses[:6], poses[:6]).t_err_m.max() == pytest.approx(0.0, abs=1e-12)
