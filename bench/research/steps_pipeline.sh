#!/usr/bin/env bash
# A small step-budgeted pipeline through the public CLI (scene, NeRF-H, baseline, DFNet, DFNet_dm, eval,
# refinement): run it on two source trees and compare the printed medians to check that a refactor keeps
# the numbers. Budgets are steps and epochs, so the same machine gives the same numbers.
# usage: bench/research/steps_pipeline.sh SRC_DIR OUT_DIR   (SRC_DIR: a checkout whose src/ is used)
set -euo pipefail
SRC=$1; D=$2
export PYTHONPATH=$SRC/src OMP_NUM_THREADS=1
PY=${PY:-$(cd "$(dirname "$0")/../.." && pwd)/.venv/bin/python}
dfn() { $PY -m dfnet "$@"; }
mkdir -p $D
$PY -c "import dfnet; print(dfnet.__file__)"
dfn make-scene $D/scene --height 48 --width 64 --n-train 40 --n-test 16 --n-unlabeled 16 --threads 1
dfn nerf train $D/scene --out $D/nerf --preset synthetic --steps 200 --seed 0 --device cpu
dfn train $D/scene --out $D/base --preset synthetic --triplet none --no-rvs --no-render-pairs --epochs 4 --device cpu --no-progress
dfn train $D/scene --nerf $D/nerf --out $D/dfnet --preset synthetic --epochs 4 --device cpu --no-progress
dfn finetune $D/dfnet --nerf $D/nerf --unlabeled $D/scene --out $D/dm --preset quick --epochs 1 --device cpu --no-progress
for r in base dfnet dm; do dfn eval $D/$r --json --device cpu > $D/eval-$r.json; done
dfn eval $D/dm --refine 2 --json --device cpu > $D/eval-dm-refine.json
$PY - "$D" <<'PY'
import json, sys, pathlib
d = pathlib.Path(sys.argv[1])
for f in sorted(d.glob("eval-*.json")):
    m = json.loads(f.read_text()); print(f.name, m.get("median_t_m"), m.get("median_r_deg"))
PY
