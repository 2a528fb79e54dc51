import json

import numpy as np
import pytest

from dfnet.cli.main import main
from dfnet.errors import DataError
from dfnet.evaluation.compare import evaluate_pose_files
from dfnet.evaluation.posefiles import FORMATS, write_poses
from tests.evaluation.test_posefiles import random_poses


def independent_errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Numpy only: SVD projection, trace-based angle, L2 distance of the centres."""
    t = np.linalg.norm(pred[:, :, 3] - gt[:, :, 3], axis=1)
    r = []
    for a, b in zip(pred[:, :, :3], gt[:, :, :3], strict=True):
        ra, rb = [u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt for u, _, vt in (np.linalg.svd(m) for m in (a, b))]
        cos = (np.trace(ra.T @ rb) - 1) / 2
        r.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return t, np.asarray(r)


def noisy(gt: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pred = gt.copy()
    pred[:, :, :3] += rng.normal(scale=0.05, size=(len(gt), 3, 3))  # not orthonormal, like APR outputs
    pred[:, :, 3] += rng.normal(scale=0.05, size=(len(gt), 3))
    return pred


def test_eval_poses_12col_agrees_with_numpy(tmp_path, capsys):
    gt = random_poses(40, seed=1)
    pred = noisy(gt, seed=2)
    write_poses(tmp_path / "gt.txt", gt)
    write_poses(tmp_path / "pred.txt", pred)
    assert main(["eval-poses", "--pred", str(tmp_path / "pred.txt"), "--gt", str(tmp_path / "gt.txt"), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    t, r = independent_errors(pred, gt)
    assert got["n"] == 40
    for key, want in [
        ("median_t_m", np.median(t)),
        ("median_r_deg", np.median(r)),
        ("mean_t_m", t.mean()),
        ("mean_r_deg", r.mean()),
    ]:
        assert abs(got[key] - want) < 1e-6, key
    assert got["acc"]["10cm_10deg"] == pytest.approx(np.mean((t <= 0.1) & (r <= 10)))
    assert set(got) == {"median_t_m", "median_r_deg", "mean_t_m", "mean_r_deg", "acc", "n"}


def test_human_readable_output(tmp_path, capsys):
    gt = random_poses(5, seed=3)
    write_poses(tmp_path / "gt.txt", gt)
    write_poses(tmp_path / "pred.txt", gt)
    assert main(["eval-poses", "--pred", str(tmp_path / "pred.txt"), "--gt", str(tmp_path / "gt.txt")]) == 0
    out = capsys.readouterr().out
    assert "median" in out and "0.000" in out and "100.0%" in out


@pytest.mark.parametrize("fmt", FORMATS)
def test_matching_by_name_with_shuffled_rows(tmp_path, fmt):
    gt = random_poses(12, seed=4)
    pred = noisy(gt, seed=5)
    names = [f"seq-03/frame-{i:06d}.color.png" for i in range(12)]
    perm = np.random.default_rng(6).permutation(12)
    write_poses(tmp_path / "gt.txt", gt, "12col", names)
    write_poses(tmp_path / "pred.txt", pred[perm], fmt, [names[i] for i in perm])
    got = evaluate_pose_files(tmp_path / "pred.txt", tmp_path / "gt.txt", fmt, "12col")
    # the quaternion formats store the SO(3) projection; the errors are measured after projection anyway
    t, r = independent_errors(pred, gt)
    assert got["median_t_m"] == pytest.approx(np.median(t), abs=1e-9)
    assert got["median_r_deg"] == pytest.approx(np.median(r), abs=1e-6)


def test_ace_flattened_names_match_folder_names(tmp_path):
    gt = random_poses(4, seed=7)
    write_poses(tmp_path / "gt.txt", gt, "12col", [f"seq-01/frame-{i:06d}.color.png" for i in range(4)])
    write_poses(tmp_path / "ace.txt", gt[::-1], "ace", [f"seq-01-frame-{i:06d}.color.png" for i in range(4)][::-1])
    got = evaluate_pose_files(tmp_path / "ace.txt", tmp_path / "gt.txt", "ace", "12col")
    assert got["median_t_m"] == pytest.approx(0.0, abs=1e-9) and got["acc"]["2cm_2deg"] == 1.0


def test_count_mismatch_by_order(tmp_path):
    write_poses(tmp_path / "gt.txt", random_poses(5))
    write_poses(tmp_path / "pred.txt", random_poses(4))
    with pytest.raises(DataError, match="4 poses but the ground truth .* has 5"):
        evaluate_pose_files(tmp_path / "pred.txt", tmp_path / "gt.txt")


def test_names_missing_from_one_side(tmp_path):
    gt = random_poses(5)
    write_poses(tmp_path / "gt.txt", gt, "12col", [f"f{i}.png" for i in range(5)])
    write_poses(tmp_path / "pred.txt", gt[:4], "12col", [f"f{i}.png" for i in range(4)])
    with pytest.raises(DataError, match=r"1 ground-truth frame\(s\) have no prediction \(e.g. f4.png\)"):
        evaluate_pose_files(tmp_path / "pred.txt", tmp_path / "gt.txt")
    write_poses(tmp_path / "pred.txt", gt, "12col", [f"f{i}.png" for i in range(4)] + ["other.png"])
    with pytest.raises(DataError, match="other.png"):
        evaluate_pose_files(tmp_path / "pred.txt", tmp_path / "gt.txt")


def test_cli_reports_data_errors_without_traceback(tmp_path, capsys):
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    write_poses(tmp_path / "gt.txt", random_poses(1))
    code = main(["eval-poses", "--pred", str(tmp_path / "bad.txt"), "--gt", str(tmp_path / "gt.txt")])
    assert code == 2 and "bad.txt:1" in capsys.readouterr().err


def test_dataset_folder_as_ground_truth(tmp_path, capsys):
    from dfnet.data.loading import load_scene
    from tests.training.dfnet_fakes import make_floor_scene

    data = make_floor_scene(tmp_path / "scene", n_train=3, n_test=5)
    scene = load_scene(data)
    idx = scene.split("test")
    gt = np.asarray(scene.world_from_cam_raw)[idx]
    pred = noisy(gt, seed=8)
    names = [scene.names[i] for i in idx]
    write_poses(tmp_path / "pred.txt", pred[::-1], "ace", [n.replace("/", "-") for n in names][::-1])
    args = [
        "eval-poses",
        "--pred",
        str(tmp_path / "pred.txt"),
        "--format",
        "ace",
        "--gt",
        str(data),
        "--gt-format",
        "scene",
        "--json",
        "--errors-out",
        str(tmp_path / "err.txt"),
    ]
    assert main(args) == 0
    got = json.loads(capsys.readouterr().out)
    t, r = independent_errors(pred, gt)
    assert got["n"] == 5 and abs(got["median_t_m"] - np.median(t)) < 1e-9 and abs(got["mean_r_deg"] - r.mean()) < 1e-6
    rows = [ln.split() for ln in (tmp_path / "err.txt").read_text().splitlines()[1:]]
    assert [x[0] for x in rows] == names
    np.testing.assert_allclose([float(x[1]) for x in rows], t, atol=1e-12)
    # the train split has other frames: every one of them is reported missing
    assert main(args[:-3] + ["--split", "train"]) == 2
    assert "3 ground-truth frame(s) have no prediction" in capsys.readouterr().err


@pytest.mark.parametrize("layout", ["cambridge", "dsacstar"])
def test_eval_poses_and_eval_agree_on_a_cambridge_scene(layout, tmp_path, capsys):
    """Both commands take the outdoor thresholds from ``Scene.outdoor``, whichever layout Cambridge comes in."""
    from dfnet.data.loading import load_scene
    from dfnet.training.dfnet import train_dfnet
    from dfnet.training.dfnet_config import DfnetConfig
    from tests.data._fixtures import write_cambridge, write_dsac

    data = tmp_path / layout
    (write_cambridge if layout == "cambridge" else write_dsac)(data, counts=(6, 4))
    assert load_scene(data).format == layout and load_scene(data).outdoor
    cfg = DfnetConfig().override(
        width_mult=0.0625,
        adapt_channels=4,
        feature_channels=4,
        weights="random",
        input_hw=(32, 48),
        triplet="none",
        rvs=False,
        render_pairs=False,
        epochs=1,
        batch_size=2,
        val_fraction=0.2,
    )
    run = train_dfnet(data, None, tmp_path / "run", cfg, progress=False)
    capsys.readouterr()
    assert main(["eval", str(run), "--json"]) == 0
    out = capsys.readouterr().out
    by_eval = json.loads(out[out.index("{") :])
    assert (
        main(
            [
                "eval-poses",
                "--pred",
                str(run / "predictions-test.txt"),
                "--gt",
                str(data),
                "--gt-format",
                "scene",
                "--json",
            ]
        )
        == 0
    )
    by_eval_poses = json.loads(capsys.readouterr().out)
    assert {"0.25m_2deg", "0.5m_5deg", "5m_10deg"} <= set(by_eval["acc"])
    assert by_eval_poses["acc"] == pytest.approx(by_eval["acc"]) and by_eval_poses["n"] == by_eval["n"] == 4
    assert by_eval_poses["median_t_m"] == pytest.approx(by_eval["median_t_m"], abs=1e-5)
