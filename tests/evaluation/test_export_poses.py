"""`dfnet export-poses`: a run's predictions (and its ground truth) written as a pose file."""

import numpy as np
import pytest

import dfnet.evaluation.run_eval as run_eval
from dfnet.cli.main import main
from dfnet.evaluation.compare import evaluate_pose_files
from dfnet.evaluation.predictions import Predictions
from tests.evaluation.test_plots import circle_poses

NAMES = tuple(f"seq-02/frame-{i:06d}.color.png" for i in range(20))


@pytest.mark.parametrize("fmt", ["12col", "tum"])
def test_export_poses_writes_predictions_and_ground_truth(tmp_path, monkeypatch, capsys, fmt):
    gt = circle_poses()
    pred = gt.copy()
    pred[:, :, 3] += 0.02
    calls = []

    def fake_predict(run, split, refine=0):
        calls.append((run, split, refine))
        return Predictions(names=NAMES, world_from_cam=pred, gt=gt, ms_per_image=1.0)

    monkeypatch.setattr(run_eval, "predict_split", fake_predict)
    p, g = tmp_path / "pred.txt", tmp_path / "gt.txt"
    assert (
        main(
            [
                "export-poses",
                str(tmp_path / "run"),
                "--out",
                str(p),
                "--format",
                fmt,
                "--gt-out",
                str(g),
                "--split",
                "val",
                "--refine",
                "3",
            ]
        )
        == 0
    )
    assert calls == [(tmp_path / "run", "val", 3)]
    assert capsys.readouterr().out.split() == [str(p), str(g)]
    got = evaluate_pose_files(p, g, fmt)
    assert got["n"] == 20 and got["median_t_m"] == pytest.approx(np.sqrt(3) * 0.02, abs=1e-9)
    assert "export-poses" in p.read_text().splitlines()[0]
