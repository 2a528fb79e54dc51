import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest

from dfnet.cli.main import main
from dfnet.evaluation.compare import evaluate_pose_files
from dfnet.evaluation.posefiles import write_poses
from dfnet.evaluation.report import collect_results, figure_count, read_run, run_label, write_report
from dfnet.runs import DfnetRun, FinetuneRun, NerfRun, write_run
from dfnet.training.dfnet_config import DfnetConfig
from dfnet.training.finetune_config import FinetuneConfig
from dfnet.training.nerf_config import NerfTrainConfig
from tests.evaluation.test_plots import circle_poses

NAMES = [f"seq-02/frame-{i:06d}.color.png" for i in range(20)]


def _record(path, stage, options, label=None, protocol="clean"):
    """The record of a run folder of ``stage`` trained with ``options`` (on a dataset that is not there)."""
    data = Path("/nonexistent")
    if stage == "nerf":
        return NerfRun(path=path, config=NerfTrainConfig(**options).to_dict(), data=data, hw=(6, 8), label=label)
    dfnet = DfnetRun(
        path=path, config=DfnetConfig(**options if stage == "dfnet" else {}).to_dict(), data=data, label=label
    )
    if stage == "dfnet":
        return dfnet
    return FinetuneRun(
        path=path,
        config=FinetuneConfig(render_scale=0.25, **options).to_dict(),
        data=data,
        nerf=data / "nerf",
        dfnet_run=path,
        source=dfnet,
        protocol=protocol,
        input_hw=(6, 8),
        label=label,
    )


def fake_run(root, name, stage, noise, config=None, seed=0):
    """A run folder as `dfnet eval` leaves it: config.json, eval-test.json, predictions-test.txt (+ gt-test.txt)."""
    run = root / name
    run.mkdir()
    write_run(_record(run, stage, config or {}))
    gt = circle_poses()
    pred = gt.copy()
    pred[:, :, 3] += np.random.default_rng(seed).normal(scale=noise, size=(20, 3))
    write_poses(run / "predictions-test.txt", pred, "12col", NAMES)
    write_poses(run / "gt-test.txt", gt, "12col", NAMES)
    metrics = evaluate_pose_files(run / "predictions-test.txt", run / "gt-test.txt")
    (run / "eval-test.json").write_text(json.dumps({**metrics, "ms_per_image": 3.5}))
    return run, metrics


def test_labels_from_config(tmp_path):
    assert run_label(_record(tmp_path, "dfnet", {"render_pairs": False, "rvs": False})) == "PoseNet-style baseline"
    assert run_label(_record(tmp_path, "finetune", {})) == "DFNet_dm"
    assert run_label(_record(tmp_path, "finetune", {}, protocol="paper")) == "DFNet_dm (paper protocol)"
    assert run_label(_record(tmp_path, "dfnet", {}, label="mine")) == "mine"


def test_report_from_fake_runs(tmp_path):
    base, m_base = fake_run(tmp_path, "baseline", "dfnet", 0.3, {"render_pairs": False, "rvs": False}, seed=1)
    dm, m_dm = fake_run(tmp_path, "dm", "finetune", 0.02, seed=2)
    df, m_df = fake_run(tmp_path, "dfnet", "dfnet", 0.1, {"render_pairs": True, "rvs": True}, seed=3)
    out = tmp_path / "report"
    md = write_report([dm, base, df, tmp_path / "not-a-run", dm], out)  # a run given twice counts once
    text = md.read_text()
    # the results table, in the paper's format and in method order
    assert "| method | median (m / °) | 2cm / 2deg | 5cm / 5deg | 10cm / 10deg |" in text
    rows = [line for line in text.splitlines() if line.startswith("| PoseNet") or line.startswith("| DFNet")]
    assert [r.split(" | ")[0] for r in rows[:3]] == ["| PoseNet-style baseline", "| DFNet", "| DFNet_dm"]
    assert f"{m_dm['median_t_m']:.3f} m / {m_dm['median_r_deg']:.2f}°" in rows[2]
    assert f"{100 * m_base['acc']['10cm_10deg']:.1f}%" in rows[0]
    assert "Ordering by median translation error: DFNet_dm" in text
    # figures exist, are linked from the markdown and embedded in the html
    for fig in ("trajectories.png", "error_cdfs.png"):
        assert (out / "figures" / fig).stat().st_size > 1000 and f"figures/{fig}" in text
    html = (out / "report.html").read_text()
    assert figure_count(html) == 2 and "<table>" in html and "src='figures" not in html
    first = re.search(r"data:image/png;base64,([A-Za-z0-9+/=]+)", html).group(1)
    assert base64.b64decode(first)[:8] == b"\x89PNG\r\n\x1a\n"
    # what could not be made is listed, not crashed on
    assert "## Missing" in text and "not-a-run" in text and "no NeRF-H run" in text


def test_refinement_rows_are_named_by_their_settings(tmp_path):
    run, metrics = fake_run(tmp_path, "dfnet", "dfnet", 0.05)
    refined = {
        "eval-test-refine50.json": {"refine": 50},
        "eval-test-refine50-photometric-scale1.json": {
            "refine": 50,
            "refine_matching": "photometric",
            "refine_render_scale": 1.0,
        },
    }
    for name, how in refined.items():
        (run / name).write_text(json.dumps({**metrics, **how}))
    labels = {r.label for r in collect_results(read_run(run), "test")}
    assert labels == {
        "DFNet",
        "DFNet + 50-step refinement",
        "DFNet + 50-step photometric refinement (render scale 1)",
    }


def test_report_cli_without_renders(tmp_path, capsys):
    run, _ = fake_run(tmp_path, "dfnet", "dfnet", 0.05)
    (run / "predictions-test.txt").unlink()
    assert main(["report", str(run), "--out", str(tmp_path / "r"), "--no-renders"]) == 0
    text = (tmp_path / "r" / "report.md").read_text()
    assert "| DFNet |" in text and "no predictions-test.txt" in text and "skipped (renders=False)" in text
    assert str(tmp_path / "r" / "report.md") in capsys.readouterr().out


@pytest.mark.parametrize("fmt", ["12col", "tum", "ace", "mapfree"])
def test_export_predictions_round_trip(tmp_path, fmt):
    from dfnet.evaluation.export import export_predictions

    gt = circle_poses()
    pred = gt.copy()
    pred[:, :, 3] += 0.01
    p = export_predictions(tmp_path / "p.txt", NAMES, pred, gt, fmt, loss=np.linspace(0, 1, 20), header="h")
    g = export_predictions(tmp_path / "g.txt", NAMES, gt, None, fmt)
    got = evaluate_pose_files(p, g, fmt)
    assert got["median_t_m"] == pytest.approx(np.sqrt(3) * 0.01, abs=1e-9) and got["n"] == 20
    first = next(ln for ln in p.read_text().splitlines() if not ln.startswith("#"))
    if fmt == "tum":  # numeric timestamps for evo; names listed in the comments
        assert first.split()[0] == "0" and "# frame 19: seq-02/frame-000019.color.png" in p.read_text()
    if fmt == "ace":
        assert first.startswith("seq-02-frame-000000.color.png ") and first.split()[-1] == "0"
        assert float(first.split()[9]) == pytest.approx(np.sqrt(3) * 0.01)  # tr_err_m column
    if fmt == "mapfree":
        assert float(first.split()[-1]) == 1.0  # confidence 1 / (1 + loss) with loss 0
