"""The synthetic room and a real scene side by side: camera coverage, image statistics, the oracle.

    python -m bench.scene_stats [--synthetic DIR] [--also LABEL DIR] [--real ../shared/data/7scenes-redkitchen-1000]
                                [--hw 120 160] [--work /tmp/bench-scene-stats]

Without ``--synthetic`` the room is made afresh with the demo's sizes (``DEMO_PRESETS['full']``) in ``--work``
(a room left there by an earlier version of the generator is replaced, never measured);
``--also LABEL DIR`` adds a column for another scene (such as a room an earlier version made).
For each scene, measured on its own splits (test and unlabeled against train), in metres and degrees:

- camera coverage: each query camera's distance to the nearest training camera centre, and the angle
  between their orientations; the training cameras' own spacing (each to its nearest other one) and extent;
  and how near the paper protocol's unlabeled frames (every 5th test frame) lie to the other test frames;
- the nearest-training-camera oracle (:func:`dfnet.evaluation.oracle.nearest_camera`): the pose of that
  nearest camera taken as the prediction, the bound any retrieval of a training image can reach;
- image statistics of every frame at one resolution (``--hw``, area-resized as the pipeline reads them),
  on the luma Y = 0.299 R + 0.587 G + 0.114 B in [0, 1]: mean luma (exposure), its 1st-99th percentile
  range within the image, the share of clipped pixels (Y < 0.02 or Y > 0.98), gradient energy (mean
  squared forward difference, both axes) and texture (the share of pixels whose gradient magnitude is
  over 0.05).

Quartiles (25th, 50th, 75th percentile) over frames. The trained models' errors at equal budget come from
other sections: ``demo`` for the room, the real-scene benchmark for redkitchen; this section shows them
when their results files (docs/bench-SECTION.json) exist. Writes section ``scene-stats``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np

from bench._report import ROOT, add_section_args, command_line, heading, load_results, write_section
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.evaluation.metrics import summarize_errors
from dfnet.evaluation.oracle import nearest_camera
from dfnet.training.unlabeled import default_skip, subsample_per_sequence

REAL = ROOT.parent / "shared" / "data" / "7scenes-redkitchen-1000"
GRAD_TEXTURE = 0.05
"""Gradient magnitude (luma per pixel) above which a pixel counts as textured."""
MODEL_SECTIONS = {
    "synthetic room": ("demo",),
    "redkitchen": ("redkitchen-cosine", "redkitchen-camera", "redkitchen-30min", "redkitchen", "real-scenes"),
}
"""Per scene, the sections whose results files may hold the baseline's and DFNet's errors (first found: the
current recipe, then the earlier 30-CPU-minute ones, whose budget lets DFNet converge, before the 4-minute one)."""


def quartiles(x) -> list[float]:
    return [float(v) for v in np.percentile(np.asarray(x, dtype=np.float64), [25, 50, 75])]


def coverage(scene, split: str) -> dict:
    """Query cameras of ``split`` against the training cameras: the oracle's per-frame errors, summarised."""
    train = scene.world_from_cam_raw[scene.split("train")]
    query = scene.world_from_cam_raw[scene.split(split)]
    o = nearest_camera(query, train)
    out = {
        "n": int(len(query)),
        "nearest_m": quartiles(o.t_err_m),
        "angle_deg": quartiles(o.r_err_deg),
        "oracle": summarize_errors(o.t_err_m, o.r_err_deg, outdoor=scene.outdoor),
    }
    if split == "test":  # how near the paper protocol's unlabeled frames lie to the other test frames
        idx = np.asarray(scene.split(split))
        picked = subsample_per_sequence(scene, idx, default_skip(scene.outdoor))
        c = scene.world_from_cam_raw[:, :3, 3]
        gap = np.linalg.norm(c[np.setdiff1d(idx, picked)][:, None] - c[picked][None], axis=-1).min(1)
        out["to_paper_unlabeled_m"] = quartiles(gap)
    return out


def train_layout(scene) -> dict:
    """Spacing (each training camera to its nearest other one), extent and spread of viewing directions of the
    training cameras (the mean of their unit optical axes has length 1 when all look one way, 0 when spread)."""
    m = scene.world_from_cam_raw[scene.split("train")]
    c = m[:, :3, 3]
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return {
        "n": int(len(c)),
        "spacing_m": quartiles(d.min(1)),
        "extent_m": (c.max(0) - c.min(0)).tolist(),
        "view_axis_resultant": float(np.linalg.norm(m[:, :3, 2].mean(0))),
    }


def image_stats(scene, split: str, hw: tuple[int, int]) -> dict:
    """Per-frame luma statistics of ``split`` at ``hw``, as quartiles over frames."""
    img = load_frames(scene, split, hw).images.numpy().astype(np.float64)
    if img.max() > 1.5:  # uint8 storage
        img = img / 255.0
    y = 0.299 * img[:, 0] + 0.587 * img[:, 1] + 0.114 * img[:, 2]
    gx, gy = np.diff(y, axis=2)[:, :-1, :], np.diff(y, axis=1)[:, :, :-1]
    g2 = gx**2 + gy**2
    flat = y.reshape(len(y), -1)
    lo, hi = np.percentile(flat, 1, axis=1), np.percentile(flat, 99, axis=1)
    return {
        "n": int(len(y)),
        "mean_luma": quartiles(flat.mean(1)),
        "luma_range_p1_p99": quartiles(hi - lo),
        "clipped_fraction": quartiles(((flat < 0.02) | (flat > 0.98)).mean(1)),
        "gradient_energy": quartiles(g2.reshape(len(y), -1).mean(1)),
        "textured_fraction": quartiles((np.sqrt(g2) > GRAD_TEXTURE).reshape(len(y), -1).mean(1)),
    }


def scene_stats(root: Path, hw: tuple[int, int]) -> dict:
    scene = load_scene(root)
    queries = [s for s in ("test", "unlabeled") if s in scene.splits and len(scene.splits[s])]
    return {
        "root": str(root),
        "train": train_layout(scene),
        "coverage": {s: coverage(scene, s) for s in queries},
        "images": {s: image_stats(scene, s, hw) for s in ("train", *queries)},
    }


MODELS = ("baseline", "retrieval", "dfnet")
"""Rows taken from the model sections: a key of their results, or its per-seed variants ``KEY-sN``."""


def model_errors(label: str) -> dict | None:
    """Test medians [t, r, seeds] of the baseline, retrieval and DFNet from the first saved section for this
    scene (the mean over seeds where it has several), if any."""
    for name, res in load_results(list(MODEL_SECTIONS.get(label, ()))).items():
        results = res.get("poses") or res.get("results") or (res.get("runs") or [{}])[0].get("results") or {}
        out: dict = {}
        for key in MODELS:
            rows = [v for k, v in results.items() if (k == key or k.startswith(f"{key}-s")) and "median_t_m" in v]
            if rows:
                out[key] = [
                    float(np.mean([v["median_t_m"] for v in rows])),
                    float(np.mean([v["median_r_deg"] for v in rows])),
                    len(rows),
                ]
        if out:
            return {"section": name, **out}
    return None


def _q(q: list[float], fmt: str) -> str:
    return f"{q[1]:{fmt}} ({q[0]:{fmt}} .. {q[2]:{fmt}})"


def markdown(res: dict, command: str, title: str = "", note: str = "") -> str:
    names = list(res["scenes"])
    s = [res["scenes"][n] for n in names]
    hw = res["hw"]
    head = "| | " + " | ".join(names) + " |"
    rule = "|---|" + "---|" * len(names)
    rows = [
        ("training cameras", [str(x["train"]["n"]) for x in s]),
        ("training-camera spacing (m)", [_q(x["train"]["spacing_m"], ".3f") for x in s]),
        ("training-camera extent x / y / z (m)", [" / ".join(f"{v:.2f}" for v in x["train"]["extent_m"]) for x in s]),
        (
            "training view directions: length of the mean optical axis (1: one way, 0: every way)",
            [f"{x['train']['view_axis_resultant']:.2f}" for x in s],
        ),
    ]
    for split in ("test", "unlabeled"):
        if all(split in x["coverage"] for x in s):
            c = [x["coverage"][split] for x in s]
            rows += [
                (f"{split} cameras", [str(v["n"]) for v in c]),
                (f"{split} -> nearest training camera (m)", [_q(v["nearest_m"], ".3f") for v in c]),
                (f"{split}: angle to that camera (°)", [_q(v["angle_deg"], ".1f") for v in c]),
            ]
            if split == "test" and all("to_paper_unlabeled_m" in v for v in c):
                rows.append(
                    (
                        "other test cameras -> nearest paper-protocol unlabeled one (every 5th test frame) (m)",
                        [_q(v["to_paper_unlabeled_m"], ".3f") for v in c],
                    )
                )
    c = [x["coverage"]["test"]["oracle"] for x in s]
    rows += [
        ("oracle on test: median m / °", [f"{v['median_t_m']:.3f} / {v['median_r_deg']:.2f}" for v in c]),
        (
            "oracle on test: 5 cm / 5°, 10 cm / 10°",
            [f"{100 * v['acc']['5cm_5deg']:.1f}% / {100 * v['acc']['10cm_10deg']:.1f}%" for v in c],
        ),
    ]
    for n in names:
        if res["models"].get(n):
            break
    else:
        n = None
    if n is not None:
        for key, label in (("baseline", "PoseNet-style baseline"), ("retrieval", "retrieval"), ("dfnet", "DFNet")):
            cells = []
            for m in (res["models"].get(x) for x in names):
                seeds = f", mean of {m[key][2]} seeds" if m and key in m and m[key][2] > 1 else ""
                cells.append(
                    f"{m[key][0]:.3f} / {m[key][1]:.2f} (section `{m['section']}`{seeds})" if m and key in m else "-"
                )
            if any(c != "-" for c in cells):
                rows.append((f"{label} on test: median m / °", cells))
    for split in ("train", "test"):
        im = [x["images"][split] for x in s]
        rows += [
            (f"{split} images: mean luma", [_q(v["mean_luma"], ".3f") for v in im]),
            (f"{split} images: luma range, 1st-99th percentile", [_q(v["luma_range_p1_p99"], ".3f") for v in im]),
            (f"{split} images: clipped pixels", [_q(v["clipped_fraction"], ".3f") for v in im]),
            (
                f"{split} images: gradient energy (x1000)",
                [_q([1000 * g for g in v["gradient_energy"]], ".2f") for v in im],
            ),
            (
                f"{split} images: textured pixels (gradient > {GRAD_TEXTURE:g})",
                [_q(v["textured_fraction"], ".3f") for v in im],
            ),
        ]
    lines = [
        heading("Scene statistics: the synthetic room against 7-Scenes redkitchen", title),
        "",
        f"Command: `{command}`. Each scene against its own training split; median (25th .. 75th percentile) "
        f"over frames. Images at {hw[0]}x{hw[1]} (area-resized, as the pipeline reads them), luma in [0, 1]. "
        "The oracle takes the pose of the training camera nearest to the true position "
        "(`dfnet.evaluation.oracle`): the bound any retrieval of a training image can reach.",
        "",
        head,
        rule,
        *(f"| {k} | " + " | ".join(v) + " |" for k, v in rows),
        "",
    ]
    if not any(res["models"].values()):
        lines.append("No saved results of the trained models yet (sections `demo` and the real-scene benchmark).")
    if note:
        lines += ["", note]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--synthetic",
        type=Path,
        default=None,
        help="a `dfnet make-scene` folder (default: made here with the demo's sizes)",
    )
    ap.add_argument("--real", type=Path, default=REAL, help="a 7-Scenes-layout scene with train/test splits")
    ap.add_argument(
        "--also",
        nargs=2,
        action="append",
        default=[],
        metavar=("LABEL", "DIR"),
        help="another scene shown as a column after the room (e.g. a room made by an earlier version)",
    )
    ap.add_argument("--hw", type=int, nargs=2, default=(120, 160), help="image-statistics resolution (H W)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench-scene-stats"))
    ap.add_argument("--note", default=None, help="findings printed under the table (default: the last run's)")
    add_section_args(ap, "scene-stats")
    a = ap.parse_args(argv)
    synthetic = a.synthetic
    if synthetic is None:
        from dfnet.pipeline.demo import DEMO_PRESETS, demo_scene

        shutil.rmtree(a.work / "room", ignore_errors=True)
        synthetic = demo_scene(a.work / "room", DEMO_PRESETS["full"])
    hw = tuple(a.hw)
    scenes = {
        "synthetic room": scene_stats(synthetic, hw),
        **{label: scene_stats(Path(folder), hw) for label, folder in a.also},
        "redkitchen": scene_stats(a.real, hw),
    }
    note = a.note if a.note is not None else load_results([a.section]).get(a.section, {}).get("note", "")
    res = {"hw": list(hw), "scenes": scenes, "models": {k: model_errors(k) for k in scenes}, "note": note}
    md = markdown(res, command_line("bench.scene_stats", argv, drop=("--work", "--note")), a.title, note)
    write_section(a.section, md, res)
    print(md)


if __name__ == "__main__":
    main()
