"""SIGKILL a training stage at random moments, resume it, and reach the uninterrupted run's exact weights.

Deterministic mode (one thread, ``torch.use_deterministic_algorithms``), a steps budget (a time budget can
never resume exactly), a checkpoint after every step (``checkpoint_seconds=0``). After every kill each
``checkpoint.pt``/``model.pt`` present must load (atomic writes: temp file, fsync, rename), and the only
other files a kill may leave are the hidden ``.NAME.*.tmp`` temp files, which resume ignores.
"""

import dataclasses
import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from dfnet.checkpoint import load_checkpoint
from dfnet.data.synthetic import make_scene
from dfnet.errors import TrainingDiverged

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
from _stage_runner import nerf_config  # noqa: E402
from test_ddp_stages import _env, max_weight_diff  # noqa: E402

RUN_FILES = {
    "config.json",
    "normalization.json",
    "checkpoint.pt",
    "model.pt",
    "split.json",
    "pairs.pt",
    "metrics.json",
    "history.json",
}


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_scene(
        tmp_path_factory.mktemp("killscene") / "room",
        height=24,
        width=32,
        n_train=8,
        n_test=4,
        n_unlabeled=0,
        device="cpu",
    )


def _start(spec: dict, path: Path) -> subprocess.Popen:
    path.write_text(json.dumps(spec))
    return subprocess.Popen(
        [sys.executable, str(HERE / "_stage_runner.py"), str(path)],
        env=_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _check_run_folder(run: Path) -> int:
    """Every checkpoint present loads; anything else is a hidden temp file. Returns the checkpoint's step."""
    step = -1
    for f in run.iterdir():
        if f.name in ("checkpoint.pt", "model.pt", "pairs.pt"):
            ck = load_checkpoint(f)
            if f.name == "checkpoint.pt":
                step = int(ck["step"] if "step" in ck else ck["loop"]["steps"])
        else:
            assert f.name in RUN_FILES or (f.name.startswith(".") and f.name.endswith(".tmp")), f.name
    return step


def _kill_and_resume(spec: dict, tmp: Path, rng: random.Random, max_kills: int = 3) -> list[int]:
    """Run ``spec`` with SIGKILLs after random delays (once training has started), resuming until it finishes;
    returns the checkpoint step found after each kill."""
    run, killed_at = Path(spec["out"]), []
    for attempt in range(max_kills + 1):
        proc = _start({**spec, "resume": attempt > 0}, tmp / f"kill-{attempt}.json")
        if attempt == max_kills:
            break
        before = (run / "checkpoint.pt").stat().st_mtime_ns if (run / "checkpoint.pt").exists() else None
        t_end = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < t_end:  # wait for this attempt's first checkpoint
            ck = run / "checkpoint.pt"
            if ck.exists() and ck.stat().st_mtime_ns != before:
                break
            time.sleep(0.02)
        time.sleep(rng.uniform(0.0, 0.2))  # short: on a quiet machine a whole run takes about a second
        if proc.poll() is not None:  # finished before the kill
            break
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        killed_at.append(_check_run_folder(run))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    return killed_at


def test_nerf_sigkill_resume_matches_uninterrupted(scene, tmp_path):
    cfg = {"steps": 40, "checkpoint_seconds": 0.0}
    ref = _start(
        {"stage": "nerf", "scene": str(scene), "out": str(tmp_path / "ref"), "config": cfg}, tmp_path / "ref.json"
    )
    killed = _kill_and_resume(
        {"stage": "nerf", "scene": str(scene), "out": str(tmp_path / "killed"), "config": cfg},
        tmp_path,
        random.Random(7),
        max_kills=2,
    )
    _, err = ref.communicate(timeout=120)
    assert ref.returncode == 0, err[-3000:]
    print(f"nerf killed at checkpoint steps {killed}")
    # a kill can land after the last checkpoint (before exit); at least one must land mid-run
    assert killed and all(0 < s <= 40 for s in killed) and any(s < 40 for s in killed)
    assert _check_run_folder(tmp_path / "killed") == 40
    assert load_checkpoint(tmp_path / "killed" / "model.pt")["step"] == 40
    assert max_weight_diff(tmp_path / "ref", tmp_path / "killed") == 0.0


def test_dfnet_sigkill_resume_matches_uninterrupted(scene, tmp_path):
    from dfnet.training.nerf import train_nerf

    nerf = train_nerf(
        scene, tmp_path / "nerf", dataclasses.replace(nerf_config({}), steps=2), device="cpu", progress=False
    )
    spec = {
        "stage": "dfnet",
        "scene": str(scene),
        "nerf": str(nerf),
        "config": {"epochs": 6, "rvs_every": 3, "checkpoint_every_s": 0.0},
    }  # 3 batches an epoch: 18 steps
    ref = _start({**spec, "out": str(tmp_path / "ref")}, tmp_path / "ref.json")
    killed = _kill_and_resume({**spec, "out": str(tmp_path / "killed")}, tmp_path, random.Random(11), max_kills=2)
    _, err = ref.communicate(timeout=120)
    assert ref.returncode == 0, err[-3000:]
    print(f"dfnet killed at checkpoint steps {killed}")
    assert killed and all(0 < s <= 18 for s in killed) and any(s < 18 for s in killed)
    assert _check_run_folder(tmp_path / "killed") == 18
    for name in ("model.pt", "checkpoint.pt"):
        assert max_weight_diff(tmp_path / "ref", tmp_path / "killed", name) == 0.0, name
    a, b = (load_checkpoint(tmp_path / r / "checkpoint.pt") for r in ("ref", "killed"))
    assert a["optimizer"]["param_groups"][0]["lr"] == b["optimizer"]["param_groups"][0]["lr"]
    assert torch.equal(a["generator"], b["generator"]) and a["loop"]["best_val"] == b["loop"]["best_val"]


def test_nerf_non_finite_loss_stops_and_keeps_last_good_checkpoint(scene, tmp_path, monkeypatch):
    from dfnet.models.nerfh.grid import GridField
    from dfnet.training.nerf import train_nerf

    real_loss = GridField.loss

    def poisoned(self, out, target, step=0):
        loss, terms = real_loss(self, out, target, step)
        return (loss * float("nan"), terms) if step >= 3 else (loss, terms)

    monkeypatch.setattr(GridField, "loss", poisoned)
    run = tmp_path / "nan"
    with pytest.raises(TrainingDiverged, match="step 3"):
        train_nerf(
            scene,
            run,
            dataclasses.replace(nerf_config({}), steps=10, checkpoint_seconds=0.0),
            device="cpu",
            progress=False,
        )
    ck = load_checkpoint(run / "checkpoint.pt")
    assert ck["step"] == 3 and load_checkpoint(run / "model.pt")["step"] == 3
    assert all(torch.isfinite(v).all() for v in ck["model"].values() if v.is_floating_point())


def test_dfnet_non_finite_loss_stops_and_keeps_last_good_checkpoint(tmp_path, monkeypatch):
    import dfnet.training.dfnet_step as loop
    from dfnet.training.dfnet import train_dfnet
    from tests.training.dfnet_fakes import FloorRenderer, make_floor_scene
    from tests.training.test_dfnet_train import TINY

    scene = make_floor_scene(tmp_path / "floor", n_train=10, n_test=2)
    real_pose_loss, calls = loop.pose_loss, {"n": 0}

    def poisoned(*args, **kw):  # calls: 2 per step (pairs, RVS), 1 per validation: step 3's RVS term is NaN
        calls["n"] += 1
        loss = real_pose_loss(*args, **kw)
        return loss * float("nan") if calls["n"] > 6 else loss

    monkeypatch.setattr(loop, "pose_loss", poisoned)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with pytest.raises(TrainingDiverged, match="non-finite"):
            train_dfnet(
                scene,
                None,
                tmp_path / "run",
                dataclasses.replace(TINY, epochs=3, checkpoint_every_s=0.0),
                renderer=FloorRenderer(),
                progress=False,
            )
    finally:
        torch.set_num_threads(n)
    ck = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert ck["loop"]["steps"] == 2 and load_checkpoint(tmp_path / "run" / "model.pt")["epoch"] == 0
    assert all(torch.isfinite(v).all() for v in ck["model"].values() if v.is_floating_point())
