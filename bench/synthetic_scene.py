"""Generation speed and properties of the embedded synthetic scene (``dfnet make-scene``).

Run: ``.venv/bin/python -m bench.synthetic_scene [--work /tmp/bench-synthetic] [--big-frames 4]``.
Times the default scene (1000/100/100 frames at 120x160) end to end (wall and process CPU time, with the
load average at the start: the machine is shared), a few frames at 480x640, and reports the test-to-train
camera distance, viewing-direction coverage, exposure ranges and transient fractions read back from
the written files. Writes the ``synthetic`` section of docs/benchmarks.md and docs/bench-synthetic.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from bench._report import machine, write_section
from dfnet.data.synthetic import make_scene


def _timed(out: Path, **kw) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    make_scene(out, **kw)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "load_avg_1min": load}


def _poses(root: Path, seq: str) -> np.ndarray:
    return np.stack([np.loadtxt(p) for p in sorted((root / seq).glob("frame-*.pose.txt"))])


def _coverage(query: np.ndarray, train: np.ndarray) -> dict:
    d = np.linalg.norm(query[:, None, :3, 3] - train[None, :, :3, 3], axis=-1)
    cos = np.einsum("qi,ri->qr", query[:, :3, 2], train[:, :3, 2])
    ang = np.where(d < 0.5, np.degrees(np.arccos(np.clip(cos, -1, 1))), 180.0).min(1)
    return {
        "median_nearest_train_m": float(np.median(d.min(1))),
        "median_view_angle_deg": float(np.median(ang)),
        "p90_view_angle_deg": float(np.percentile(ang, 90)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench-synthetic"))
    ap.add_argument("--big-frames", type=int, default=4, help="frames per sequence at 480x640 (0 skips)")
    args = ap.parse_args()
    res = {"machine": machine(), "default": _timed(args.work / "default")}
    root = args.work / "default"
    meta = json.loads((root / "scene.json").read_text())
    train = _poses(root, "seq-01")
    res["test"] = _coverage(_poses(root, "seq-02"), train)
    res["unlabeled"] = _coverage(_poses(root, "seq-03"), train)
    res["sequences"] = {
        k: {
            "log2_gain_range": v["log2_gain_range"],
            "gamma_range": v["gamma_range"],
            "transient_fraction": v["transient_fraction"],
        }
        for k, v in meta["sequences"].items()
    }
    if args.big_frames:
        n = args.big_frames
        big = _timed(args.work / "big", height=480, width=640, n_train=n, n_test=n, n_unlabeled=n)
        big["frames"] = 3 * n
        res["big"] = big
    d, s = res["default"], res["sequences"]
    rows = [
        f"| {k} | {v['log2_gain_range'][0]:+.2f} .. {v['log2_gain_range'][1]:+.2f} | "
        f"{v['gamma_range'][0]:.2f} .. {v['gamma_range'][1]:.2f} | {v['transient_fraction']:.2f} |"
        for k, v in s.items()
    ]
    md = [
        "## Synthetic scene (`dfnet make-scene`)",
        "",
        f"Machine: {res['machine']}; torch CPU threads capped at 1 while rendering (the `make_scene` default).",
        "",
        f"- 1000/100/100 frames at 120x160: **{d['wall_s']:.1f} s wall**, {d['cpu_s']:.1f} s CPU "
        f"(1-min load average {d['load_avg_1min']:.1f} at the start on this shared 2-core machine).",
    ]
    if "big" in res:
        b = res["big"]
        md.append(
            f"- {b['frames']} frames at 480x640: {b['wall_s']:.1f} s wall, {b['cpu_s']:.1f} s CPU "
            f"({b['cpu_s'] / b['frames']:.2f} s CPU per frame including the shadow maps)."
        )
    t, u = res["test"], res["unlabeled"]
    md += [
        f"- test -> nearest train camera: median {t['median_nearest_train_m']:.3f} m; among train cameras "
        f"within 0.5 m the closest viewing direction is {t['median_view_angle_deg']:.1f}° (median), "
        f"{t['p90_view_angle_deg']:.1f}° (90th percentile). Unlabeled: {u['median_nearest_train_m']:.3f} m, "
        f"{u['median_view_angle_deg']:.1f}° / {u['p90_view_angle_deg']:.1f}°.",
        "",
        "| sequence | log2 gain | gamma | transient fraction |",
        "|---|---|---|---|",
        *rows,
        "",
        "Command: `.venv/bin/python -m bench.synthetic_scene`",
    ]
    write_section("synthetic", "\n".join(md), res)
    print("\n".join(md))


if __name__ == "__main__":
    main()
