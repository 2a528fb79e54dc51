"""Where test-time refinement stops on real frames: 50 steps at a chosen size, NeRF-H, start and rate schedule.

Run: ``.venv/bin/python -m bench.research.refine_floor RUN --out FILE.json [--split test] [--frames 20]
[--size 60x80 ...] [--nerf NERF_RUN] [--start truth pred] [--matching feature photometric]
[--schedule constant cosine] [--levels 0 0,1 0,1,2] [--photometric-weight 0 10 30]``.

``RUN`` is a DFNet or DFNet_dm run folder (of ``bench.redkitchen``'s work folder). Every combination of the
listed sizes, starts, matchings and schedules refines the same ``--frames`` frames, evenly spread over
``--split``, for 50 steps with the pivot update at 0.01 rad / 0.03 m (``bench.dm.REFINE_BY_MATCHING``), the renders
at the compared size (render scale 1). A size other than the run's input size loads the query images at
that size, so the comparison is finer than DFNet's input; the starting predictions are always made at the
input size. ``--start truth`` starts at the true poses: where the loss's minimum lies. ``--nerf`` swaps in
another NeRF-H run. ``--levels`` lists the feature levels compared by feature matching, each a variant
(default: the run's own); ``--photometric-weight`` lists the multiples of the RGB error that feature matching
adds (``MatchingConfig.photometric_weight``), each a variant (default: the run's own). Each row (median
errors before and after, the loss, CPU seconds per image) is appended to the ``rows`` of ``--out`` as soon as it
is done; the findings of section ``redkitchen-half-steps`` in docs/benchmarks.md quote them.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import time
from pathlib import Path

import torch

from bench.dm import REFINE_BY_MATCHING
from dfnet.atomic import atomic_write_json
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.data.splits import evenly_spread
from dfnet.geometry import error_medians, pose_errors
from dfnet.localization.localize import RunLocalizer
from dfnet.localization.refine import refine_config_for_run

STEPS = 50


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--size", nargs="+", default=None, help="HxW compared sizes (default: the run's input size)")
    ap.add_argument("--nerf", type=Path, default=None, help="another NeRF-H run to render with")
    ap.add_argument("--start", nargs="+", choices=("truth", "pred"), default=["truth", "pred"])
    ap.add_argument("--matching", nargs="+", choices=("feature", "photometric"), default=["feature", "photometric"])
    ap.add_argument("--schedule", nargs="+", choices=("constant", "cosine"), default=["constant"])
    ap.add_argument("--levels", nargs="+", default=None, help="feature levels, comma-separated, e.g. 0 0,1 0,1,2")
    ap.add_argument("--photometric-weight", type=float, nargs="+", default=[None], help="feature matching's RGB term")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    loc = RunLocalizer(a.run, nerf_run=a.nerf)
    scene = load_scene(loc.info.data, normalization=loc.normalization)
    at_input = load_frames(scene, a.split, loc.hw)
    idx = evenly_spread(len(at_input), a.frames)
    gt = at_input.world_from_cam_apr[idx]
    starts = {"truth": gt, "pred": loc.predict_apr(at_input.images[idx])}
    level_sets = [tuple(map(int, lv.split(","))) for lv in a.levels] if a.levels else [None]
    variants = [
        (m, lv, w)
        for m in a.matching
        for lv in (level_sets if m == "feature" else [None])
        for w in (a.photometric_weight if m == "feature" else [None])
    ]
    sizes = [tuple(map(int, s.split("x"))) for s in a.size] if a.size else [tuple(loc.hw)]
    doc = json.loads(a.out.read_text()) if a.out.is_file() else {"rows": []}
    for hw in sizes:
        frames = at_input if hw == tuple(loc.hw) else load_frames(scene, a.split, hw)
        images, k, hist = frames.images[idx], frames.intrinsics[idx], frames.histograms[idx]
        for start, (matching, levels, weight), schedule in itertools.product(a.start, variants, a.schedule):
            own = refine_config_for_run(loc.info, matching, 1.0).matching
            if levels is not None:
                own = dataclasses.replace(own, levels=levels)
            if weight is not None:
                own = dataclasses.replace(own, photometric_weight=weight)
            loc.refine_config = dataclasses.replace(REFINE_BY_MATCHING[matching], matching=own, lr_schedule=schedule)
            t0 = time.process_time()
            res = loc.refine(images, starts[start], k, hist, STEPS)
            row = {
                "run": str(a.run),
                "nerf": str(loc.nerf_run),
                "split": a.split,
                "frames": len(idx),
                "size_hw": list(hw),
                "start": start,
                "matching": matching,
                "schedule": schedule,
                "levels": list(own.levels),
                "photometric_weight": own.photometric_weight,
                "steps": STEPS,
                "before": error_medians(*pose_errors(starts[start], gt)),
                "after": error_medians(*pose_errors(res.world_from_cam_apr, gt)),
                "loss": [float(res.initial_loss.mean()), float(res.loss.mean())],
                "cpu_s_per_image": round((time.process_time() - t0) / len(idx), 1),
            }
            print(row, flush=True)
            doc["rows"].append(row)
            atomic_write_json(a.out, doc)


if __name__ == "__main__":
    main()
