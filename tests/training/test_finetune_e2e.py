"""Seconds-long smoke test: fine-tune a tiny DFNet run against an analytic renderer, resume, localize a PNG."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import dfnet.models.nerfh as nerfh
from dfnet.checkpoint import save_checkpoint
from dfnet.cli.main import main
from dfnet.data.normalization import Normalization
from dfnet.errors import ConfigError
from dfnet.models.dfnet import load_dfnet, model_payload
from dfnet.runs import DfnetRun, load_run, write_run
from dfnet.training.dfnet_config import DfnetConfig
from dfnet.training.finetune import finetune
from dfnet.training.finetune_config import PRESETS, FinetuneConfig
from tests.training.dm_fakes import PlaneRenderer, look_down
from tests.training.test_finetune_step import _tiny_dfnet

pytestmark = pytest.mark.usefixtures("one_thread")

HW = (32, 32)
K = (16.0, 16.0, 16.0, 16.0)


def _write_scene(root: Path) -> None:
    """A 7-Scenes-layout scene of the textured plane: seq-01 train, seq-02 test, seq-03 unlabeled."""
    ren, norm = PlaneRenderer(), Normalization.identity()
    root.mkdir(parents=True)
    k = torch.tensor([K])
    for seq, split in ((1, "Train"), (2, "Test"), (3, "Unlabeled")):
        (root / f"{split}Split.txt").write_text(f"sequence{seq}\n")
        d = root / f"seq-{seq:02d}"
        d.mkdir(parents=True)
        for i in range(5):
            apr = look_down(0.06 * i - 0.1 + 0.02 * seq, 0.03 * i - 0.05, 2.0 + 0.02 * seq)[None]
            img = ren.render(apr.float(), k, HW, torch.ones(1, 10) / 10)[0].clamp(0, 1)
            Image.fromarray((img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)).save(
                d / f"frame-{i:06d}.color.png"
            )
            raw = np.vstack([norm.raw_from_apr(apr.double())[0].numpy(), [0, 0, 0, 1]])
            np.savetxt(d / f"frame-{i:06d}.pose.txt", raw)
    np.savetxt(root / "camera-intrinsics.txt", np.array([[K[0], 0, K[2]], [0, K[1], K[3]], [0, 0, 1]]))


@pytest.fixture()
def runs(tmp_path, monkeypatch):
    data = tmp_path / "scene"
    _write_scene(data)
    dfnet_run = tmp_path / "dfnet"
    save_checkpoint(dfnet_run / "model.pt", model_payload(_tiny_dfnet()))
    Normalization.identity().save(dfnet_run / "normalization.json")
    nerf_run = tmp_path / "nerf"
    nerf_run.mkdir()
    write_run(
        DfnetRun(
            path=dfnet_run, config=DfnetConfig(input_hw=HW, render_hw=(16, 16)).to_dict(), data=data, nerf=nerf_run
        )
    )
    monkeypatch.setattr(nerfh, "load_nerf", lambda run, device: PlaneRenderer(), raising=False)
    return data, dfnet_run, nerf_run


def test_finetune_resume_and_localize(runs, tmp_path, capsys):
    data, dfnet_run, nerf_run = runs
    out = tmp_path / "dm"
    cfg = dataclasses.replace(PRESETS["quick"], minutes=None, epochs=1, lr=1e-4)
    assert finetune(dfnet_run, nerf_run, data, out, cfg) == out
    saved = load_run(out, "finetune")
    assert saved.protocol == "clean" and saved.config["render_scale"] == 0.5
    assert saved.unlabeled["split"] == "unlabeled" and saved.input_hw == HW
    assert set(json.loads((out / "config.json").read_text())) == {  # one key for the NeRF-H run: 'nerf'
        "stage",
        "config",
        "data",
        "nerf",
        "dfnet_run",
        "dfnet",
        "protocol",
        "unlabeled",
        "input_hw",
    }
    metrics = json.loads((out / "metrics.json").read_text())
    # 5 unlabeled frames: positions 0 and 4 held out, 3 trained on; one epoch = 3 steps
    assert metrics["steps"] == 3 and metrics["unlabeled"]["n_holdout"] == 2
    assert metrics["protocol"] == "clean" and metrics["best_holdout_loss"] <= metrics["initial_holdout_loss"]
    assert (out / "normalization.json").read_text() == (dfnet_run / "normalization.json").read_text()
    model = load_dfnet(out)  # loadable like a DFNet run
    assert model.pose_head.weight.shape == (12, 32)

    common = [
        str(dfnet_run),
        "--nerf",
        str(nerf_run),
        "--unlabeled",
        str(data),
        "--out",
        str(out),
        "--preset",
        "quick",
        "--epochs",
        "2",
        "--resume",
        "--no-progress",
    ]
    assert main(["finetune", *common, "--lr", "1e-4"]) == 0
    assert "6 steps, protocol clean" in capsys.readouterr().out
    assert json.loads((out / "metrics.json").read_text())["steps"] == 6
    assert main(["finetune", *common, "--lr", "1e-3"]) == 2  # changed options cannot resume
    with pytest.raises(ConfigError):  # clean never trains on the evaluated split
        finetune(dfnet_run, nerf_run, f"{data}:test", tmp_path / "x", cfg)
    full = [*common[:5], "--out", str(tmp_path / "full"), "--preset", "quick", "--epochs", "1", "--render-scale"]
    assert main(["finetune", *full, "1.0", "--no-progress"]) == 0  # renders at the input size, kept for refinement
    assert json.loads((tmp_path / "full" / "config.json").read_text())["config"]["render_scale"] == 1.0
    assert main(["finetune", *full, "2", "--no-progress"]) == 2 and "render_scale" in capsys.readouterr().err

    # evaluable like a DFNet run, with and without test-time refinement
    from dfnet.evaluation.run_eval import evaluate_run

    plain, refined = evaluate_run(out, "test"), evaluate_run(out, "test", refine=3)
    assert plain["n"] == refined["n"] == 5 and refined["refine"] == 3
    assert (out / "eval-test-refine3.json").is_file() and refined["ms_per_image"] > plain["ms_per_image"]

    png = data / "seq-02" / "frame-000002.color.png"
    assert main(["localize", str(out), str(png), "--refine", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (r,) = doc["images"]
    assert r["name"] == png.name and r["refine_steps"] == 3 and r["ms"] > 0
    assert main(["localize", str(out), str(png), "--refine", "3", "--refine-matching", "photometric", "--json"]) == 0
    (photo,) = json.loads(capsys.readouterr().out)["images"]
    assert photo["loss"] < 0.5 and photo["loss"] != r["loss"]  # an RGB mean squared error, not the cosine loss
    assert main(["localize", str(out), str(png), "--refine", "3", "--refine-render-scale", "1", "--json"]) == 0
    (full,) = json.loads(capsys.readouterr().out)["images"]
    assert full["world_from_cam"] != r["world_from_cam"]  # renders at the input size, not the run's own
    assert len(r["world_from_cam"]) == 12 and len(r["quaternion_xyzw"]) == 4
    assert r["loss"] <= r["initial_loss"]
    rot = np.asarray(r["world_from_cam"]).reshape(3, 4)[:, :3]
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-5)
    assert main(["localize", str(dfnet_run), str(png)]) == 0
    assert "tum" in capsys.readouterr().out


def test_paper_protocol_subsamples_the_test_split(runs, tmp_path):
    data, dfnet_run, nerf_run = runs
    out = finetune(
        dfnet_run,
        nerf_run,
        data,
        tmp_path / "dm-paper",
        FinetuneConfig(protocol="paper", paper_skip=2, epochs=1, holdout_every=2),
    )
    u = load_run(out).unlabeled
    # test frames 0, 2, 4 (every 2nd); positions 0 and 2 held out
    assert u["protocol"] == "paper" and u["split"] == "test" and u["n_train"] == 1 and u["n_holdout"] == 2
    assert json.loads((out / "metrics.json").read_text())["protocol"] == "paper"
    # nothing held out: all three trained, and selection scores (some of) them
    out = finetune(
        dfnet_run,
        nerf_run,
        data,
        tmp_path / "dm-paper-all",
        FinetuneConfig(protocol="paper", paper_skip=2, epochs=1, holdout_every=0, max_holdout=2),
    )
    u = load_run(out).unlabeled
    assert u["n_train"] == 3 and u["n_holdout"] == 2 and u["holdout_trained"]
    assert json.loads((out / "metrics.json").read_text())["steps"] == 3
    with pytest.raises(ConfigError, match="holdout_every"):
        finetune(dfnet_run, nerf_run, data, tmp_path / "dm-one", FinetuneConfig(protocol="paper", holdout_every=1))


def test_process_clock_budget_ignores_time_spent_waiting(runs, tmp_path, monkeypatch):
    """A process-time budget counts this process's CPU time: steps that sleep 0.2 s (as steps wait when
    other jobs hold the cores) do not use it up, while the same wall-clock budget stops within 3 steps."""
    import time

    import dfnet.training.finetune as ft

    data, dfnet_run, nerf_run = runs
    real_step = ft.finetune_step

    def slow_step(*a, **k):
        time.sleep(0.2)
        return real_step(*a, **k)

    monkeypatch.setattr(ft, "finetune_step", slow_step)
    steps = {}
    for clock in ("wall", "process"):
        cfg = dataclasses.replace(PRESETS["quick"], minutes=0.6 / 60, epochs=2, budget_clock=clock)
        finetune(dfnet_run, nerf_run, data, tmp_path / clock, cfg)
        steps[clock] = json.loads((tmp_path / clock / "metrics.json").read_text())["steps"]
    assert steps["wall"] <= 3 and steps["process"] == 6  # 2 epochs of 3 frames


def test_cosine_schedule_lowers_the_rate_along_the_epoch_budget(runs, tmp_path, monkeypatch):
    import dfnet.training.finetune as ft

    data, dfnet_run, nerf_run = runs
    seen, real_step = [], ft.finetune_step

    def spy(model, extractor, renderer, frames, idx, mc, opt, *a, **k):
        seen.append(opt.param_groups[0]["lr"])
        return real_step(model, extractor, renderer, frames, idx, mc, opt, *a, **k)

    monkeypatch.setattr(ft, "finetune_step", spy)
    cfg = dataclasses.replace(PRESETS["quick"], minutes=None, epochs=2, lr=1e-4)
    finetune(dfnet_run, nerf_run, data, tmp_path / "cos", dataclasses.replace(cfg, lr_schedule="cosine"))
    n = len(seen)  # 2 epochs of 3 frames; step k runs at k / n of the budget
    assert n == 6 and np.allclose(seen, [1e-4 * 0.5 * (1 + np.cos(np.pi * k / n)) for k in range(n)])
    seen.clear()
    finetune(dfnet_run, nerf_run, data, tmp_path / "const", cfg)
    assert seen == [1e-4] * 6
    seen.clear()  # batches of 2 over 3 frames start at frames 0 and 2 of each epoch, the last one short
    pairs = dataclasses.replace(cfg, lr_schedule="cosine", batch_size=2)
    finetune(dfnet_run, nerf_run, data, tmp_path / "cos2", pairs)
    spent = [0, 1 / 3, 1 / 2, 5 / 6]
    assert np.allclose(seen, [1e-4 * 0.5 * (1 + np.cos(np.pi * f)) for f in spent])


def test_extractor_of_another_run_is_g_and_is_recorded(runs, tmp_path):
    """``extractor``: G is another DFNet run's model (the official pretrain_featurenet_path). At step 0 F is
    the same network either way, so the selection loss differs only through G; refinement of the run then
    matches with that G; an extractor is refused for photometric matching and at another input size."""
    from dfnet.localization.localize import RunLocalizer

    data, dfnet_run, nerf_run = runs
    ext_run = tmp_path / "wide"
    torch.manual_seed(1)
    wide = _tiny_dfnet().__class__(dataclasses.replace(_tiny_dfnet().arch, width_mult=0.125, feature_channels=4))
    save_checkpoint(ext_run / "model.pt", model_payload(wide))
    Normalization.identity().save(ext_run / "normalization.json")
    cfg = DfnetConfig(input_hw=HW, render_hw=(16, 16))
    write_run(DfnetRun(path=ext_run, config=cfg.to_dict(), data=data, nerf=nerf_run))
    ft = dataclasses.replace(PRESETS["quick"], minutes=None, epochs=1)
    own = finetune(dfnet_run, nerf_run, data, tmp_path / "own", ft)
    other = tmp_path / "other"
    cli = [str(dfnet_run), "--nerf", str(nerf_run), "--unlabeled", str(data), "--out", str(other), "--preset", "quick"]
    assert main(["finetune", *cli, "--epochs", "1", "--extractor", str(ext_run), "--no-progress"]) == 0
    loss = {r.name: json.loads((r / "metrics.json").read_text())["initial_holdout_loss"] for r in (own, other)}
    assert loss["own"] != pytest.approx(loss["other"])
    assert load_run(other).extractor_run == ext_run.resolve() and load_run(own).extractor_run is None
    assert "extractor_run" not in json.loads((own / "config.json").read_text())
    g = RunLocalizer(other, device="cpu").extractor
    assert g.arch.feature_channels == 4 and RunLocalizer(own, device="cpu").extractor.arch.feature_channels == 8

    photometric = dataclasses.replace(ft, matching="photometric")
    with pytest.raises(ConfigError, match="feature matching"):
        finetune(dfnet_run, nerf_run, data, tmp_path / "p", photometric, extractor=ext_run)
    write_run(DfnetRun(path=ext_run, config=dataclasses.replace(cfg, input_hw=(16, 16)).to_dict(), data=data))
    with pytest.raises(ConfigError, match="16x16 images"):
        finetune(dfnet_run, nerf_run, data, tmp_path / "size", ft, extractor=ext_run)


def test_photometric_weight_reaches_the_run_its_selection_and_its_refinement(runs, tmp_path):
    """``--photometric-weight``: L_dm plus that multiple of the RGB error (the official combine_loss_w). It is
    recorded, raises the selection loss at step 0 (F is the same network), and refinement of the run matches
    with it unless another kind of matching is asked for; photometric matching refuses it."""
    from dfnet.localization.refine import refine_config_for_run

    data, dfnet_run, nerf_run = runs
    ft = dataclasses.replace(PRESETS["quick"], minutes=None, epochs=1)
    own = finetune(dfnet_run, nerf_run, data, tmp_path / "own", ft)
    both = tmp_path / "both"
    cli = [str(dfnet_run), "--nerf", str(nerf_run), "--unlabeled", str(data), "--out", str(both), "--preset", "quick"]
    assert main(["finetune", *cli, "--epochs", "1", "--photometric-weight", "50", "--no-progress"]) == 0
    loss = {r.name: json.loads((r / "metrics.json").read_text())["initial_holdout_loss"] for r in (own, both)}
    assert loss["both"] > loss["own"]
    run = load_run(both)
    assert run.config["photometric_weight"] == 50.0
    assert refine_config_for_run(run).matching.photometric_weight == 50.0
    assert refine_config_for_run(run, matching="photometric").matching.photometric_weight == 0.0
    assert refine_config_for_run(load_run(own)).matching.photometric_weight == 0.0
    with pytest.raises(ConfigError, match="photometric_weight"):
        finetune(
            dfnet_run,
            nerf_run,
            data,
            tmp_path / "p",
            dataclasses.replace(ft, matching="photometric", photometric_weight=1.0),
        )


def test_label_weight_trains_on_the_frames_the_dfnet_run_trained_on(runs, tmp_path, monkeypatch, capsys):
    """``--label-weight``: each step also draws one labelled frame per unlabeled image from the DFNet run's
    ``split.json`` 'train' list (its validation frames never), the weight is recorded and fixed on resume, and a
    DFNet run without its split is refused naming the file."""
    import dfnet.training.finetune as ft_module

    data, dfnet_run, nerf_run = runs
    out = tmp_path / "labelled"
    cli = [str(dfnet_run), "--nerf", str(nerf_run), "--unlabeled", str(data), "--out", str(out), "--preset", "quick"]
    assert main(["finetune", *cli, "--epochs", "1", "--label-weight", "5", "--no-progress"]) != 0
    assert f"{dfnet_run / 'split.json'}: expected the DFNet run's split" in capsys.readouterr().err
    names = [f"seq-01/frame-{i:06d}.color.png" for i in range(5)]
    (dfnet_run / "split.json").write_text(json.dumps({"rule": "files", "train": names[:4], "val": names[4:]}))
    seen: list[list[str]] = []
    step = ft_module.finetune_step

    def spy(*args, **kwargs):
        lab = kwargs.get("labelled", args[-1])
        seen.append([lab.frames.names[i] for i in lab.idx.tolist()])
        return step(*args, **kwargs)

    monkeypatch.setattr(ft_module, "finetune_step", spy)
    assert main(["finetune", *cli, "--epochs", "1", "--label-weight", "5", "--force", "--no-progress"]) == 0
    assert seen and all(len(s) == 1 for s in seen)  # batch 1: one labelled frame per step
    assert {n for s in seen for n in s} <= set(names[:4])
    assert load_run(out).config["label_weight"] == 5.0
    assert main(["finetune", *cli, "--epochs", "2", "--label-weight", "1", "--resume", "--no-progress"]) != 0
    assert "cannot resume with changed options ['label_weight']" in capsys.readouterr().err
    assert main(["finetune", *cli, "--epochs", "1", "--label-weight", "-1", "--force", "--no-progress"]) != 0
    assert "label_weight weighs the pose loss of labelled frames, >= 0" in capsys.readouterr().err
