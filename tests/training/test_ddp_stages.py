"""2-process (torchrun, gloo, CPU) stage training equals 1-process training at the same global batch.

Each pair of runs goes through ``_stage_runner.py`` subprocesses (one thread, deterministic algorithms);
the 1-process and the torchrun run start together to save wall time.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dfnet.data.synthetic import make_scene
from dfnet.training.checkpoint import load_checkpoint

HERE = Path(__file__).parent
RUNNER = HERE / "_stage_runner.py"
TORCHRUN = Path(sys.executable).parent / "torchrun"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_scene(tmp_path_factory.mktemp("ddpscene") / "room", height=24, width=32, n_train=8, n_test=4,
                      n_unlabeled=4, device="cpu")


def _env():
    src = str(HERE.parents[1] / "src")
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([src, str(HERE)])}


def run_stages(*runs: tuple[dict, int], tmp: Path) -> None:
    """Run each (spec, number of processes) at the same time and wait for all."""
    procs = []
    for spec, nproc in runs:
        path = tmp / f"spec-{Path(spec['out']).name}.json"
        path.write_text(json.dumps(spec))
        cmd = [sys.executable, str(RUNNER), str(path)] if nproc == 1 else [
            str(TORCHRUN), "--standalone", f"--nproc_per_node={nproc}", str(RUNNER), str(path)]
        procs.append(subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
    for p in procs:
        _, err = p.communicate(timeout=180)
        assert p.returncode == 0, err[-3000:]


def max_weight_diff(a: Path, b: Path, name: str = "model.pt") -> float:
    """Largest absolute difference between the float tensors of two checkpoints' ``model`` state dicts."""
    wa, wb = load_checkpoint(a / name if name else a)["model"], load_checkpoint(b / name if name else b)["model"]
    assert wa.keys() == wb.keys()
    return max(float((wa[k].double() - wb[k].double()).abs().max()) for k in wa if wa[k].is_floating_point())


@pytest.fixture(scope="module")
def nerf_runs(scene, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ddpnerf")
    cfg = {"steps": 4, "jitter_shards": 2, "checkpoint_seconds": 1e9}
    one, two = tmp / "one", tmp / "two"
    run_stages(({"stage": "nerf", "scene": str(scene), "out": str(one), "config": cfg}, 1),
               ({"stage": "nerf", "scene": str(scene), "out": str(two), "config": {**cfg, "jitter_shards": 1}}, 2),
               tmp=tmp)
    return one, two


def test_nerf_two_processes_match_one(nerf_runs):
    one, two = nerf_runs
    assert json.loads((two / "config.json").read_text())["config"]["jitter_shards"] == 2  # set from the world size
    assert load_checkpoint(two / "checkpoint.pt")["step"] == 4
    diff = max_weight_diff(one, two)
    print(f"nerf 1 vs 2 processes: max abs weight difference {diff:.3g}")
    assert 0 < diff < 1e-5 or diff == 0.0


@pytest.fixture(scope="module")
def dfnet_runs(scene, nerf_runs, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ddpdfnet")
    # Adam turns the noise-level gradients of parameters whose true gradient is zero (the conv biases before
    # BatchNorm) into +-lr steps, so the weights are compared under SGD, whose update is linear in the gradient.
    spec = {"stage": "dfnet", "scene": str(scene), "nerf": str(nerf_runs[0]), "sgd": True,
            "config": {"checkpoint_every_s": 1e9, "lr": 0.05, "batch_size": 4, "val_fraction": 0.25, "epochs": 3}}
    # (batch 4: at batch 2 the roll is a swap and two mining scores tie exactly, so float noise picks the triplet)
    one, two = tmp / "dfnet-one", tmp / "dfnet-two"
    run_stages(({**spec, "out": str(one)}, 1), ({**spec, "out": str(two)}, 2), tmp=tmp)
    return one, two


def test_dfnet_two_processes_match_one(dfnet_runs):
    one, two = dfnet_runs
    h1, h2 = (json.loads((r / "history.json").read_text()) for r in (one, two))
    assert len(h1) == len(h2) == 3 and "train_feature" in h1[0] and "val_loss" in h1[0]
    for a, b in zip(h1, h2, strict=True):  # rank-mean losses equal the single-process batch losses
        assert a["train_total"] == pytest.approx(b["train_total"], rel=1e-5)
        assert a["val_loss"] == pytest.approx(b["val_loss"], rel=1e-5)
    assert load_checkpoint(two / "checkpoint.pt")["loop"]["steps"] == 3
    for name in ("model.pt", "checkpoint.pt"):  # checkpoint.pt holds the BatchNorm running statistics too
        diff = max_weight_diff(one, two, name)
        print(f"dfnet 1 vs 2 processes ({name}): max abs weight difference {diff:.3g}")
        assert diff < 1e-5


def test_finetune_two_processes_match_one(scene, nerf_runs, dfnet_runs, tmp_path):
    # 4 unlabeled frames: 1 held out, 3 trained at batch 2, so each epoch ends with a 1-image batch that one
    # rank computes alone (uneven parts: per-rank loss sums over the global count, summed over ranks)
    spec = {"stage": "finetune", "scene": f"{scene}:unlabeled", "nerf": str(nerf_runs[0]), "dfnet": str(dfnet_runs[0]),
            "sgd": True, "config": {"batch_size": 2, "epochs": 2, "lr": 1e-2, "checkpoint_seconds": 1e9}}
    one, two = tmp_path / "dm-one", tmp_path / "dm-two"
    run_stages(({**spec, "out": str(one)}, 1), ({**spec, "out": str(two)}, 2), tmp=tmp_path)
    m1, m2 = (json.loads((r / "metrics.json").read_text()) for r in (one, two))
    assert m1["steps"] == m2["steps"] == 4
    for a, b in zip(m1["history"], m2["history"], strict=True):
        assert a["step"] == b["step"] and a["holdout_loss"] == pytest.approx(b["holdout_loss"], rel=1e-5)
    diff = max_weight_diff(one, two, "checkpoint.pt")
    moved = max_weight_diff(dfnet_runs[0] / "model.pt", one / "checkpoint.pt", name="")
    print(f"finetune 1 vs 2 processes: max abs weight difference {diff:.3g} (training moved them {moved:.3g})")
    assert diff < 1e-3 * moved
