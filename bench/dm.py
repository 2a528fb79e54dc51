"""Direct feature matching benchmark on the synthetic scene (CPU preset).

Run: ``.venv/bin/python -m bench.dm [--work bench-out/dm] [--minutes 1.5]`` (reuse runs with ``--nerf``,
``--nerf-frame``, ``--dfnet``; ``--quick`` for a short smoke run). Stages whose output folder exists
are reused, so an interrupted run continues. Writes docs/bench-SECTION.json and docs/SECTION_offset_curve.png
(``--section``, default ``dm``: one variant of the benchmark, such as another scene or DFNet run) and then
rebuilds the ``dm`` section of docs/benchmarks.md from every saved variant, one column each (VARIANTS);
``--render-only`` only rebuilds it.

1. L_dm against pose offset (paper fig. 5) for the feature loss (both cosine forms) and the photometric
   loss, under exposure changes of the query.
2. Table 4(b) rows at equal fine-tuning budget (clean protocol: the unlabeled sequence, never the test
   one): DFNet; + DFM (frame-code NeRF-W); + DFM (NeRF-H); photometric + NeRF-H; and the cosine forms.
3. Table 6(a) rows: feature levels F, F+M, F+M+C.
4. Test-time refinement: ``--refine N`` gains (median error before/after, ms per image) and the
   learning rates picked by measurement.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from functools import partial
from pathlib import Path

import torch

from bench._report import (
    ROOT,
    add_section_args,
    command_line,
    heading,
    load_results,
    machine,
    results_path,
    save_results,
    table,
    write_markdown,
)
from bench.dm_curves import monotone_prefix, offset_losses, plot_curves
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.data.splits import evenly_spread
from dfnet.evaluation.metrics import summarize_errors
from dfnet.geometry import error_medians, pose_errors
from dfnet.localization.localize import RunLocalizer
from dfnet.localization.matching import MatchingConfig
from dfnet.localization.refine import RefineConfig, refine_config_for_run
from dfnet.pipeline.parallel import run_side_by_side
from dfnet.runs import load_run
from dfnet.training.finetune import finetune
from dfnet.training.finetune_config import PRESETS, FinetuneConfig


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def ensure_scene(work: Path, quick: bool) -> Path:
    from dfnet.data.synthetic import make_scene

    out = work / "scene"
    if not (out / "TestSplit.txt").exists():
        log("making the synthetic scene")
        kw = {"n_train": 60, "n_test": 30, "n_unlabeled": 30} if quick else {}
        make_scene(out, overwrite=True, **kw)
    return out


def ensure_nerf(scene: Path, out: Path, appearance: str, minutes: float) -> Path:
    from dfnet.training.nerf import train_nerf
    from dfnet.training.nerf_config import PRESETS as NERF_PRESETS

    if not (out / "model.pt").exists():
        log(f"training NeRF ({appearance}) for {minutes} min")
        cfg = dataclasses.replace(NERF_PRESETS["synthetic"], appearance=appearance, minutes=minutes)
        train_nerf(scene, out, cfg, progress=False)
    return out


def ensure_dfnet(scene: Path, nerf: Path, out: Path, minutes: float) -> Path:
    from dfnet.training.dfnet import train_dfnet
    from dfnet.training.dfnet_config import PRESETS as APR_PRESETS

    if not (out / "model.pt").exists():
        log(f"training DFNet for {minutes} min")
        train_dfnet(scene, nerf, out, dataclasses.replace(APR_PRESETS["synthetic"], minutes=minutes), progress=False)
    return out


def errors_on(run: Path, scene: Path, split: str) -> dict:
    """Median/mean errors of a run's network on a split (APR frame = metric frame up to a rigid map)."""
    loc = RunLocalizer(run)
    frames = load_frames(load_scene(scene, normalization=loc.normalization), split, loc.hw).to(loc.device)
    pred = torch.cat([loc.predict_apr(frames.images[i : i + 32]) for i in range(0, len(frames), 32)])
    t, r = pose_errors(pred.cpu(), frames.world_from_cam_apr.cpu())
    s = summarize_errors(t.numpy(), r.numpy())
    return {k: s[k] for k in ("median_t_m", "median_r_deg", "mean_t_m", "mean_r_deg", "n")}


def run_summary(run: Path) -> dict:
    """How a DFNet run was trained (its config.json and metrics.json), for the section's header."""
    cfg = load_run(run, "dfnet").config
    m = json.loads((run / "metrics.json").read_text())
    keys = ("backbone", "width_mult", "weights", "lr", "minutes", "budget_clock")
    return {**{k: cfg[k] for k in keys}, "steps": m["steps"], "stop_reason": m["stop_reason"]}


def _finetune(dfnet: Path, nerf: Path, scene: Path, out: Path, cfg: FinetuneConfig) -> None:
    log(f"fine-tuning {out.name}")
    finetune(dfnet, nerf, scene, out, cfg, resume=(out / "checkpoint.pt").exists())


def finetune_result(out: Path, scene: Path) -> dict:
    m = json.loads((out / "metrics.json").read_text())
    return {
        "run": str(out),
        "steps": m["steps"],
        "holdout_loss": [m["initial_holdout_loss"], m["best_holdout_loss"]],
        "best_step": m["best_step"],
        "test": errors_on(out, scene, "test"),
        "unlabeled": errors_on(out, scene, "unlabeled"),
    }


def refine_gains(
    run: Path,
    scene: Path,
    n_frames: int,
    steps: tuple[int, ...],
    cfgs: dict[str, RefineConfig],
    render_scale: float | None = None,
    from_truth: bool = False,
) -> dict:
    """Median error before/after ``N`` refinement steps on evenly spread test frames, and ms per image; the
    renders at the run's own size or at ``render_scale`` of the input size. ``from_truth`` starts at the true
    poses instead of the run's predictions: where each loss's minimum lies."""
    loc = RunLocalizer(run)
    frames = load_frames(load_scene(scene, normalization=loc.normalization), "test", loc.hw).to(loc.device)
    idx = evenly_spread(len(frames), n_frames)
    images, gt = frames.images[idx], frames.world_from_cam_apr[idx]
    k, hist = frames.intrinsics[idx], frames.histograms[idx]
    init = gt if from_truth else loc.predict_apr(images)
    t0, r0 = pose_errors(init.cpu(), gt.cpu())
    before = error_medians(t0, r0)
    res: dict = {"n_frames": len(idx), "before": {"median_t_m": before[0], "median_r_deg": before[1]}, "runs": []}
    for cname, rc in cfgs.items():
        # the setting's rates and update with the run's own matching, of the kind the setting names
        own = refine_config_for_run(loc.info, rc.matching.matching, render_scale)
        loc.refine_config = dataclasses.replace(rc, matching=own.matching)
        for n in steps:
            t_start = time.perf_counter()
            out = loc.refine(images, init, k, hist, n)
            ms = (time.perf_counter() - t_start) * 1000 / len(idx)
            median_t, median_r = error_medians(*pose_errors(out.world_from_cam_apr.cpu(), gt.cpu()))
            res["runs"].append(
                {
                    "config": cname,
                    "lr_rot": rc.lr_rot,
                    "lr_trans": rc.lr_trans,
                    "steps": n,
                    "median_t_m": median_t,
                    "median_r_deg": median_r,
                    "loss": [float(out.initial_loss.mean()), float(out.loss.mean())],
                    "ms_per_image": round(ms, 1),
                }
            )
            log(f"refine {run.name} {cname} N={n}: {res['runs'][-1]}")
    return res


VARIANTS = {
    "dm": "route walk",
    "dm-imagenet": "ImageNet VGG16",
    "dm-unl-test": "unlabeled on the test walk",
    "dm-unl-occluded": "occluded unlabeled",
}
"""The benchmark's saved variants (``--section`` of each run, so docs/bench-SECTION.json) and their column
headings in the ``dm`` section, in column order. A section not listed here gets a column after these, headed
by its ``--title``."""


def _pose(e: dict, key: str = "median") -> str:
    return f"{e[f'{key}_t_m']:.3f} m / {e[f'{key}_r_deg']:.2f}°"


def _errors(e: dict | None) -> str:
    return "-" if e is None else f"{_pose(e)} (mean {_pose(e, 'mean')})"


def _dfnet_run(r: dict | None) -> str:
    if not r:
        return "-"
    return (
        f"{r['backbone']} at width {r['width_mult']}, initial weights `{r['weights']}`, Adam {r['lr']:g}, "
        f"{r['minutes']:g} min of {r['budget_clock']} time ({r['steps']} steps, stopped by {r['stop_reason']})"
    )


def saved_variants() -> dict[str, dict]:
    """Every saved result of this benchmark: the sections of VARIANTS, then any other docs/bench-dm-*.json
    of this benchmark (the research scripts' files, which lack its keys, are skipped)."""
    others = sorted(p.stem.removeprefix("bench-") for p in (ROOT / "docs").glob("bench-dm-*.json"))
    found = load_results(list(dict.fromkeys([*VARIANTS, *others])), has=("finetune", "curves", "dfnet"))
    return {name: {**res, "section": name} for name, res in found.items()}


def _column(name: str, res: dict) -> str:
    return VARIANTS.get(name) or res.get("title") or name


def markdown(variants: dict[str, dict]) -> str:
    """The ``dm`` section: one column per saved variant."""
    cols = {name: _column(name, res) for name, res in variants.items()}
    vs = list(variants.values())
    names = {k: v for res in vs for k, v in res["ablation_names"].items()}
    lines = [
        heading("Direct feature matching (DFNet_dm, refinement, L_dm vs offset)"),
        "",
        "Synthetic scene, CPU preset, clean protocol (unlabeled = the scene's third sequence; test never "
        "trained on). One column per variant: the scene's unlabeled walk or the DFNet run differs. Each column "
        "is docs/bench-SECTION.json, written by its command below; `python -m bench.dm --render-only` "
        "rebuilds this section from those files, so rerunning one variant updates its column.",
        "",
        *table(
            ["variant", "section", "machine", "fine-tuning budget (each)", "DFNet run"],
            [
                [
                    cols[n],
                    f"`{n}`",
                    r["machine"],
                    f"{r['minutes']} min of {r.get('clock', 'wall')} time",
                    _dfnet_run(r.get("dfnet_run")),
                ]
                for n, r in variants.items()
            ],
        ),
        "",
    ]
    for n, r in variants.items():
        note = f" {r['load_note']}" if r.get("load_note") else ""
        refine = ""
        if r.get("refine_command"):
            rnote = f" {r['refine_load_note']}" if r.get("refine_load_note") else ""
            refine = f" Refinement tables rerun with `{r['refine_command']}` on the same runs.{rnote}"
        what = f" ({r['title']})" if r.get("title") else ""
        lines.append(f"- {cols[n]}{what}: `{r.get('command', 'python -m bench.dm')}`.{note}{refine}")
    header = ["method", *cols.values()]

    def rows(split: str) -> list[list[str]]:
        out = [["DFNet", *(_errors(r["dfnet"][split]) for r in vs)]]
        return out + [
            [name, *(_errors(r["finetune"][k][split]) if k in r["finetune"] else "-" for r in vs)]
            for k, name in names.items()
        ]

    def holdout(f: dict | None) -> str:
        if f is None:
            return "-"
        return f"{f['holdout_loss'][0]:.4f} -> {f['holdout_loss'][1]:.4f} (step {f['best_step']} of {f['steps']})"

    lines += [
        "",
        "### Table 4(b)-style ablation (test sequence; median, mean in parentheses)",
        "",
        *table(header, rows("test")),
        "",
        "Exposure-varied unlabeled frames (what the fine-tuning saw, labels only for this report):",
        "",
        *table(header, rows("unlabeled")),
        "",
        "Held-out matching loss (the selection signal) at step 0 and at the selected step:",
        "",
        *table(header, [[name, *(holdout(r["finetune"].get(k)) for r in vs)] for k, name in names.items()]),
        "",
        "### Table 6(a)-style feature levels (test)",
        "",
        *table(
            ["levels", *cols.values()],
            [
                [name, *(_errors(r["finetune"][k]["test"]) if k in r["finetune"] else "-" for r in vs)]
                for k, name in (("feature", "F"), ("levels01", "F+M"), ("levels012", "F+M+C"))
            ],
        ),
    ]
    for run in dict.fromkeys(k for r in vs for k in r.get("refine", {})):
        refs = [r.get("refine", {}).get(run) for r in vs]
        settings = dict.fromkeys((x["config"], x["steps"]) for ref in refs if ref for x in ref["runs"])

        def after(ref: dict | None, setting: tuple) -> str:
            x = next((x for x in ref["runs"] if (x["config"], x["steps"]) == setting), None) if ref else None
            if x is None:
                return "-"
            loss = f"{x['loss'][0]:.4f} -> {x['loss'][1]:.4f}"
            return f"{x['median_t_m']:.3f} m / {x['median_r_deg']:.2f}° ({loss}, {x['ms_per_image']} ms)"

        lines += [
            "",
            f"### Test-time refinement of {run}",
            "",
            "Median after N steps (matching loss before -> after, ms per image), by update and lr_rot / lr_trans.",
            "",
            *table(
                ["update, lr_rot / lr_trans, N", *cols.values()],
                [
                    ["test frames", *(str(ref["n_frames"]) if ref else "-" for ref in refs)],
                    [
                        "before",
                        *(
                            f"{ref['before']['median_t_m']:.3f} m / {ref['before']['median_r_deg']:.2f}°"
                            if ref
                            else "-"
                            for ref in refs
                        ),
                    ],
                    *([f"{c}, N = {k}", *(after(ref, (c, k)) for ref in refs)] for c, k in settings),
                ],
            ),
        ]

    def monotone(c: dict) -> str:
        return (
            f"up to {c['trans_m'][c['mono_upto']]} m and {c['rot_deg'][c['mono_upto']]}° for every exposure: "
            f"translation {c['monotone']['trans']}, rotation {c['monotone']['rot']}"
        )

    lines += [
        "",
        "### L_dm against pose offset (paper fig. 5)",
        "",
        *table(
            ["", *cols.values()],
            [
                ["curves", *(f"![loss vs offset, {cols[n]}]({curve_png(r).name})" for n, r in variants.items())],
                ["feature loss (per_channel) monotone", *(monotone(r["curves"]) for r in vs)],
            ],
        ),
    ]
    return "\n".join(lines)


ABLATION = {
    "feature": "DFNet_dm: + DFM (NeRF-H), per_channel cosine, level F",
    "nerfw": "+ DFM (frame-code NeRF-W)",
    "photometric": "photometric + NeRF-H (Direct-PN+U style)",
    "per_pixel": "+ DFM (NeRF-H), per_pixel cosine",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=ROOT / "bench-out" / "dm")
    ap.add_argument("--minutes", type=float, default=1.5, help="fine-tuning budget per variant")
    ap.add_argument("--nerf", type=Path, help="existing NeRF-H run (histogram appearance)")
    ap.add_argument("--nerf-frame", type=Path, help="existing frame-code NeRF-W run")
    ap.add_argument("--dfnet", type=Path, help="existing DFNet run")
    ap.add_argument("--scene", type=Path, help="existing synthetic scene")
    ap.add_argument("--nerf-minutes", type=float, default=5.0)
    ap.add_argument("--dfnet-minutes", type=float, default=2.0)
    ap.add_argument("--refine-frames", type=int, default=10)
    ap.add_argument("--skip", nargs="*", default=[], help="finetune variants to skip (e.g. nerfw levels012)")
    ap.add_argument("--quick", action="store_true", help="tiny budgets (a smoke run, numbers meaningless)")
    ap.add_argument("--load-note", default="", help="note on machine load, printed with the results")
    ap.add_argument("--threads", type=int, help="torch threads (1 is much faster on a CPU shared with other jobs)")
    ap.add_argument("--refine-steps", type=int, nargs="+", default=[10, 30, 50], help="refinement step counts N")
    ap.add_argument(
        "--clock",
        choices=["wall", "process"],
        default="wall",
        help="fine-tuning budget clock: wall time, or process CPU time (fair on a shared machine)",
    )
    ap.add_argument(
        "--parallel",
        type=int,
        default=1,
        help="fine-tune this many variants side by side, one process and one torch thread each",
    )
    ap.add_argument(
        "--keep-refine",
        action="store_true",
        help="reuse the refinement tables of docs/bench-dm.json when they are of the same DFNet run",
    )
    ap.add_argument(
        "--render-only",
        action="store_true",
        help="only rebuild the dm section of docs/benchmarks.md from the saved docs/bench-dm*.json",
    )
    ap.add_argument(
        "--refine-only", action="store_true", help="rerun only the refinement tables on the runs of the saved results"
    )
    add_section_args(ap, "dm")
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    if a.render_only:
        render()
        return
    if a.refine_only:
        res = {**json.loads(results_path(a.section).read_text()), "section": a.section}
        res["refine"] = refine_all(res, a.refine_frames, tuple(a.refine_steps), a.parallel)
        res["refine_load_note"] = a.load_note
        res["refine_command"] = command_line("bench.dm", sys.argv[1:], drop=("--load-note", "--title"))
        _save(res)
        return
    if a.quick:
        a.minutes, a.nerf_minutes, a.dfnet_minutes, a.refine_frames = 0.2, 0.5, 0.3, 4
    saved = results_path(a.section)
    prev = json.loads(saved.read_text()) if a.keep_refine and saved.exists() else {}  # before it is rewritten
    work = a.work
    work.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    scene = a.scene or ensure_scene(work, a.quick)
    nerf = a.nerf or ensure_nerf(scene, work / "nerf-h", "histogram", a.nerf_minutes)
    dfnet = a.dfnet or ensure_dfnet(scene, nerf, work / "dfnet", a.dfnet_minutes)
    res: dict = {
        "section": a.section,
        "title": a.title,
        "machine": machine(),
        "minutes": a.minutes,
        "clock": a.clock,
        "load_note": a.load_note,
        "ablation_names": ABLATION,
        "command": command_line("bench.dm", sys.argv[1:], drop=("--load-note", "--title")),
        "runs": {"scene": str(scene), "nerf": str(nerf), "dfnet": str(dfnet)},
    }

    log("loss-vs-offset curves")
    loc = RunLocalizer(dfnet, nerf_run=nerf)
    frames = load_frames(load_scene(scene, normalization=loc.normalization), "test", loc.hw).to(loc.device)
    curves = offset_losses(
        loc.model,
        loc.renderer,
        frames,
        n_frames=4 if a.quick else 8,
        n_dirs=2 if a.quick else 3,
        render_scale=loc.refine_config.matching.render_scale,
    )
    mono_upto = 3  # 0.1 m and 5 degrees
    curves["mono_upto"] = mono_upto
    from bench.dm_curves import EXPOSURES

    curves["monotone"] = {
        kind: all(monotone_prefix(curves[e]["feature per_channel"][kind], mono_upto) for e in EXPOSURES)
        for kind in ("trans", "rot")
    }
    res["curves"] = curves
    plot_curves(curves, curve_png(res))
    res["dfnet"] = {"test": errors_on(dfnet, scene, "test"), "unlabeled": errors_on(dfnet, scene, "unlabeled")}
    res["dfnet_run"] = run_summary(dfnet)
    log(f"DFNet: {res['dfnet']}")

    base = dataclasses.replace(PRESETS["demo"], minutes=a.minutes, budget_clock=a.clock)
    variants = {
        "feature": (nerf, base),
        "photometric": (nerf, dataclasses.replace(base, matching="photometric")),
        "per_pixel": (nerf, dataclasses.replace(base, cosine="per_pixel")),
        "levels01": (nerf, dataclasses.replace(base, levels=(0, 1))),
        "levels012": (nerf, dataclasses.replace(base, levels=(0, 1, 2))),
    }
    if "nerfw" not in a.skip:
        variants["nerfw"] = (a.nerf_frame or ensure_nerf(scene, work / "nerf-w", "frame", a.nerf_minutes), base)
    names = [n for n in variants if n not in a.skip]
    todo = [
        partial(_finetune, dfnet, variants[n][0], scene, work / f"dm-{n}", variants[n][1])
        for n in names
        if not (work / f"dm-{n}" / "metrics.json").exists()
    ]
    run_side_by_side(todo, threads=1, workers=a.parallel)
    res["finetune"] = {n: finetune_result(work / f"dm-{n}", scene) for n in names}
    for n in names:
        log(f"{n}: {res['finetune'][n]['test']}")
    _save(res)

    if "refine" in prev and prev["runs"]["dfnet"] == str(dfnet):
        log("keeping the saved refinement tables (same DFNet run)")
        res["refine"] = prev["refine"]
    else:
        res["refine"] = refine_all(res, a.refine_frames, tuple(a.refine_steps), a.parallel)
    _save(res)
    log("done")


REFINE_CONFIGS = {
    "centre 0.01 / 0.01": RefineConfig(lr_rot=0.01, lr_trans=0.01, pivot=False),
    "pivot 0.01 / 0.03": RefineConfig(lr_rot=0.01, lr_trans=0.03, pivot=True),
    "pivot 0.01 / 0.03, photometric": RefineConfig(
        lr_rot=0.01, lr_trans=0.03, pivot=True, matching=MatchingConfig(matching="photometric")
    ),
}
"""The refinement settings compared: the update about the camera centre at the earlier default rates, and
the pivot update (rotation about the median rendered depth) at the rates that won on 10 frames (of
centre 0.01 / 0.01, 0.003 / 0.003, 0.01 / 0.1 and pivot 0.01 / 0.01, 0.01 / 0.03, 0.003 / 0.03), with the
feature loss (the run's own levels and cosine) and with the photometric loss at the same render size."""

REFINE_BY_MATCHING = {
    "feature": REFINE_CONFIGS["pivot 0.01 / 0.03"],
    "photometric": REFINE_CONFIGS["pivot 0.01 / 0.03, photometric"],
}
"""The pivot setting of each matching kind: what the real-scene refinement stages run (``bench.redkitchen``,
``bench.research.refine_floor``)."""


def refine_all(res: dict, n_frames: int, steps: tuple[int, ...] = (10, 30, 50), parallel: int = 1) -> dict:
    """Refinement of the DFNet run and of the feature DFNet_dm run, every setting of REFINE_CONFIGS
    (``parallel`` > 1: the runs side by side, one thread each)."""
    runs = {"dfnet": Path(res["runs"]["dfnet"])}
    if "feature" in res["finetune"]:
        runs["dfnet_dm"] = Path(res["finetune"]["feature"]["run"])
    scene = Path(res["runs"]["scene"])
    jobs = [partial(refine_gains, run, scene, n_frames, steps, REFINE_CONFIGS) for run in runs.values()]
    done = run_side_by_side(jobs, threads=1, workers=parallel)
    return dict(zip(runs, done, strict=True))


def curve_png(res: dict) -> Path:
    """docs/SECTION_offset_curve.png (docs/dm_offset_curve.png for the ``dm`` section)."""
    return ROOT / "docs" / f"{res.get('section', 'dm')}_offset_curve.png"


def _save(res: dict) -> None:
    """Save this variant's results and rebuild the ``dm`` section from every saved variant."""
    save_results(res.get("section", "dm"), res)
    if "curves" in res and "dfnet" in res:
        render()


def render() -> None:
    """The ``dm`` section from docs/bench-dm*.json (the per-variant sections it replaces are removed)."""
    variants = saved_variants()
    write_markdown("dm", markdown(variants), drop=tuple(variants))


if __name__ == "__main__":
    main()
