"""Data-layer benchmark: `dfnet data info` on every shared dataset, Cambridge pose lists, the DFNet APR frame
on redkitchen against the official chain computed independently here, and decode speed of `load_frames`.

Run: `.venv/bin/python -m bench.data_layer` (reads ../shared/data; writes the 'data' section of docs/benchmarks.md).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from bench._report import ROOT, machine, write_section
from dfnet.data.frames import load_frames
from dfnet.data.inspect import scene_info
from dfnet.data.loading import load_scene

DATA = ROOT.parent / "shared" / "data"
SETUP = DATA / "dfnet-scene-setup"


def official_apr(kitchen: Path, names: tuple[str, ...]) -> np.ndarray:
    avg = np.eye(4)
    avg[:3] = np.loadtxt(SETUP / "7Scenes/redkitchen/pose_avg_stats.txt")
    m = np.diag([1.0, -1.0, -1.0, 1.0])
    return np.asarray(
        [(m @ np.linalg.inv(avg) @ np.loadtxt(kitchen / n.replace(".color.png", ".pose.txt")) @ m)[:3] for n in names]
    )


def main() -> None:
    results: dict = {"machine": machine(), "info": {}}
    rows = []
    for name, kw in [
        ("7scenes-stairs-sample", {}),
        ("7scenes-redkitchen-seq01-150-199", {}),
        ("instant-ngp-fox", {"skip_missing": True}),
        ("cambridge-pose-lists/ShopFacade", {}),
        ("cambridge-pose-lists/KingsCollege", {}),
    ]:
        t0 = time.perf_counter()
        scene = load_scene(DATA / name, **kw)
        info = scene_info(scene)
        info["load_s"] = time.perf_counter() - t0
        results["info"][name] = {
            k: info[k]
            for k in ("format", "splits", "image_size", "test_to_train_median_m", "problems", "load_s")
            if k in info
        }
        ttm = info.get("test_to_train_median_m")
        rows.append(
            f"| {name} | {info['format']} | {json.dumps(info['splits'])} | {info['image_size']} | "
            f"{'' if ttm is None else f'{ttm:.3f}'} | {info['load_s']:.3f} |"
        )
    kitchen = DATA / "7scenes-redkitchen-seq01-150-199"
    s = load_scene(kitchen, dfnet_setup=SETUP / "7Scenes/redkitchen")
    diff = float(np.abs(s.poses("all", "apr") - official_apr(kitchen, s.names)).max())
    raw = float(
        max(
            np.abs(s.world_from_cam_raw[i] - np.loadtxt(kitchen / n.replace(".color.png", ".pose.txt"))[:3]).max()
            for i, n in enumerate(s.names)
        )
    )
    results.update(redkitchen_apr_max_abs_diff=diff, redkitchen_raw_max_abs_diff=raw)
    t0 = time.perf_counter()
    f = load_frames(s, "all", (240, 320))
    dt = time.perf_counter() - t0
    results["load_frames_redkitchen_50_at_240x320_s"] = dt
    md = "\n".join(
        [
            "## Data layer (`python -m bench.data_layer`)",
            f"Machine: {machine()} (timings taken with other jobs running are pessimistic).",
            "",
            "| dataset | format | frames per split | image size (H, W) | test->train median (m) | load (s) |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            "- redkitchen frames 150-199, APR frame with the official `pose_avg_stats.txt`: "
            f"max |ours - official chain| = {diff:.3g} (criterion 1e-6); raw frame vs the pose files: {raw:.3g}.",
            f"- `load_frames` of the 50 redkitchen 640x480 PNGs to {f.hw[0]}x{f.hw[1]} "
            f"(decode + area resize + histograms): {dt:.2f} s ({1000 * dt / len(f):.1f} ms per frame).",
        ]
    )
    write_section("data", md, results)
    print(md)


if __name__ == "__main__":
    main()
