"""2-process (torchrun, gloo, CPU) stage training equals 1-process training at the same global batch."""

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


def run_stage(spec: dict, tmp: Path, nproc: int = 1) -> None:
    path = tmp / f"spec-{Path(spec['out']).name}.json"
    path.write_text(json.dumps(spec))
    if nproc == 1:
        cmd = [sys.executable, str(RUNNER), str(path)]
    else:
        cmd = [str(TORCHRUN), "--standalone", f"--nproc_per_node={nproc}", str(RUNNER), str(path)]
    res = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]


def max_weight_diff(a: Path, b: Path) -> float:
    wa, wb = load_checkpoint(a / "model.pt")["model"], load_checkpoint(b / "model.pt")["model"]
    assert wa.keys() == wb.keys()
    return max(float((wa[k].double() - wb[k].double()).abs().max()) for k in wa if wa[k].is_floating_point())


def test_nerf_two_processes_match_one(scene, tmp_path):
    cfg = {"steps": 4, "jitter_shards": 2, "checkpoint_seconds": 1e9}
    one, two = tmp_path / "one", tmp_path / "two"
    run_stage({"stage": "nerf", "scene": str(scene), "out": str(one), "config": cfg}, tmp_path)
    run_stage({"stage": "nerf", "scene": str(scene), "out": str(two), "config": {**cfg, "jitter_shards": 1}},
              tmp_path, nproc=2)
    assert json.loads((two / "config.json").read_text())["config"]["jitter_shards"] == 2  # set from the world size
    assert load_checkpoint(two / "checkpoint.pt")["step"] == 4
    diff = max_weight_diff(one, two)
    print(f"nerf 1 vs 2 processes: max abs weight difference {diff:.3g}")
    assert diff < 1e-5
