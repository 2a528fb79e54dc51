"""Real-scene benchmark on a CPU: 7-Scenes redkitchen (1000 frames), every stage of the method, one section.

Rows: NeRF-H test PSNR / SSIM for histogram, frame and no appearance conditioning; the nearest-camera
oracle, the retrieval baseline, the PoseNet-style baseline and DFNet at an equal CPU budget; DFNet_dm under
the paper protocol (every 5th test frame unlabeled, all test frames evaluated) and the clean protocol
(sequence3), feature and photometric (from every DFNet seed of ``--dm-seeds`` and ``--clean-seeds``);
with ``--extractor-arch``, paper-protocol feature DFNet_dm whose extractor G is another DFNet of that width
(``extractor-sN``, trained like ``dfnet-sN``); with ``--photometric-weight``, paper-protocol DFNet_dm on L_dm
plus that multiple of the RGB error (``dm-paper-combined``, the official code's ``combine_loss_w``); with
``--label-weight``, paper-protocol DFNet_dm plus that multiple of the pose loss on DFNet's labelled training
frames (``dm-paper-labelled`` with features, ``dm-paper-photometric-labelled`` with colours); test-time
refinement (feature and photometric) with ms per image.

Every stage is a ``dfnet`` command run as a child process with one torch thread (``OMP_NUM_THREADS=1``);
its CPU time (the child's user + system time) is recorded in ``WORK/<stage>/bench-stage.json``. A stage
whose result file exists is reused, so the script resumes: run pieces as they become possible
(``--stages nerf-histogram retrieval``) and write the section from whatever is there (``--stages none``).
The section records its work folder; one written from another folder is replaced only with ``--overwrite``,
so runs in a new folder go to a new ``--section``.
Budgets are process CPU time (``--budget-clock process``), so a shared machine changes only the wall time.
Nothing is selected on the test frames: DFNet selects on its validation frames (10% of sequence1),
fine-tuning on held-out unlabeled frames.

Run::

    python -m dfnet weights --out bench-out/weights/vgg16-imagenet.pth
    python -m bench.redkitchen --weights bench-out/weights/vgg16-imagenet.pth
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from bench._report import add_section_args, command_line, heading, machine, table, write_section

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "7scenes-redkitchen-1000"
SETUP = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "dfnet-scene-setup" / "7Scenes" / "redkitchen"
STAGE_FILE = "bench-stage.json"


@dataclass(frozen=True)
class Stage:
    name: str
    commands: tuple[tuple[str, ...], ...]
    """``dfnet`` argument lists, run in order."""
    done: str
    """File (relative to the stage folder) whose presence means the stage is finished."""
    needs: tuple[str, ...] = ()
    """Stages whose results the commands read; running before they finish is an error."""


def _budget(minutes: float) -> tuple[str, ...]:
    return ("--minutes", str(minutes), "--budget-clock", "process", "--device", "cpu")


POSE_ONLY = ("--triplet", "none", "--no-rvs", "--no-render-pairs")
"""``dfnet train`` flags of the PoseNet-style baseline: DFNet's CPU preset without renders, feature loss and RVS."""


def _train(data: str, out: str, seed: int, minutes: float, *flags: str) -> tuple[str, ...]:
    """``dfnet train`` with the CPU preset, ``flags`` and a CPU-time budget."""
    return (
        "train",
        data,
        "--out",
        out,
        "--preset",
        "cpu",
        *flags,
        "--seed",
        str(seed),
        "--no-progress",
        *_budget(minutes),
    )


def stages(a: argparse.Namespace) -> list[Stage]:
    w, data = a.work, str(a.data)
    out: list[Stage] = []
    setup = ("--dfnet-setup", str(a.dfnet_setup)) if a.dfnet_setup else ()
    camera = ("--intrinsics", *(str(v) for v in a.intrinsics)) if a.intrinsics else ()
    for app in ("histogram", "frame", "none"):
        out.append(
            Stage(
                f"nerf-{app}",
                (
                    (
                        "nerf",
                        "train",
                        data,
                        "--out",
                        f"{w}/nerf-{app}",
                        "--preset",
                        "cpu",
                        "--appearance",
                        app,
                        "--steps",
                        str(a.nerf_steps),
                        "--seed",
                        "0",
                        *setup,
                        *camera,
                    ),
                    ("nerf", "eval", f"{w}/nerf-{app}", "--split", "test", "--json"),
                ),
                "eval-test.json",
            )
        )
    out.append(
        Stage(
            "retrieval",
            (("retrieval", data, "--out", f"{w}/retrieval", "--weights", a.weights, "--device", "cpu"),),
            "eval-test.json",
        )
    )
    schedule = ("--lr-schedule", a.lr_schedule) if a.lr_schedule else ()
    # DFNet's budget may start with a pose-only run (the baseline's settings) that DFNet starts from
    warmup = ("--pose-warmup", str(a.pose_warmup)) if a.pose_warmup > 0 else ()

    def dfnet_stage(name: str, seed: int, *flags: str) -> Stage:
        train = _train(data, f"{w}/{name}", seed, a.budget, "--nerf", f"{w}/nerf-histogram", *warmup, *schedule, *flags)
        evaluate = ("eval", f"{w}/{name}", "--json", "--device", "cpu")
        return Stage(name, (train, evaluate), "eval-test.json", ("nerf-histogram",))

    for s in a.seeds:
        out.append(
            Stage(
                f"baseline-s{s}",
                (
                    _train(data, f"{w}/baseline-s{s}", s, a.budget, *POSE_ONLY, *schedule),
                    ("eval", f"{w}/baseline-s{s}", "--json", "--device", "cpu"),
                ),
                "eval-test.json",
            )
        )
        out.append(dfnet_stage(f"dfnet-s{s}", s))
    if a.extractor_arch:
        width, adapt, feature = a.extractor_arch
        arch = (
            "--width-mult",
            f"{width:g}",
            "--adapt-channels",
            str(int(adapt)),
            "--feature-channels",
            str(int(feature)),
        )
        out += [dfnet_stage(f"extractor-s{s}", s, *arch) for s in dm_seeds(a)]
    src = f"dfnet-s{a.seeds[0]}"
    out.append(
        Stage(
            "retrieval-dfnet",
            (
                (
                    "retrieval",
                    data,
                    "--out",
                    f"{w}/retrieval-dfnet",
                    "--descriptor",
                    "run",
                    "--dfnet-run",
                    f"{w}/{src}",
                    "--device",
                    "cpu",
                ),
            ),
            "eval-test.json",
            (src,),
        )
    )
    for name, protocol, matching, seed in dm_runs(a):
        unl = f"{data}:test" if protocol == "paper" else data
        held = (
            ("--holdout-every", str(a.paper_holdout_every))
            if protocol == "paper" and a.paper_holdout_every is not None
            else ()
        )
        scale = ("--render-scale", str(a.render_scale)) if a.render_scale is not None else ()
        out.append(
            Stage(
                name,
                (
                    (
                        "finetune",
                        f"{w}/dfnet-s{seed}",
                        "--nerf",
                        f"{w}/nerf-histogram",
                        "--unlabeled",
                        unl,
                        "--out",
                        f"{w}/{name}",
                        "--preset",
                        "cpu",
                        "--protocol",
                        protocol,
                        *_matching_flags(a, matching, seed),
                        *held,
                        *scale,
                        *_budget(a.finetune_minutes),
                        "--no-progress",
                    ),
                    ("eval", f"{w}/{name}", "--json", "--device", "cpu"),
                ),
                "eval-test.json",
                (
                    f"dfnet-s{seed}",
                    "nerf-histogram",
                    *((f"extractor-s{seed}",) if matching == EXTRACTOR_MATCHING else ()),
                ),
            )
        )
    out.append(Stage(f"curves-{src}", (("@curves", f"{w}/{src}", "8", "3"),), "curves.json", (src, "nerf-histogram")))
    scale = () if a.refine_render_scale is None else (str(a.refine_render_scale),)
    for run in (src, *(f"dm-{p}-{m}" for p in DM_BOUNDS for m in dm_matchings(a, p))):
        out.append(
            Stage(
                f"refine-{run}",
                (("@refine", f"{w}/{run}", str(a.refine_frames), str(a.refine_steps), *scale),),
                "refine.json",
                (run, "nerf-histogram"),
            )
        )
    optimum = ("@optimum", f"{w}/{src}", str(a.refine_frames), str(a.refine_steps), *scale)
    out.append(Stage(f"optimum-{src}", (optimum,), "optimum.json", (src, "nerf-histogram")))
    return out + _clean_stages(a)


DM_BOUNDS = {"paper": 0.6, "clean": 0.85}
"""The protocols of DFNet_dm, in the section's order, and issue 16's bound on their median errors over DFNet's."""


def dm_seeds(a: argparse.Namespace, protocol: str = "paper") -> list[int]:
    """The DFNet seeds that DFNet_dm runs of ``protocol`` start from (``--dm-seeds`` for the paper protocol,
    ``--clean-seeds`` for the clean one; default the first seed)."""
    return (a.dm_seeds if protocol == "paper" else a.clean_seeds) or a.seeds[:1]


def dm_name(a: argparse.Namespace, protocol: str, matching: str, seed: int) -> str:
    """Run name of DFNet_dm from ``dfnet-s{seed}``: 'dm-PROTOCOL-MATCHING', suffixed '-sN' after the first seed."""
    return f"dm-{protocol}-{matching}" + ("" if seed == a.seeds[0] else f"-s{seed}")


EXTRACTOR_MATCHING = "feature-extractor"
"""The DFNet_dm variant of ``--extractor-arch``: feature matching with ``extractor-sN``'s model as G."""


COMBINED_MATCHING = "combined"
"""The DFNet_dm variant of ``--photometric-weight``: L_dm plus that multiple of the RGB error."""


LABELLED_MATCHING = "labelled"
"""The DFNet_dm variant of ``--label-weight``: L_dm plus that multiple of the pose loss on labelled frames."""

PHOTOMETRIC_LABELLED_MATCHING = "photometric-labelled"
"""Its photometric twin: the RGB error plus that multiple of the pose loss on labelled frames."""


def dm_matchings(a: argparse.Namespace, protocol: str) -> tuple[str, ...]:
    """The DFNet_dm variants of ``protocol``: feature and photometric matching, and for the paper protocol
    :data:`EXTRACTOR_MATCHING` when ``--extractor-arch`` is given, :data:`COMBINED_MATCHING` when
    ``--photometric-weight`` is, and :data:`LABELLED_MATCHING` and :data:`PHOTOMETRIC_LABELLED_MATCHING` when
    ``--label-weight`` is."""
    extra = []
    if protocol == "paper" and a.extractor_arch:
        extra.append(EXTRACTOR_MATCHING)
    if protocol == "paper" and a.photometric_weight:
        extra.append(COMBINED_MATCHING)
    if protocol == "paper" and a.label_weight:
        extra += [LABELLED_MATCHING, PHOTOMETRIC_LABELLED_MATCHING]
    return ("feature", "photometric", *extra)


def _matching_flags(a: argparse.Namespace, matching: str, seed: int) -> tuple[str, ...]:
    """The ``dfnet finetune`` flags of a :func:`dm_matchings` variant from ``dfnet-s{seed}``."""
    if matching == EXTRACTOR_MATCHING:
        return ("--matching", "feature", "--extractor", f"{a.work}/extractor-s{seed}")
    if matching == COMBINED_MATCHING:
        return ("--matching", "feature", "--photometric-weight", f"{a.photometric_weight:g}")
    if matching in (LABELLED_MATCHING, PHOTOMETRIC_LABELLED_MATCHING):
        kind = "feature" if matching == LABELLED_MATCHING else "photometric"
        return ("--matching", kind, "--label-weight", f"{a.label_weight:g}")
    return ("--matching", matching)


def dm_runs(a: argparse.Namespace) -> list[tuple[str, str, str, int]]:
    """Every DFNet_dm run as (name, protocol, matching, DFNet seed), each protocol from each of its
    :func:`dm_seeds`, each of its :func:`dm_matchings`."""
    starts = [(p, s) for p in DM_BOUNDS for s in dm_seeds(a, p)]
    return [(dm_name(a, p, m, s), p, m, s) for p, s in starts for m in dm_matchings(a, p)]


SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt", "unlabeled": "UnlabeledSplit.txt"}
CLEAN_RUNS = ("dm-clean-feature", "dm-clean-photometric")
LABELS = {
    "labels-seq3": (("unlabeled",), POSE_ONLY, "1e-5"),
    "continued": (("train",), (), "1e-4"),
    "labels-train-seq3": (("train", "unlabeled"), (), "1e-4"),
}
"""What ground-truth labels for sequence3 would give, at DFNet_dm's budget from the same DFNet run: name ->
(training splits, recipe flags, learning rate). 'labels-seq3': DFNet_dm's clean data and learning rate with
the labels instead of direct matching (pose loss only); 'continued': DFNet's own recipe on its own training
frames (the control: what the extra budget alone gives); 'labels-train-seq3': the same with sequence3's
labelled frames added."""


def _clean_stages(a: argparse.Namespace) -> list[Stage]:
    """Why the clean protocol gains or not: sequence3's own errors before and after DFNet_dm, and the bound of
    any use of sequence3's images (their ground-truth labels, :data:`LABELS`)."""
    w, data, src = a.work, str(a.data), f"dfnet-s{a.seeds[0]}"
    evals = tuple(("eval", f"{w}/{r}", "--split", "unlabeled", "--json", "--device", "cpu") for r in (src, *CLEAN_RUNS))
    out = [Stage("unlabeled-eval", evals, STAGE_FILE, (src, *CLEAN_RUNS))]
    for name, (splits, recipe, lr) in LABELS.items():
        run, view = f"{w}/{name}", data if splits == ("train",) else f"{w}/views/{'+'.join(splits)}"
        flags = ("--nerf", f"{w}/nerf-histogram", *recipe, "--weights", f"{w}/{src}/model.pt", "--lr", lr)
        cmds = (
            *((("@view", data, view, *splits),) if view != data else ()),
            _train(view, run, a.seeds[0], a.finetune_minutes, *flags),
            ("eval", run, "--json", "--device", "cpu"),
            ("eval", run, "--split", "unlabeled", "--json", "--device", "cpu"),
        )
        out.append(Stage(name, cmds, "eval-unlabeled.json", (src, "nerf-histogram")))
    return out


def view_one(data: Path, out: Path, splits: list[str]) -> None:
    """A view of the 7-Scenes folder ``data`` whose training split is the sequences of ``splits`` (keys of
    :data:`SPLIT_FILES`): symlinks to its sequences and camera file, its own split files; nothing copied."""
    out.mkdir(parents=True, exist_ok=True)
    for p in data.iterdir():
        if p.name not in SPLIT_FILES.values() and not (out / p.name).is_symlink():
            (out / p.name).symlink_to(p.resolve())
    seqs = [seq for k in splits for seq in (data / SPLIT_FILES[k]).read_text().split()]
    (out / SPLIT_FILES["train"]).write_text("\n".join(seqs) + "\n")
    for k in ("test", "unlabeled"):
        (out / SPLIT_FILES[k]).write_text((data / SPLIT_FILES[k]).read_text())


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


HELPERS = {"@refine": "--refine-one", "@optimum": "--optimum-one", "@curves": "--curves-one", "@view": "--view-one"}
"""A stage command's helper word -> the argv of this module that runs it."""


def run_stage(st: Stage, work: Path) -> dict:
    """Run the stage's commands (each one thread); their CPU and wall times."""
    folder = work / st.name
    folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    rec = {"commands": [], "cpu_s": [], "wall_s": []}
    for cmd in st.commands:
        helper = HELPERS.get(cmd[0])
        argv = (
            [sys.executable, "-m", "bench.redkitchen", helper, *cmd[1:]]
            if helper
            else [sys.executable, "-m", "dfnet", *cmd]
        )
        c0, t0 = _children_cpu(), time.monotonic()
        print(f"[redkitchen] {st.name}: {' '.join(argv[2:])}", flush=True)
        res = subprocess.run(argv, env=env, stdout=subprocess.PIPE, text=True, check=False)
        rec["commands"].append("python -m " + " ".join(argv[2:]))
        rec["cpu_s"].append(round(_children_cpu() - c0, 1))
        rec["wall_s"].append(round(time.monotonic() - t0, 1))
        if res.returncode != 0:
            raise SystemExit(f"{st.name}: '{' '.join(argv[2:])}' failed (exit {res.returncode})")
    (folder / STAGE_FILE).write_text(json.dumps(rec, indent=2) + "\n")
    return rec


def refine_one(run: Path, n_frames: int, steps: int, render_scale: float | None = None, kind: str = "refine") -> None:
    """Refinement (feature and photometric, ``steps`` steps) of ``n_frames`` evenly spread test frames, the
    renders at the run's own size or at ``render_scale``, into ``WORK/refine-RUN``; ``kind`` 'optimum' starts
    at the true poses instead (``WORK/optimum-RUN``: where each loss's minimum lies)."""
    import torch

    from bench.dm import REFINE_BY_MATCHING, refine_gains

    torch.set_num_threads(1)
    data = json.loads((run / "config.json").read_text())["data"]
    t0 = time.process_time()
    res = refine_gains(
        run, Path(data), n_frames, (steps,), REFINE_BY_MATCHING, render_scale, from_truth=kind == "optimum"
    )
    res["cpu_s"] = round(time.process_time() - t0, 1)
    if render_scale is not None:
        res["render_scale"] = render_scale
    out = run.parent / f"{kind}-{run.name}"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{kind}.json").write_text(json.dumps(res, indent=2) + "\n")


def curves_one(run: Path, n_frames: int, n_dirs: int) -> None:
    """L_dm (both cosine forms) and the photometric loss against pose offset at test frames (paper fig. 5)."""
    import torch

    from bench.dm_curves import offset_losses
    from dfnet.data.frames import load_frames
    from dfnet.data.loading import load_scene
    from dfnet.localization.localize import RunLocalizer

    torch.set_num_threads(1)
    t0 = time.process_time()
    loc = RunLocalizer(run)
    data = json.loads((run / "config.json").read_text())["data"]
    frames = load_frames(load_scene(data, normalization=loc.normalization), "test", loc.hw).to(loc.device)
    res = offset_losses(
        loc.model,
        loc.renderer,
        frames,
        n_frames=n_frames,
        n_dirs=n_dirs,
        render_scale=loc.refine_config.matching.render_scale,
    )
    res["cpu_s"] = round(time.process_time() - t0, 1)
    out = run.parent / f"curves-{run.name}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "curves.json").write_text(json.dumps(res, indent=2) + "\n")


# ---- the section -------------------------------------------------------------------------------------------


def _load(work: Path, name: str, file: str = "eval-test.json") -> dict | None:
    p = work / name / file
    return json.loads(p.read_text()) if p.is_file() else None


def _cpu_min(work: Path, name: str) -> float | None:
    p = work / name / STAGE_FILE
    return round(sum(json.loads(p.read_text())["cpu_s"]) / 60, 1) if p.is_file() else None


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _mean(rows: list[dict], key: str) -> float | None:
    vals = [r[key] for r in rows if r is not None and key in r]
    return sum(vals) / len(vals) if vals else None


def collect(work: Path, a: argparse.Namespace) -> dict:
    from dfnet.data.loading import load_scene
    from dfnet.evaluation.compare import scene_ground_truth
    from dfnet.evaluation.oracle import oracle_summary

    res: dict = {"nerf": {}, "poses": {}, "refine": {}, "cpu_min": {}}
    for p in sorted(work.glob("nerf-*/eval-test.json")):
        name, e = p.parent.name, json.loads(p.read_text())
        cfg = json.loads((p.parent / "config.json").read_text())["config"]
        norm_file = json.loads((p.parent / "normalization.json").read_text())
        norm, camera = norm_file.get("source", "?"), norm_file.get("intrinsics")
        res["nerf"][name] = {
            "psnr": e["psnr"],
            "ssim": e["ssim"],
            "n": e["n"],
            "steps": cfg.get("steps"),
            "appearance": cfg.get("appearance"),
            "normalization": norm,
            "focal": None if camera is None else camera[0],
        }
    for p in sorted(work.glob("probe-*/eval-unlabeled.json")):  # recipe probes, scored on sequence3 (not test)
        cfg = json.loads((p.parent / "config.json").read_text())["config"]
        m = json.loads((p.parent / "metrics.json").read_text())
        res.setdefault("probes", {})[p.parent.name] = {
            **{k: cfg.get(k) for k in ("width_mult", "weights", "lr", "frozen_layers", "cache_frozen", "input_hw")},
            "cpu_s": m["elapsed_s"],
            "epochs": m["epochs"],
            "steps": m["steps"],
            "unlabeled": json.loads(p.read_text()),
        }
    scene = load_scene(a.data)
    res["poses"]["oracle"] = oracle_summary(scene, "test")
    for name in [
        "retrieval",
        "retrieval-dfnet",
        *(f"{k}-s{s}" for k in ("baseline", "dfnet") for s in a.seeds),
        *(f"extractor-s{s}" for s in (dm_seeds(a) if a.extractor_arch else ())),
        *(name for name, *_ in dm_runs(a)),
    ]:
        if (e := _load(work, name)) is not None:
            res["poses"][name] = e
            if name.startswith(("dfnet", "baseline", "extractor")):
                res["poses"][name]["train"] = json.loads((work / name / "metrics.json").read_text())
            if name.startswith("dm-"):
                res["poses"][name]["finetune"] = json.loads((work / name / "metrics.json").read_text())
    for st in stages(a):  # only this invocation's runs, not every refinement the work folder holds
        if st.name.startswith("refine-") and (p := work / st.name / "refine.json").exists():
            res["refine"][st.name[len("refine-") :]] = json.loads(p.read_text())
    for p in sorted(work.glob("optimum-*/optimum.json")):
        res.setdefault("optimum", {})[p.parent.name[len("optimum-") :]] = json.loads(p.read_text())
    for p in sorted(work.glob("curves-*/curves.json")):
        res.setdefault("curves", {})[p.parent.name[len("curves-") :]] = json.loads(p.read_text())
    for p in sorted(work.glob(f"*/{STAGE_FILE}")):
        res["cpu_min"][p.parent.name] = _cpu_min(work, p.parent.name)
    truth = {split: scene_ground_truth(a.data, split)[0] for split in ("test", "unlabeled")}
    res["clean"] = clean_diagnosis(work, a, scene, truth)
    res["camera_axes"] = camera_axes(work, truth, [n for n in res["poses"] if n.startswith(("dfnet", "dm-"))])
    res["feature_vs_photometric"] = {
        protocol: gap
        for protocol in DM_BOUNDS
        if (gap := median_gap(work, truth, f"dm-{protocol}-feature", f"dm-{protocol}-photometric")) is not None
    }
    return res


def _corr(x, y) -> float | None:
    """Pearson correlation of two arrays; None when either is constant."""
    import numpy as np

    return float(np.corrcoef(x, y)[0, 1]) if np.std(x) > 0 and np.std(y) > 0 else None


def camera_axes(work: Path, truth: dict, runs: list[str]) -> dict:
    """Each evaluated run's test errors along the true camera's axes (x right, y down, z forward;
    :func:`dfnet.geometry.camera_frame_errors`): median absolute turn about and step along each axis, and the
    correlation of the turn about y with the step along x and of the turn about x with the step along y (a turn
    and a sideways step that move the image alike)."""
    import numpy as np
    import torch

    from dfnet.geometry import camera_frame_errors

    out = {}
    for run in runs:
        if (m := _matched(work, truth, run, "test")) is not None:
            turn, step = (
                v.numpy()
                for v in camera_frame_errors(*map(torch.from_numpy, (m.pred_world_from_cam, m.gt_world_from_cam)))
            )
            out[run] = {
                "turn_deg": np.median(np.abs(turn), axis=0).tolist(),
                "step_m": np.median(np.abs(step), axis=0).tolist(),
                "corr_turn_y_step_x": _corr(turn[:, 1], step[:, 0]),
                "corr_turn_x_step_y": _corr(turn[:, 0], step[:, 1]),
            }
    return out


def _matched(work: Path, truth: dict, run: str, split: str):
    """``run``'s ``predictions-SPLIT.txt`` matched to ``truth[split]`` (the split's ground-truth
    :class:`PoseFile`), as :class:`MatchedErrors` in the split's order; None until the run is evaluated there."""
    from dfnet.evaluation.compare import match_pose_files
    from dfnet.evaluation.posefiles import read_poses

    pred = work / run / f"predictions-{split}.txt"
    return match_pose_files(read_poses(pred), truth[split]) if pred.is_file() else None


def _frame_errors(work: Path, truth: dict, run: str, split: str):
    """Per-frame translation errors (m) of :func:`_matched`; None until the run is evaluated there."""
    m = _matched(work, truth, run, split)
    return None if m is None else m.t_err_m


def paired_median_gap(ea, eb, n: int = 2000) -> dict:
    """Median of errors ``ea`` minus median of ``eb`` (the same frames), with a 95% interval from a paired
    bootstrap over the frames (each resample draws the same frames for both), and the share of frames where
    ``ea`` is lower."""
    import numpy as np

    ea, eb = np.asarray(ea, dtype=np.float64), np.asarray(eb, dtype=np.float64)
    pick = np.random.default_rng(0).integers(0, len(ea), (n, len(ea)))
    lo, hi = np.percentile(np.median(ea[pick], axis=1) - np.median(eb[pick], axis=1), [2.5, 97.5])
    return {
        "gap_m": float(np.median(ea) - np.median(eb)),
        "ci95_m": [float(lo), float(hi)],
        "a_better": float((ea < eb).mean()),
    }


def median_gap(work: Path, truth: dict, a: str, b: str) -> dict | None:
    """:func:`paired_median_gap` of runs ``a`` and ``b`` on the test frames (None until both are evaluated)."""
    ea, eb = _frame_errors(work, truth, a, "test"), _frame_errors(work, truth, b, "test")
    return None if ea is None or eb is None else paired_median_gap(ea, eb)


def clean_diagnosis(work: Path, a: argparse.Namespace, scene, truth: dict) -> dict:
    """Sequence3's errors (all frames, and the frames DFNet_dm held out) and test errors of the DFNet run, the
    clean DFNet_dm runs and the label runs (:data:`LABELS`); where the camera centres of ``scene`` lie."""
    import numpy as np

    from dfnet.evaluation.oracle import oracle_errors
    from dfnet.training.unlabeled import holdout_positions

    dist = {
        f"{q}->{r}": float(np.median(oracle_errors(scene, q, r).t_err_m))
        for q, r in (("test", "train"), ("test", "unlabeled"), ("unlabeled", "train"))
    }
    out: dict = {"median_distance_m": dist, "runs": {}}
    cfg_file = work / CLEAN_RUNS[0] / "config.json"
    if not cfg_file.is_file():
        return out
    cfg = json.loads(cfg_file.read_text())["config"]
    held = holdout_positions(len(scene.split("unlabeled")), cfg["holdout_every"], cfg["max_holdout"])
    for run in (f"dfnet-s{a.seeds[0]}", *CLEAN_RUNS, *LABELS):
        seq3, test = _frame_errors(work, truth, run, "unlabeled"), _load(work, run)
        if seq3 is not None and test is not None:
            out["runs"][run] = {
                "test_t_m": test["median_t_m"],
                "test_r_deg": test["median_r_deg"],
                "seq3_t_m": float(np.median(seq3)),
                "seq3_held_t_m": float(np.median(seq3[held])),
            }
    out["n_held"] = len(held)
    return out


def markdown(res: dict, a: argparse.Namespace, command: str) -> str:
    cpu = res["cpu_min"]
    lines = [
        heading("Real frames on a CPU: 7-Scenes redkitchen, 1000 frames", a.title),
        "",
        f"Command: `{command}` (stages resumed from `{a.work}`; each stage's commands and CPU times are in "
        f"`docs/bench-{a.section}.json`). Machine: {machine()}; every stage one torch thread, budgets in "
        "process CPU time (the 2 cores were shared with other jobs, so wall times are longer). "
        "Data: train = sequence1 (700 frames, 10% held out for DFNet's selection), test = sequence2 "
        "(200), unlabeled = sequence3 (100): chunks of one recording (seq-01), so every test chunk lies "
        "between training chunks (the oracle row). ImageNet VGG16 from `dfnet weights` (the PyPI sdist "
        "route). ms/image is wall time on the shared CPU.",
        "",
        "NeRF-H (`--preset cpu`: grid field at 60x80), test split:",
        "",
    ]
    rows = [
        [
            name,
            r["appearance"],
            r["normalization"],
            "the dataset's" if r.get("focal") is None else f"f = {r['focal']:g}",
            _fmt(r["steps"], "d"),
            _fmt(cpu.get(name), ".1f"),
            f"{r['psnr']:.2f}",
            f"{r['ssim']:.3f}",
        ]
        for name, r in res["nerf"].items()
    ]
    lines += table(
        ["run", "appearance", "normalisation", "camera", "steps", "CPU-min (train+eval)", "test PSNR (dB)", "SSIM"],
        rows,
    )
    if res.get("probes"):
        lines += [
            "",
            "Recipe probes (PoseNet-style baseline mode, one seed), scored on sequence3 (held out from "
            "training; not the test frames). The `cpu` preset is probe-thin-random's network (the cached "
            "probe had a shorter budget):",
            "",
        ]
        rows = [
            [
                name,
                str(r["width_mult"]),
                str(r["weights"]).rsplit("/", 1)[-1],
                str(r["frozen_layers"] or 0),
                "yes" if r.get("cache_frozen") else "no",
                f"{r['cpu_s'] / 60:.1f}",
                str(r["epochs"]),
                f"{r['unlabeled']['median_t_m']:.3f}",
                f"{r['unlabeled']['median_r_deg']:.2f}",
            ]
            for name, r in res["probes"].items()
        ]
        lines += table(
            [
                "probe",
                "width",
                "weights",
                "frozen layers",
                "cached",
                "CPU-min",
                "epochs",
                "seq3 median t (m)",
                "seq3 median r (deg)",
            ],
            rows,
        )
    label = {
        "oracle": "nearest-camera oracle (ground truth, nearest centre)",
        "retrieval": "retrieval (ImageNet VGG16 pool5)",
        "retrieval-dfnet": f"retrieval (pool5 of dfnet-s{a.seeds[0]})",
    }
    warmup = (
        f"; DFNet's first {a.pose_warmup} of them a pose-only run (the baseline's settings, `dfnet-sN-pose`) that "
        "DFNet starts from (`dfnet train --pose-warmup`)"
        if a.pose_warmup > 0
        else ""
    )
    schedule = f" with `--lr-schedule {a.lr_schedule}`" if a.lr_schedule else ""
    more = ", the `-sN` rows from `dfnet-sN`" if max(len(dm_seeds(a, p)) for p in DM_BOUNDS) > 1 else ""
    held = (
        f"; the paper-protocol runs with `--holdout-every {a.paper_holdout_every}`"
        + (" (every unlabeled frame trained on; selection scores trained ones)" if a.paper_holdout_every == 0 else "")
        if a.paper_holdout_every is not None
        else ""
    )
    scale = (
        f"; every DFNet_dm run with `--render-scale {a.render_scale}` (renders at that fraction of the regressor's "
        "input size, in fine-tuning and in its refinement rows)"
        if a.render_scale is not None
        else ""
    )
    combined = (
        f"; `dm-paper-combined`: L_dm plus {a.photometric_weight:g} x the RGB error (`--photometric-weight`)"
        if a.photometric_weight
        else ""
    )
    labelled = (
        f"; `dm-paper-labelled` (`dm-paper-photometric-labelled`): L_dm (the RGB error) plus {a.label_weight:g} x "
        "the pose loss on a labelled training frame per unlabeled one (`--label-weight`)"
        if a.label_weight
        else ""
    )
    dm = (
        f"; DFNet_dm: {a.finetune_minutes} CPU-min from `dfnet-s{a.seeds[0]}`{more}{held}{scale}{combined}{labelled}"
        if any(n.startswith("dm-paper-") for n in cpu)
        else ""
    )
    lines += [
        "",
        f"Poses on the 200 test frames (DFNet and baseline: `--preset cpu`{schedule}, {a.budget} CPU-min each"
        f"{warmup}{dm}):",
        "",
    ]
    rows = []
    for name, r in res["poses"].items():
        tr = r.get("train") or r.get("finetune") or {}
        rows.append(
            [
                label.get(name, name),
                f"{r['median_t_m']:.3f}",
                f"{r['median_r_deg']:.2f}",
                f"{r['mean_t_m']:.3f}",
                f"{r['mean_r_deg']:.2f}",
                _fmt(r.get("ms_per_image"), ".1f"),
                _fmt(tr.get("steps"), "d"),
                _fmt(cpu.get(name), ".1f"),
            ]
        )
    lines += table(
        ["method", "median t (m)", "median r (deg)", "mean t (m)", "mean r (deg)", "ms/image", "steps", "CPU-min"], rows
    )
    for kind in ("baseline", "dfnet"):
        runs = [res["poses"].get(f"{kind}-s{s}") for s in a.seeds]
        done = [r for r in runs if r is not None]
        if len(done) > 1:
            lines.append(
                f"\n{kind} over {len(done)} seeds: mean of the medians {_mean(done, 'median_t_m'):.3f} m / "
                f"{_mean(done, 'median_r_deg'):.2f} deg."
            )
    at = (
        "each run's own render size"
        if a.refine_render_scale is None
        else f"renders at {a.refine_render_scale} of the input size per side (`--refine-render-scale`)"
    )
    if res["refine"]:
        head = f"Test-time refinement (pivot update, lr 0.01 rad / 0.03 m; {at}; evenly spread test frames):"
        lines += ["", head, ""]
        rows = []
        for run, r in res["refine"].items():
            for x in r["runs"]:
                cpu_ms = 1000 * r["cpu_s"] / (r["n_frames"] * len(r["runs"])) if "cpu_s" in r else None
                rows.append(
                    [
                        run,
                        x["config"],
                        str(r["n_frames"]),
                        f"{r['before']['median_t_m']:.3f} / {r['before']['median_r_deg']:.2f}",
                        str(x["steps"]),
                        f"{x['median_t_m']:.3f} / {x['median_r_deg']:.2f}",
                        f"{x['ms_per_image']:.0f}",
                        _fmt(cpu_ms, ".0f"),
                    ]
                )
        lines += table(
            [
                "run",
                "matching",
                "frames",
                "before (m / deg)",
                "steps",
                "after (m / deg)",
                "ms/image (wall)",
                "CPU ms/image (both settings' mean)",
            ],
            rows,
        )
    for run, r in res.get("optimum", {}).items():
        lines += [
            "",
            f"Where each loss's minimum lies: {r['runs'][0]['steps']} refinement steps from the true pose at "
            f"{r['n_frames']} of the same test frames ({run}'s features; {at}):",
            "",
        ]
        rows = [[x["config"], f"{x['median_t_m']:.3f} / {x['median_r_deg']:.2f}"] for x in r["runs"]]
        lines += table(["matching", "after, from the true pose (m / deg)"], rows)
    for run, c in res.get("curves", {}).items():
        e = c["as captured"]
        lines += [
            "",
            f"Matching losses against pose offset at {c['n_frames']} test frames of {run} (mean over "
            f"{c['n_dirs']} directions, images as captured; paper fig. 5):",
            "",
        ]
        rows = [[f"{m:g} m", *(f"{e[k]['trans'][i]:.4f}" for k in e)] for i, m in enumerate(c["trans_m"])]
        rows += [[f"{m:g} deg", *(f"{e[k]['rot'][i]:.4f}" for k in e)] for i, m in enumerate(c["rot_deg"])]
        lines += table(["offset", *e], rows)
    if res.get("camera_axes"):
        lines += [
            "",
            "Test errors along the true camera's axes (x right, y down, z forward; medians of the absolute values) "
            "and how the turn and the step that move the image alike go together (correlation over the frames):",
            "",
        ]
        rows = [
            [
                label.get(run, run),
                " / ".join(f"{v:.2f}" for v in c["turn_deg"]),
                " / ".join(f"{v:.3f}" for v in c["step_m"]),
                _fmt(c["corr_turn_y_step_x"], "+.2f"),
                _fmt(c["corr_turn_x_step_y"], "+.2f"),
            ]
            for run, c in res["camera_axes"].items()
        ]
        lines += table(
            ["run", "turn about x / y / z (deg)", "step along x / y / z (m)", "turn y, step x", "turn x, step y"], rows
        )
    lines += clean_markdown(res, a)
    lines += ["", "Targets of issue 16 on these runs:", "", *targets(res, a)]
    missing = [s.name for s in stages(a) if s.name not in cpu and (a.expect is None or s.name in a.expect)]
    if missing:
        lines += ["", f"Not run yet (no result in the work folder): {', '.join(missing)}."]
    return "\n".join(lines)


TRAINED_ON = {
    "dm-clean-feature": "sequence3's images, L_dm (DFNet_dm)",
    "dm-clean-photometric": "sequence3's images, photometric",
    "labels-seq3": f"sequence3 with its ground-truth poses (the pose loss, lr {LABELS['labels-seq3'][2]})",
    "continued": f"DFNet's recipe on its own training frames (lr {LABELS['continued'][2]})",
    "labels-train-seq3": "the same, sequence3's frames and labels added",
}


def _gap(g: dict) -> str:
    lo, hi = g["ci95_m"]
    return (
        f"{g['gap_m']:+.4f} m, 95% interval {lo:+.4f} to {hi:+.4f}, feature lower on {g['a_better']:.0%} of the frames"
    )


def clean_markdown(res: dict, a: argparse.Namespace) -> list[str]:
    """The clean-protocol diagnosis and the paired feature-photometric gaps."""
    c, src, lines = res.get("clean") or {}, f"dfnet-s{a.seeds[0]}", []
    if c.get("runs"):
        d = c["median_distance_m"]
        lines += [
            "",
            f"Where the clean protocol's frames are (median distance to the nearest camera of another split): test "
            f"to train {d['test->train']:.3f} m, test to sequence3 {d['test->unlabeled']:.3f} m, sequence3 to train "
            f"{d['unlabeled->train']:.3f} m. Each row below trains {a.finetune_minutes} CPU-min from `{src}`:",
            "",
        ]
        rows = [
            [
                run,
                TRAINED_ON.get(run, "- (the start)"),
                f"{r['seq3_t_m']:.3f}",
                f"{r['seq3_held_t_m']:.3f}",
                f"{r['test_t_m']:.3f} / {r['test_r_deg']:.2f}",
            ]
            for run, r in c["runs"].items()
        ]
        lines += table(
            [
                "run",
                "trained on",
                "sequence3 median t (m)",
                f"the {c['n_held']} sequence3 frames DFNet_dm held out (m)",
                "test median t (m) / r (deg)",
            ],
            rows,
        )
    for protocol, g in res.get("feature_vs_photometric", {}).items():
        lines += ["", f"Feature minus photometric DFNet_dm ({protocol}), median test translation: {_gap(g)}."]
    return lines


def _check(ok: bool) -> str:
    return "met" if ok else "**missed**"


def targets(res: dict, a: argparse.Namespace) -> list[str]:
    """The issue's done-when criteria, measured (only those whose runs exist)."""
    out, nerf, poses = [], res["nerf"], res["poses"]
    if "nerf-histogram" in nerf:
        v = nerf["nerf-histogram"]["psnr"]
        out.append(f"- NeRF-H test PSNR >= 21 dB: {v:.2f} dB, {_check(v >= 21)}.")
        if "nerf-frame" in nerf:
            d = v - nerf["nerf-frame"]["psnr"]
            out.append(f"- histogram - frame >= 1 dB (equal steps): {d:+.2f} dB, {_check(d >= 1)}.")
    base = [poses[f"baseline-s{s}"] for s in a.seeds if f"baseline-s{s}" in poses]
    dfn = [poses[f"dfnet-s{s}"] for s in a.seeds if f"dfnet-s{s}" in poses]
    if base and dfn:
        rt = _mean(dfn, "median_t_m") / _mean(base, "median_t_m")
        rr = _mean(dfn, "median_r_deg") / _mean(base, "median_r_deg")
        out.append(
            f"- DFNet <= 0.7x baseline ({len(dfn)} / {len(base)} seeds): {rt:.2f}x in translation, {rr:.2f}x "
            f"in rotation, {_check(rt <= 0.7 and rr <= 0.7)}."
        )
    if dfn and "retrieval" in poses:
        t, rt = _mean(dfn, "median_t_m"), poses["retrieval"]["median_t_m"]
        out.append(f"- DFNet below retrieval in translation: {t:.3f} m against {rt:.3f} m, {_check(t < rt)}.")
    src = poses.get(f"dfnet-s{a.seeds[0]}")
    for protocol, bound in DM_BOUNDS.items():
        for m in dm_matchings(a, protocol):
            r = poses.get(f"dm-{protocol}-{m}")
            if r is not None and src is not None:
                ft, fr = r["median_t_m"] / src["median_t_m"], r["median_r_deg"] / src["median_r_deg"]
                out.append(
                    f"- DFNet_dm {protocol} ({m}) <= {bound}x DFNet: {ft:.2f}x / {fr:.2f}x, "
                    f"{_check(ft <= bound and fr <= bound)}."
                )
        out += _over_seeds(poses, a, protocol)
        f, ph = poses.get(f"dm-{protocol}-feature"), poses.get(f"dm-{protocol}-photometric")
        if f is not None and ph is not None:
            g = res.get("feature_vs_photometric", {}).get(protocol)
            out.append(
                f"- feature DFNet_dm ({protocol}) at least as good as photometric in median translation: "
                f"{f['median_t_m']:.3f} against {ph['median_t_m']:.3f} m"
                f"{'' if g is None else ' (gap ' + _gap(g) + ')'}, {_check(f['median_t_m'] <= ph['median_t_m'])}."
            )
    for run, r in res["refine"].items():
        if run.startswith("dm-"):
            for x in r["runs"]:
                q = x["median_t_m"] / r["before"]["median_t_m"]
                out.append(
                    f"- {x['steps']}-step {x['config']} refinement of {run} <= 0.7x its median translation "
                    f"({r['n_frames']} frames): {q:.2f}x, {_check(q <= 0.7)}."
                )
    return out or ["- (no runs yet)"]


def _over_seeds(poses: dict, a: argparse.Namespace, protocol: str = "paper") -> list[str]:
    """DFNet_dm of ``protocol`` against its DFNet, mean of the medians over its :func:`dm_seeds` (when all ran)."""
    seeds, bound, out = dm_seeds(a, protocol), DM_BOUNDS[protocol], []
    if len(seeds) < 2 or any(f"dfnet-s{s}" not in poses for s in seeds):
        return out
    dfn = [poses[f"dfnet-s{s}"] for s in seeds]
    means = {}
    for m in dm_matchings(a, protocol):
        runs = [poses.get(dm_name(a, protocol, m, s)) for s in seeds]
        if all(runs):
            means[m] = _mean(runs, "median_t_m")
            ft, fr = (_mean(runs, k) / _mean(dfn, k) for k in ("median_t_m", "median_r_deg"))
            out.append(
                f"- DFNet_dm {protocol} ({m}) <= {bound}x DFNet, mean of the medians over seeds {seeds}: {ft:.2f}x / "
                f"{fr:.2f}x, {_check(ft <= bound and fr <= bound)}."
            )
    if "feature" in means and "photometric" in means:
        f, ph = means["feature"], means["photometric"]
        out.append(
            f"- feature DFNet_dm ({protocol}) at least as good as photometric, mean of the median translations over "
            f"seeds {seeds}: {f:.3f} against {ph:.3f} m, {_check(f <= ph)}."
        )
    return out


def parser() -> argparse.ArgumentParser:
    """The benchmark's options (``main``'s argv without the helper forms)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--work", type=Path, default=Path("bench-out/redkitchen"))
    ap.add_argument("--weights", default="imagenet", help="ImageNet VGG16: imagenet (the cache) or a file")
    ap.add_argument("--dfnet-setup", default=str(SETUP), help="DFNet's alignment files ('' for automatic)")
    ap.add_argument("--nerf-steps", type=int, default=3000, help="NeRF-H steps (each appearance conditioning)")
    ap.add_argument(
        "--intrinsics",
        type=float,
        nargs=4,
        default=None,
        metavar=("FX", "FY", "CX", "CY"),
        help="camera of the full-size images for NeRF-H and every stage built on it (default: the dataset's)",
    )
    ap.add_argument("--budget", type=float, default=30.0, help="CPU-minutes of the baseline and of DFNet")
    ap.add_argument(
        "--pose-warmup",
        type=float,
        default=0.0,
        help="CPU-minutes of DFNet's budget spent first on a pose-only run (the baseline's recipe) that DFNet "
        "then starts from (0: DFNet from its initial weights)",
    )
    ap.add_argument(
        "--lr-schedule",
        choices=("plateau", "cosine"),
        default=None,
        help="learning-rate schedule of the baseline and DFNet (default: the cpu preset's)",
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument(
        "--dm-seeds",
        type=int,
        nargs="+",
        default=None,
        help="DFNet seeds that paper-protocol DFNet_dm starts from (default: the first of --seeds)",
    )
    ap.add_argument(
        "--clean-seeds",
        type=int,
        nargs="+",
        default=None,
        help="DFNet seeds that clean-protocol DFNet_dm starts from (default: the first of --seeds)",
    )
    ap.add_argument("--finetune-minutes", type=float, default=5.0, help="CPU-minutes of each DFNet_dm run")
    ap.add_argument(
        "--extractor-arch",
        type=float,
        nargs=3,
        default=None,
        metavar=("WIDTH", "ADAPT", "FEATURE"),
        help="also train a DFNet of this width and adaptation / feature channels from each --dm-seeds seed "
        "(extractor-sN, DFNet's budget and recipe) and fine-tune dfnet-sN with it as the feature extractor "
        "(dm-paper-feature-extractor; dfnet finetune --extractor)",
    )
    ap.add_argument(
        "--photometric-weight",
        type=float,
        default=0.0,
        help="also fine-tune paper-protocol DFNet_dm from each --dm-seeds seed with L_dm plus this multiple of "
        "the RGB error (dm-paper-combined; dfnet finetune --photometric-weight)",
    )
    ap.add_argument(
        "--label-weight",
        type=float,
        default=0.0,
        help="also fine-tune paper-protocol DFNet_dm from each --dm-seeds seed plus this multiple of the pose loss "
        "on DFNet's labelled training frames (dm-paper-labelled, dm-paper-photometric-labelled; dfnet finetune "
        "--label-weight)",
    )
    ap.add_argument(
        "--paper-holdout-every",
        type=int,
        default=None,
        help="hold-out of the paper-protocol DFNet_dm runs (dfnet finetune --holdout-every; default the cpu preset's)",
    )
    ap.add_argument(
        "--render-scale",
        type=float,
        default=None,
        help="render scale of every DFNet_dm run (dfnet finetune --render-scale; default the cpu preset's); "
        "their refinement rows use it too unless --refine-render-scale is given",
    )
    ap.add_argument(
        "--refine-render-scale",
        type=float,
        default=None,
        help="render scale of every refinement row (dfnet eval --refine-render-scale; default: each run's own)",
    )
    ap.add_argument("--refine-frames", type=int, default=20)
    ap.add_argument("--refine-steps", type=int, default=50)
    ap.add_argument("--stages", nargs="*", default=None, help="stages to run (default all; 'none': only write)")
    ap.add_argument("--expect", nargs="*", default=None, help="stages the section reports as missing (default all)")
    add_section_args(ap, "redkitchen")
    return ap


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["--refine-one"], ["--optimum-one"]):  # RUN FRAMES STEPS [RENDER_SCALE]
        kind = argv[0].removeprefix("--").removesuffix("-one")
        refine_one(Path(argv[1]), int(argv[2]), int(argv[3]), *(float(v) for v in argv[4:5]), kind=kind)
        return
    if argv[:1] == ["--curves-one"]:
        curves_one(Path(argv[1]), int(argv[2]), int(argv[3]))
        return
    if argv[:1] == ["--view-one"]:
        view_one(Path(argv[1]), Path(argv[2]), argv[3:])
        return
    ap = parser()
    a = ap.parse_args(argv)
    if not 0 <= a.pose_warmup < a.budget:
        ap.error(f"--pose-warmup must be at least 0 and below --budget ({a.budget}), got {a.pose_warmup}")
    for flag, seeds in (("--dm-seeds", a.dm_seeds), ("--clean-seeds", a.clean_seeds)):
        if seeds and not set(seeds) <= set(a.seeds):
            ap.error(f"{flag} {seeds} must be among --seeds {a.seeds} (DFNet_dm starts from those DFNet runs)")
    a.work = a.work.resolve()
    todo = stages(a)
    done = {st.name: a.work / st.name / st.done for st in todo}
    wanted = None if a.stages is None else set(a.stages)
    for st in todo:
        if (wanted is not None and st.name not in wanted) or done[st.name].is_file():
            continue
        missing = [n for n in st.needs if not done[n].is_file()]
        if missing:
            sys.exit(f"bench.redkitchen: stage {st.name} needs {', '.join(missing)}, not finished in {a.work}")
        if (a.work / st.name / STAGE_FILE).is_file():  # commands ran, the result is missing: rerun
            (a.work / st.name / STAGE_FILE).unlink()
        run_stage(st, a.work)
    res = collect(a.work, a)
    res["stages"] = {p.parent.name: json.loads(p.read_text()) for p in sorted(a.work.glob(f"*/{STAGE_FILE}"))}
    md = markdown(res, a, command_line("bench.redkitchen", argv))
    write_section(a.section, md, res, work=a.work, overwrite=a.overwrite)


if __name__ == "__main__":
    main()
