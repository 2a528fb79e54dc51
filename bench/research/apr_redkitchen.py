"""DFNet on real frames: 7-Scenes redkitchen seq-01 frames 150-199 (``../shared/data``), CPU preset.

Run: ``.venv/bin/python -m bench.research.apr_redkitchen [--minutes 2] [--nerf-steps 1500] [--threads 1]``.

The sample has no split files, so the split is made here: **even frame numbers train, odd test**
(25/25), by building a view of the dataset in ``--work`` (symlinks: ``seq-01`` = even frames,
``seq-02`` = odd frames, ``TrainSplit.txt``/``TestSplit.txt``); nothing is copied into the repository.
NeRF-H is trained on the train frames only; then the PoseNet-style baseline and DFNet (mining + RVS)
get the same budget. Writes the ``apr-redkitchen`` section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from bench._report import ROOT, machine, write_section
from bench.ablation import log, run_variant

SAMPLE = ROOT.parent / "shared" / "data" / "7scenes-redkitchen-seq01-150-199"


def split_view(src: Path, dst: Path) -> Path:
    """Symlinked 7-Scenes view of the sample: even frames -> seq-01 (train), odd -> seq-02 (test)."""
    if (dst / "TrainSplit.txt").is_file():
        return dst
    for seq in ("seq-01", "seq-02"):
        (dst / seq).mkdir(parents=True, exist_ok=True)
    for pose in sorted((src / "seq-01").glob("frame-*.pose.txt")):
        num = int(pose.name[6:12])
        seq = dst / ("seq-01" if num % 2 == 0 else "seq-02")
        for f in (pose, pose.with_name(pose.name.replace(".pose.txt", ".color.png"))):
            link = seq / f.name
            if not link.exists():
                link.symlink_to(f.resolve())
    (dst / "camera-intrinsics.txt").unlink(missing_ok=True)
    (dst / "camera-intrinsics.txt").symlink_to((src / "camera-intrinsics.txt").resolve())
    (dst / "TrainSplit.txt").write_text("sequence1\n")
    (dst / "TestSplit.txt").write_text("sequence2\n")
    return dst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=2.0, help="DFNet / baseline budget each")
    ap.add_argument("--nerf-steps", type=int, default=1500, help="NeRF-H optimiser steps (grid field, CPU preset)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "bench-apr-redkitchen")
    ap.add_argument("--load-note", default="machine shared with other jobs (timings pessimistic)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if not SAMPLE.is_dir():
        raise SystemExit(f"{SAMPLE} not found: this benchmark needs the shared redkitchen sample")
    torch.set_num_threads(args.threads)
    data = split_view(SAMPLE, args.work / "data")
    nerf = args.work / "nerf"
    if not (nerf / "model.pt").is_file():
        from dfnet.config import preset
        from dfnet.training.nerf import train_nerf
        from dfnet.training.nerf_config import PRESETS as NERF_PRESETS

        log(f"training NeRF-H on the 25 even frames for {args.nerf_steps} steps")
        train_nerf(
            data,
            nerf,
            preset(NERF_PRESETS, "synthetic", steps=args.nerf_steps),
            resume=(nerf / "checkpoint.pt").is_file(),
        )
    work = args.work / f"{args.minutes:g}min"
    common = dict(budget_clock="process", val_fraction=0.1, rvs_every=20)
    rows = [
        run_variant(name, {**over, **common}, data, nerf, work, args.minutes)
        for name, over in [
            ("baseline", dict(triplet="none", rvs=False, render_pairs=False)),
            ("dfnet (mining+rvs)", dict(triplet="mining", rvs=True)),
        ]
    ]
    lines = [
        "## DFNet on real frames: 7-Scenes redkitchen seq-01 150-199",
        "",
        f"Command: `.venv/bin/python -m bench.research.apr_redkitchen --minutes {args.minutes} --nerf-steps "
        f"{args.nerf_steps} --threads {args.threads}`. Machine: {machine()}; {args.load_note}. Split: even "
        "frame numbers train (25, of which 2 held out for selection), odd frames test (25). CPU preset "
        "`synthetic` (VGG16 at 1/4 width, 60x80 input, renders 30x40, random init); budget in process CPU "
        "time, NeRF-H rendering included. NeRF-H: grid field trained on the 25 train frames only.",
        "",
        "| variant | median t (m) | median r (deg) | mean t (m) | mean r (deg) | epochs | steps |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['median_t_m']:.3f} | {r['median_r_deg']:.2f} | {r['mean_t_m']:.3f} | "
            f"{r['mean_r_deg']:.2f} | {r['epochs']} | {r['steps']} |"
        )
    md = "\n".join(lines)
    print(md)
    if not args.no_write:
        write_section("apr-redkitchen", md, {"minutes": args.minutes, "rows": rows, "split": "even/odd frames"})
    print(json.dumps(rows, indent=1, default=str)[:2000])


if __name__ == "__main__":
    main()
