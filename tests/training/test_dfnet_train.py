"""DFNet stage smoke tests: train, checkpoint, exact resume, baseline, evaluation (seconds, CPU)."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

import dfnet.training.dfnet as dfnet_stage
import dfnet.training.loop as stage_loop
from dfnet.checkpoint import load_checkpoint
from dfnet.errors import ConfigError
from dfnet.evaluation.run_eval import evaluate_run, predict_split
from dfnet.models.dfnet import load_dfnet
from dfnet.training.dfnet import DfnetConfig, pose_run_path, train_dfnet, train_dfnet_after_pose_run
from tests.training.dfnet_fakes import HW, FloorRenderer, make_floor_scene

TINY = DfnetConfig().override(
    width_mult=0.125,
    adapt_channels=8,
    feature_channels=8,
    weights="random",
    input_hw=HW,
    render_hw=(16, 24),
    triplet_distance="paper",
    lr=1e-3,
    rvs_every=2,
    epochs=2,
    val_fraction=0.15,
    render_batch=16,
)

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_floor_scene(tmp_path_factory.mktemp("floor"))


def _states_equal(a, b):
    return all(torch.equal(a[k], b[k]) for k in a)


def test_train_writes_run_and_eval(scene, tmp_path):
    r = FloorRenderer()
    run = train_dfnet(scene, None, tmp_path / "run", TINY, renderer=r, progress=False)
    for f in (
        "config.json",
        "normalization.json",
        "checkpoint.pt",
        "model.pt",
        "metrics.json",
        "pairs.pt",
        "split.json",
    ):
        assert (run / f).is_file(), f
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["epochs"] == 2 and metrics["stop_reason"] == "epochs"
    assert metrics["n_val"] == 2 and metrics["n_train"] == 14 and metrics["steps"] == 2 * (14 // 4)
    split = json.loads((run / "split.json").read_text())
    assert not set(split["val"]) & set(split["train"]) and all(n.startswith("seq-01") for n in split["val"])
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["stage"] == "dfnet" and cfg["config"]["input_hw"] == list(HW)
    # pairs rendered once (14 frames in one call), RVS at epoch 0 only (rvs_every=2, 2 epochs)
    assert r.calls == 2
    model = load_dfnet(run, "cpu")
    assert model.arch.width_mult == 0.125
    res = evaluate_run(run, "test")
    assert res["n"] == 6 and set(res) >= {"median_t_m", "median_r_deg", "mean_t_m", "mean_r_deg", "acc", "ms_per_image"}
    assert (run / "eval-test.json").is_file()
    lines = [ln for ln in (run / "predictions-test.txt").read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == 6 and len(lines[0].split()) == 13
    p = predict_split(run, "test")
    rot = p.world_from_cam[:, :, :3]
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-6)  # projected onto SO(3)
    with pytest.raises(ConfigError, match="resume"):
        train_dfnet(scene, None, run, TINY, renderer=r, progress=False)


def test_resume_continues_exactly(scene, tmp_path):
    """Exposure jitter on: its draws are seeded by the step, so a resumed run draws the same ones."""
    cfg3 = replace(TINY, epochs=3, exposure_jitter=1.0)
    straight = train_dfnet(scene, None, tmp_path / "a", cfg3, renderer=FloorRenderer(), progress=False)
    half = train_dfnet(scene, None, tmp_path / "b", replace(cfg3, epochs=1), renderer=FloorRenderer(), progress=False)
    train_dfnet(scene, None, half, cfg3, resume=True, renderer=FloorRenderer(), progress=False)
    a = load_checkpoint(straight / "checkpoint.pt")
    b = load_checkpoint(half / "checkpoint.pt")
    assert a["loop"]["steps"] == b["loop"]["steps"] == 9
    assert _states_equal(a["model"], b["model"])


class StopAfter:
    """Pretends SIGINT arrives after 4 steps (mid-epoch: 3 steps per epoch)."""

    def __init__(self):
        self.n = 0

    @property
    def requested(self):
        self.n += 1
        return self.n > 4

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None


class StopNow(StopAfter):
    """Pretends SIGINT arrives before the first step's check."""

    requested = True


def test_interrupt_mid_epoch_then_resume(scene, tmp_path, monkeypatch):
    straight = train_dfnet(scene, None, tmp_path / "a", TINY, renderer=FloorRenderer(), progress=False)
    monkeypatch.setattr(stage_loop, "StopRequest", StopAfter)  # the stop signal of every stage's loop
    cut = train_dfnet(scene, None, tmp_path / "b", TINY, renderer=FloorRenderer(), progress=False)
    ck = load_checkpoint(cut / "checkpoint.pt")
    assert (ck["loop"]["epoch"], ck["loop"]["batch"]) == (1, 1)  # the 5th check is in epoch 1
    assert json.loads((cut / "metrics.json").read_text())["stop_reason"] == "interrupted"
    monkeypatch.undo()
    train_dfnet(scene, None, cut, TINY, resume=True, renderer=FloorRenderer(), progress=False)
    final = load_checkpoint(cut / "checkpoint.pt")
    assert final["loop"]["steps"] == 6
    assert _states_equal(load_checkpoint(straight / "checkpoint.pt")["model"], final["model"])


def test_baseline_needs_no_nerf_and_options_are_checked(scene, tmp_path, monkeypatch):
    base = replace(TINY, triplet="none", rvs=False, render_pairs=False, epochs=1)
    monkeypatch.chdir(scene.parent)  # a relative data path is saved absolute, so the run works from anywhere
    run = train_dfnet(scene.name, None, tmp_path / "base", base, progress=False)
    assert (run / "model.pt").is_file() and not (run / "pairs.pt").exists()
    assert json.loads((run / "config.json").read_text())["data"] == str(scene.resolve())
    with pytest.raises(ConfigError, match="rendered pairs"):
        train_dfnet(scene, None, tmp_path / "bad", replace(base, triplet="mining"), progress=False)
    with pytest.raises(ConfigError, match="NeRF-H run"):
        train_dfnet(scene, None, tmp_path / "bad2", TINY, progress=False)


def test_cosine_schedule_lowers_the_rate_along_the_epoch_budget(scene, tmp_path, monkeypatch):
    base = replace(TINY, triplet="none", rvs=False, render_pairs=False, epochs=3)
    seen = []
    real_step = dfnet_stage.train_step

    def spy(model, opt, *args):
        seen.append(opt.param_groups[0]["lr"])
        return real_step(model, opt, *args)

    monkeypatch.setattr(dfnet_stage, "train_step", spy)
    train_dfnet(scene, None, tmp_path / "cos", replace(base, lr_schedule="cosine", lr_final=0.01), progress=False)
    n = len(seen)  # 3 epochs of 14 // 4 batches; step k runs at k / n of the budget
    expected = [1e-3 * (0.01 + 0.99 * 0.5 * (1 + np.cos(np.pi * k / n))) for k in range(n)]
    assert n == 9 and np.allclose(seen, expected) and seen[0] == 1e-3 and seen[-1] < 0.05e-3
    seen.clear()
    train_dfnet(scene, None, tmp_path / "plateau", base, progress=False)
    assert seen == [1e-3] * 9  # the plateau rule (patience 50 epochs) has not lowered it
    with pytest.raises(ConfigError, match="lr_final"):
        train_dfnet(scene, None, tmp_path / "bad", replace(base, lr_final=0.0), progress=False)


def test_pose_run_first_then_dfnet_from_its_weights(scene, tmp_path, monkeypatch):
    cfg = replace(TINY, epochs=1, minutes=10.0)  # the epoch cap stops both runs; the split of minutes is checked
    run = train_dfnet_after_pose_run(
        scene, None, tmp_path / "dfnet", cfg, 4.0, renderer=FloorRenderer(), progress=False
    )
    pose = pose_run_path(run)
    assert pose == tmp_path / "dfnet-pose"
    pose_cfg = json.loads((pose / "config.json").read_text())["config"]
    assert pose_cfg["triplet"] == "none" and not pose_cfg["rvs"] and not pose_cfg["render_pairs"]
    assert pose_cfg["minutes"] == 4.0 and not (pose / "pairs.pt").exists()
    dfnet_cfg = json.loads((run / "config.json").read_text())["config"]
    assert dfnet_cfg["weights"] == str(pose / "model.pt") and dfnet_cfg["minutes"] == 6.0
    assert dfnet_cfg["triplet"] == "mining" and (run / "pairs.pt").is_file()
    # the pose run regresses in DFNet's APR frame: the renderer's normalisation, not the automatic one
    assert (pose / "normalization.json").read_text() == (run / "normalization.json").read_text()
    assert json.loads((run / "normalization.json").read_text())["source"] == "identity"
    # rerunning (here: resuming the finished DFNet run) reuses the finished pose run as it is
    stamp = (pose / "model.pt").stat().st_mtime_ns
    again = {"resume": True, "renderer": FloorRenderer(), "progress": False}
    train_dfnet_after_pose_run(scene, None, tmp_path / "dfnet", cfg, 4.0, **again)
    assert (pose / "model.pt").stat().st_mtime_ns == stamp
    with pytest.raises(ConfigError, match="time budget"):
        train_dfnet_after_pose_run(scene, None, tmp_path / "x", replace(cfg, minutes=None), 4.0, progress=False)
    monkeypatch.setattr(stage_loop, "StopRequest", StopNow)  # Ctrl-C during the pose run: DFNet must not start
    cut = train_dfnet_after_pose_run(scene, None, tmp_path / "cut", cfg, 4.0, renderer=FloorRenderer(), progress=False)
    assert cut == tmp_path / "cut-pose" and not (tmp_path / "cut").exists()
    with pytest.raises(ConfigError, match="time budget"):
        train_dfnet_after_pose_run(scene, None, tmp_path / "x", cfg, 10.0, progress=False)


def test_cli_train_baseline_and_eval(scene, tmp_path, capsys):
    from dfnet.cli.main import main

    run = tmp_path / "cli"
    assert (
        main(
            [
                "train",
                str(scene),
                "--out",
                str(run),
                "--preset",
                "synthetic",
                "--epochs",
                "1",
                "--no-rvs",
                "--no-render-pairs",
                "--triplet",
                "none",
                "--triplet-weight",
                "0.5",
                "--width-mult",
                "0.125",
                "--adapt-channels",
                "4",
                "--feature-channels",
                "8",
                "--no-progress",
            ]
        )
        == 0
    )
    cfg = json.loads((run / "config.json").read_text())["config"]
    assert cfg["minutes"] is None and cfg["epochs"] == 1
    assert (cfg["width_mult"], cfg["adapt_channels"], cfg["feature_channels"]) == (0.125, 4, 8)  # not the preset's
    assert cfg["triplet_weight"] == 0.5
    assert main(["eval", str(run), "--json"]) == 0
    out = capsys.readouterr().out
    result = json.loads(out[out.index("{") :])
    assert result["n"] == 6 and result["split"] == "test"
    assert main(["train", str(scene), "--out", str(tmp_path / "x"), "--preset", "synthetic", "--epochs", "1"]) == 2
    warmup_too_long = ["--preset", "synthetic", "--minutes", "1", "--pose-warmup", "5", "--no-progress"]
    assert main(["train", str(scene), "--out", str(tmp_path / "y"), *warmup_too_long]) == 2
    assert "needs a time budget (--minutes) above it" in capsys.readouterr().err


def test_eval_with_refinement_uses_renderer(scene, tmp_path):
    r = FloorRenderer()
    run = train_dfnet(scene, None, tmp_path / "run", replace(TINY, epochs=1), renderer=r, progress=False)
    p0 = predict_split(run, "test")
    p = predict_split(run, "test", refine=2, renderer=r)
    assert p.loss is not None and p.loss.shape == (6,) and np.isfinite(p.loss).all()
    assert not np.allclose(p.world_from_cam, p0.world_from_cam)  # the refinement moved the poses
    res = evaluate_run(run, "test", refine=2, renderer=r)
    assert res["refine"] == 2 and (run / "eval-test-refine2.json").is_file() and "refine_matching" not in res
    # the photometric loss instead of the run's feature loss: other poses, their own result files
    photo = predict_split(run, "test", refine=2, renderer=r, refine_matching="photometric")
    assert not np.allclose(photo.world_from_cam, p.world_from_cam)
    res = evaluate_run(run, "test", refine=2, refine_matching="photometric", renderer=r)
    assert res["refine_matching"] == "photometric" and (run / "eval-test-refine2-photometric.json").is_file()
    # renders at the input size instead of the run's half size: other poses, their own result files
    full = predict_split(run, "test", refine=2, renderer=r, refine_render_scale=1.0)
    assert not np.allclose(full.world_from_cam, p.world_from_cam)
    res = evaluate_run(run, "test", refine=2, refine_render_scale=1.0, renderer=r)
    assert res["refine_render_scale"] == 1.0 and (run / "eval-test-refine2-scale1.json").is_file()
    with pytest.raises(ConfigError, match=r"render scale is a fraction of the input size, in \(0, 1\]: 2"):
        predict_split(run, "test", refine=2, renderer=r, refine_render_scale=2.0)
