"""2-process (torchrun, gloo, CPU) stage training equals 1-process training at the same global batch.

One ``_stage_runner.py`` process and one ``torchrun --nproc_per_node=2`` run the chain NeRF-H -> DFNet at the
same time (one thread each, deterministic algorithms), then both fine-tune the 1-process DFNet run (DFNet_dm);
each test compares one stage.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dfnet.checkpoint import load_checkpoint
from dfnet.data.synthetic import make_scene

HERE = Path(__file__).parent
RUNNER = HERE / "_stage_runner.py"
TORCHRUN = Path(sys.executable).parent / "torchrun"


def _env():
    src = str(HERE.parents[1] / "src")
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([src, str(HERE)])}


def run_stages(*runs: tuple[list[dict], int], tmp: Path) -> None:
    """Run each (chain of specs, number of processes) at the same time and wait for all."""
    procs = []
    for i, (specs, nproc) in enumerate(runs):
        path = tmp / f"chain-{i}.json"
        path.write_text(json.dumps(specs))
        cmd = (
            [sys.executable, str(RUNNER), str(path)]
            if nproc == 1
            else [str(TORCHRUN), "--standalone", f"--nproc_per_node={nproc}", str(RUNNER), str(path)]
        )
        procs.append(subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-3000:]


def max_weight_diff(a: Path, b: Path, name: str = "model.pt") -> float:
    """Largest absolute difference between the float tensors of two checkpoints' ``model`` state dicts."""
    wa, wb = load_checkpoint(a / name if name else a)["model"], load_checkpoint(b / name if name else b)["model"]
    assert wa.keys() == wb.keys()
    return max(float((wa[k].double() - wb[k].double()).abs().max()) for k in wa if wa[k].is_floating_point())


def _chain(scene: Path, root: Path, two: bool) -> list[dict]:
    nerf, dfnet = root / "nerf", root / "dfnet"
    return [
        # NeRF-H: 4 steps; the 2-process run sets jitter_shards from its world size (1 -> 2)
        {
            "stage": "nerf",
            "scene": str(scene),
            "out": str(nerf),
            "config": {"steps": 4, "jitter_shards": 1 if two else 2, "checkpoint_seconds": 1e9},
        },
        # DFNet: Adam turns the noise-level gradients of parameters whose true gradient is zero (the conv biases
        # before BatchNorm, the BatchNorm biases under the triplet distance) into +-lr steps, so the weights are
        # compared under SGD, whose update is linear in the gradient (at lr 0.01: at 0.05 three steps grew the float
        # noise between the runs to 5e-4 in the final weights). Batch 4: at batch 2 the roll is a swap and
        # two mining scores tie exactly, so float noise would pick the triplet.
        {
            "stage": "dfnet",
            "scene": str(scene),
            "nerf": str(nerf),
            "out": str(dfnet),
            "sgd": True,
            "config": {"checkpoint_every_s": 1e9, "lr": 0.01, "batch_size": 4, "val_fraction": 0.25, "epochs": 3},
        },
    ]


def _finetune(scene: Path, source: Path, root: Path) -> list[dict]:
    """DFNet_dm of the DFNet and NeRF-H runs in ``source``: 4 unlabeled frames, 1 held out, 3 trained at batch
    2, so each epoch ends with a 1-image batch that one rank computes alone (per-rank loss sums over the global
    count, summed over ranks). Both process counts fine-tune the same runs, so only the fine-tuning differs.
    ``dm-labelled`` adds the pose loss of labelled training frames (``label_weight``), drawn per image, which
    each rank must pair with its own part of the batch."""
    config = {"batch_size": 2, "epochs": 2, "lr": 1e-2, "checkpoint_seconds": 1e9}
    return [
        {
            "stage": "finetune",
            "scene": f"{scene}:unlabeled",
            "nerf": str(source / "nerf"),
            "dfnet": str(source / "dfnet"),
            "out": str(root / name),
            "sgd": True,
            "config": {**config, **extra},
        }
        for name, extra in (("dm", {}), ("dm-labelled", {"label_weight": 1.0}))
    ]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ddp")
    scene = make_scene(tmp / "room", height=24, width=32, n_train=8, n_test=4, n_unlabeled=4, device="cpu")
    one, two = tmp / "one", tmp / "two"
    run_stages((_chain(scene, one, False), 1), (_chain(scene, two, True), 2), tmp=tmp)
    run_stages((_finetune(scene, one, one), 1), (_finetune(scene, one, two), 2), tmp=tmp)
    return one, two


def test_nerf_two_processes_match_one(runs):
    one, two = (r / "nerf" for r in runs)
    assert json.loads((two / "config.json").read_text())["config"]["jitter_shards"] == 2  # set from the world size
    assert load_checkpoint(two / "checkpoint.pt")["step"] == 4
    diff = max_weight_diff(one, two)
    print(f"nerf 1 vs 2 processes: max abs weight difference {diff:.3g}")
    assert diff < 1e-5


def test_dfnet_two_processes_match_one(runs):
    one, two = (r / "dfnet" for r in runs)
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


@pytest.mark.parametrize("name", ["dm", "dm-labelled"])
def test_finetune_two_processes_match_one(runs, name):
    """Both process counts fine-tune the 1-process DFNet run; the fine-tuning *updates* (weights after minus
    before) are compared against how far fine-tuning moved the weights."""
    one, two = (r / name for r in runs)
    m1, m2 = (json.loads((r / "metrics.json").read_text()) for r in (one, two))
    assert m1["steps"] == m2["steps"] == 4
    for a, b in zip(m1["history"], m2["history"], strict=True):
        assert a["step"] == b["step"] and a["holdout_loss"] == pytest.approx(b["holdout_loss"], rel=1e-4)
    before = [load_checkpoint(runs[0] / "dfnet" / "model.pt")["model"]] * 2
    after = [load_checkpoint(r / name / "checkpoint.pt")["model"] for r in runs]
    keys = [k for k in after[0] if after[0][k].is_floating_point()]
    update = [{k: (a[k] - b[k]).double() for k in keys} for a, b in zip(after, before, strict=True)]
    moved = max(float(update[0][k].abs().max()) for k in keys)
    diff = max(float((update[0][k] - update[1][k]).abs().max()) for k in keys)
    print(f"finetune 1 vs 2 processes: max abs update difference {diff:.3g} (fine-tuning moved weights {moved:.3g})")
    # float noise between the runs is 0.1% of the update here; a 2-process bug (say a gradient not averaged) is ~50%
    assert moved > 1e-5 and diff < 1e-2 * moved
