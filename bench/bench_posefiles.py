"""Pose-file benchmark: write / read / evaluate throughput per format, and the SO(3)-projection effect.

Run: ``.venv/bin/python -m bench.bench_posefiles [--n 20000]``. Writes the ``posefiles`` section of
docs/benchmarks.md and docs/bench-posefiles.json.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench._report import machine, write_section
from dfnet.evaluation.compare import evaluate_pose_files
from dfnet.evaluation.posefiles import FORMATS, write_poses
from dfnet.geometry import matrix_from_quaternion, so3_exp


def poses(n: int, rng: np.random.Generator) -> np.ndarray:
    r = matrix_from_quaternion(torch.from_numpy(rng.normal(size=(n, 4)))).numpy()
    return np.concatenate([r, rng.uniform(-5, 5, size=(n, 3, 1))], axis=2)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    n = ap.parse_args().n
    rng = np.random.default_rng(0)
    gt = poses(n, rng)
    pred = gt.copy()
    # a small true rotation error, then APR-like non-orthonormality: a scale of 1 +- 3e-4 (det 1 +- 1e-3) and
    # entry noise 2e-4 (DFNet's released matrices deviate by up to ~7e-4, det 1 +- 5e-4)
    small = so3_exp(torch.from_numpy(rng.normal(scale=np.deg2rad(0.5), size=(n, 3)))).numpy()
    pred[:, :, :3] = gt[:, :, :3] @ small * (1 + rng.normal(scale=3e-4, size=(n, 1, 1)))
    pred[:, :, :3] += rng.normal(scale=2e-4, size=(n, 3, 3))
    pred[:, :, 3] += rng.normal(scale=0.05, size=(n, 3))
    names = [f"seq-{i // 1000:02d}/frame-{i % 1000:06d}.color.png" for i in range(n)]
    results: dict = {"n": n, "machine": machine(), "formats": {}}
    with tempfile.TemporaryDirectory() as tmp:
        g = write_poses(Path(tmp) / "gt.txt", gt, "12col", names)
        for fmt in FORMATS:
            t0 = time.perf_counter()
            p = write_poses(Path(tmp) / f"pred.{fmt}", pred[::-1], fmt, names[::-1])  # shuffled: matched by name
            t1 = time.perf_counter()
            s = evaluate_pose_files(p, g, fmt, "12col")
            t2 = time.perf_counter()
            results["formats"][fmt] = {
                "write_s": t1 - t0,
                "read_match_eval_s": t2 - t1,
                "median_r_deg": s["median_r_deg"],
                "bytes": p.stat().st_size,
            }
    # what skipping the SO(3) projection would do: trace angle on the raw (non-orthonormal) matrices
    rel = np.einsum("nji,njk->nik", pred[:, :, :3], gt[:, :, :3])
    raw = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    results["median_r_deg_projected"] = results["formats"]["12col"]["median_r_deg"]
    results["median_r_deg_unprojected"] = float(np.median(raw))
    lines = [
        f"Pose files, {n} frames matched by name after reversing the order ({results['machine']}; "
        "shared 2-core machine, other jobs running).",
        "",
        "| format | write (s) | read + match + evaluate (s) | file size (MB) | median rotation error (°) |",
        "|---|---|---|---|---|",
    ]
    for fmt, r in results["formats"].items():
        lines.append(
            f"| {fmt} | {r['write_s']:.2f} | {r['read_match_eval_s']:.2f} | {r['bytes'] / 1e6:.1f} | "
            f"{r['median_r_deg']:.4f} |"
        )
    lines += [
        "",
        "Predictions: 0.5° rotation noise per axis, then APR-like non-orthonormal matrices (scale "
        "1 ± 3e-4, entry noise 2e-4). Median rotation error "
        f"{results['median_r_deg_projected']:.4f}° with the SO(3) projection (what `eval-poses` does), "
        f"{results['median_r_deg_unprojected']:.4f}° with acos((trace - 1) / 2) on the raw matrices.",
        "",
        "Command: `.venv/bin/python -m bench.bench_posefiles --n 20000`",
    ]
    write_section("posefiles", "\n".join(lines), results)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
