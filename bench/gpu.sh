#!/usr/bin/env bash
# A few minutes at the paper preset on a CUDA machine: NeRF-H fps at 80x60, DFNet training steps/s at
# 240x320, localisation ms per image. Records the numbers, with the card's name, in docs/benchmarks.md.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
[ -x "$PY" ] || PY=python3
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || echo "no NVIDIA GPU found; timing the CPU"
PYTHONPATH=src${PYTHONPATH:+:$PYTHONPATH} "$PY" -m bench.gpu "$@"
