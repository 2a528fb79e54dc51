"""DFNet ablation on the synthetic scene at an equal time budget (paper table 4(b), fig. 6a).

Run: ``.venv/bin/python -m bench.ablation [--minutes 3] [--work runs/bench-apr] [--threads 1] [--clock process]
[--seeds N]``
(``--quick`` for a short smoke run). The synthetic scene and its NeRF-H are made in ``--work`` when absent (or pass
``--scene``/``--nerf``); every training run whose folder holds a finished ``metrics.json`` is reused, so an
interrupted benchmark continues. Writes the ``apr`` section of docs/benchmarks.md and docs/bench-apr.json.

Rows (CPU preset ``synthetic``; each run gets the same ``--minutes``, rendering included):
baseline (PoseNet-style: real images only); + render pairs with the plain triplet (eq. 3); + RVS;
+ in-triplet mining (= DFNet); DFNet with the ``official`` triplet distance; the collapse check (triplet
replaced by an MSE between real and rendered features); and baseline / DFNet on EfficientNet-B0.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from functools import partial
from pathlib import Path

import torch

from bench._report import ROOT, machine, write_section
from dfnet.checkpoint import load_checkpoint
from dfnet.config import preset
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.data.normalization import Normalization
from dfnet.evaluation.run_eval import evaluate_run
from dfnet.models.dfnet import load_dfnet
from dfnet.pipeline.parallel import run_side_by_side
from dfnet.runs import load_run
from dfnet.training.dfnet import train_dfnet
from dfnet.training.dfnet_config import PRESETS
from dfnet.training.losses import map_distance, roll_batch

VARIANTS: dict[str, dict] = {
    "baseline": dict(triplet="none", rvs=False, render_pairs=False),
    "pairs+plain": dict(triplet="plain", rvs=False),
    "pairs+plain+rvs": dict(triplet="plain", rvs=True),
    "dfnet (mining+rvs)": dict(triplet="mining", rvs=True),
    "dfnet, official distance": dict(triplet="mining", rvs=True, triplet_distance="official"),
    "collapse check (mse+rvs)": dict(triplet="mse", rvs=True),
    "baseline, efficientnet_b0": dict(
        triplet="none", rvs=False, render_pairs=False, backbone="efficientnet_b0", width_mult=0.5
    ),
    "dfnet, efficientnet_b0": dict(triplet="mining", rvs=True, backbone="efficientnet_b0", width_mult=0.5),
}


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name).strip("-").replace("--", "-")


def ensure_scene_and_nerf(work: Path, scene: Path | None, nerf: Path | None, nerf_steps: int):
    if scene is None:
        scene = work / "scene"
        if not (scene / "scene.json").is_file():
            from dfnet.data.synthetic import make_scene

            log(f"making the synthetic scene in {scene}")
            make_scene(scene)
    if nerf is None:
        nerf = work / "nerf"
        if not (nerf / "model.pt").is_file():
            from dfnet.training.nerf import train_nerf
            from dfnet.training.nerf_config import PRESETS as NERF_PRESETS

            log(f"training NeRF-H for {nerf_steps} steps in {nerf}")
            cfg = preset(NERF_PRESETS, "synthetic", steps=nerf_steps)
            train_nerf(scene, nerf, cfg, resume=(nerf / "checkpoint.pt").is_file())
    return scene, nerf


@torch.no_grad()
def feature_stats(run: Path, scene: Path, n: int = 32) -> dict:
    """Spread (mean per-channel std) and real-vs-rendered distances of the selected model's features,
    on training frames and their NeRF-H renders (``RUN/pairs.pt``)."""
    if not (run / "pairs.pt").is_file():
        return {}
    pairs = load_checkpoint(run / "pairs.pt")
    sc = load_scene(scene, normalization=Normalization.load(run / "normalization.json"))
    frames = load_frames(sc, "train", load_run(run, "dfnet").input_hw)
    pos = {name: i for i, name in enumerate(frames.names)}
    idx = torch.tensor([pos[name] for name in pairs["names"][:n]])
    model = load_dfnet(run, "cpu")
    real = torch.stack(model.extract_features(frames.images[idx], (0, 1, 2)))
    syn = torch.stack(model.extract_features(pairs["images"][:n], (0, 1, 2)))
    d_pos = map_distance(real, syn).mean().item()
    d_neg = map_distance(real, roll_batch(syn)).mean().item()
    spread = real.transpose(1, 2).flatten(2).std(-1).mean().item()
    return {"feature_spread": spread, "d_pos": d_pos, "d_neg": d_neg, "d_neg_over_d_pos": d_neg / max(d_pos, 1e-12)}


def _train(scene: Path, nerf: Path, out: Path, cfg) -> None:
    train_dfnet(scene, nerf, out, cfg, resume=(out / "checkpoint.pt").is_file(), progress=False)


def start_from_shorter(out: Path, shorter: Path) -> None:
    """Start ``out`` from a finished run of the same variant with a smaller budget. The budget only decides
    when a run stops (schedules and early stopping count epochs), and a resume is exact, so continuing the
    shorter run gives the run a from-scratch training with the larger budget would give. A run that
    stopped early, not on its budget, is already final."""
    if out.exists() or not (shorter / "metrics.json").is_file():
        return
    shutil.copytree(shorter, out)
    if json.loads((out / "metrics.json").read_text())["stop_reason"] == "time budget":
        (out / "metrics.json").unlink()


def train_pending(jobs: list[tuple[Path, dict]], scene: Path, nerf: Path, minutes: float, workers: int) -> None:
    """Train every ``(run folder, overrides)`` without a finished ``metrics.json``, ``workers`` side by side
    (one process and one torch thread each)."""
    todo = [
        (out, preset(PRESETS, "synthetic", minutes=minutes, **ov))
        for out, ov in jobs
        if not (out / "metrics.json").is_file()
    ]
    for out, _ in todo:
        log(f"training {out.name} for {minutes} min -> {out}")
    run_side_by_side([partial(_train, scene, nerf, out, cfg) for out, cfg in todo], threads=1, workers=workers)


def result(name: str, overrides: dict, out: Path, scene: Path) -> dict:
    m = json.loads((out / "metrics.json").read_text())
    ev = evaluate_run(out, "test", device="cpu")
    res = {
        "variant": name,
        "run": str(out),
        **overrides,
        "median_t_m": ev["median_t_m"],
        "median_r_deg": ev["median_r_deg"],
        "mean_t_m": ev["mean_t_m"],
        "mean_r_deg": ev["mean_r_deg"],
        "acc": ev["acc"],
        "ms_per_image": ev["ms_per_image"],
        "epochs": m["epochs"],
        "steps": m["steps"],
        "train_s": m["elapsed_s"],
        "render_s": m["render_s"],
        "best_epoch": m["best_epoch"],
        "stop_reason": m["stop_reason"],
        **feature_stats(out, scene),
    }
    log(f"{name}: {res['median_t_m']:.3f} m / {res['median_r_deg']:.2f} deg ({m['epochs']} epochs, {m['steps']} steps)")
    return res


def run_variant(name: str, overrides: dict, scene: Path, nerf: Path, work: Path, minutes: float) -> dict:
    """Train one variant in ``work`` (unless finished) and return its test result."""
    out = work / slug(name)
    train_pending([(out, overrides)], scene, nerf, minutes, workers=1)
    return result(name, overrides, out, scene)


def command(args) -> str:
    """The command line that reproduces a benchmark run (the options that differ from their defaults)."""
    parts = [
        f".venv/bin/python -m bench.ablation --minutes {args.minutes} --threads {args.threads} --clock {args.clock}"
    ]
    parts += ["--quick"] * args.quick
    parts += [
        f"--{k} {v}"
        for k, v in (("scene", args.scene), ("nerf", args.nerf), ("work", args.work))
        if v is not None and not (k == "work" and v == ROOT / "runs" / "bench-apr")
    ]
    if args.only:
        parts.append("--only " + " ".join(f'"{n}"' if " " in n else n for n in args.only))
    parts += [
        f"--{k.replace('_', '-')} {v:g}" if isinstance(v, float) else f"--{k.replace('_', '-')} {v}"
        for k, v in (
            ("seeds", args.seeds),
            ("extend_from", args.extend_from),
            ("parallel", args.parallel),
            ("section", args.section),
        )
        if v not in (None, 1, "apr")
    ]
    return " ".join(parts)


def markdown(rows: list[dict], args, scene: Path, nerf: Path) -> str:
    base = next((r for r in rows if r["variant"] == "baseline"), None)
    splits = load_scene(scene).splits
    lines = [
        f"## DFNet {'ablation' if len(rows) > len(SEEDED) else 'against the PoseNet-style baseline'} (synthetic "
        f"scene, CPU preset, equal {args.minutes:g}-minute budget)",
        "",
        f"Command: `{command(args)}`. Machine: {machine()}; torch threads {args.threads}; "
        f"{args.load_note}. Each row trains for the same {args.minutes} min of {args.clock} time (NeRF-H "
        f"rendering of pairs and "
        f"RVS views included) on the {len(splits['train'])}-frame training sequence (10% held out for "
        f"selection) and is evaluated on the {len(splits['test'])}-frame test sequence. NeRF-H: `{nerf}`.",
        "",
        "| variant | median t (m) | median r (deg) | vs baseline t / r | epochs | steps | render s | "
        "feat. spread | d_neg/d_pos |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        rel = (
            ""
            if base is None
            else f"{r['median_t_m'] / base['median_t_m']:.2f} / {r['median_r_deg'] / base['median_r_deg']:.2f}"
        )
        fs = f"{r['feature_spread']:.3f}" if "feature_spread" in r else "-"
        ratio = f"{r['d_neg_over_d_pos']:.2f}" if "d_neg_over_d_pos" in r else "-"
        lines.append(
            f"| {r['variant']} | {r['median_t_m']:.3f} | {r['median_r_deg']:.2f} | {rel} | {r['epochs']} | "
            f"{r['steps']} | {r['render_s']:.0f} | {fs} | {ratio} |"
        )
    lines += [
        "",
        "Feature spread: mean per-channel standard deviation of the selected model's features of 32 real "
        "training images (all three levels); d_pos / d_neg: mean per-location feature distance between a real "
        "image and its render at the same pose / at another frame's pose (the `paper` distance). A collapsed "
        "extractor has a small spread and d_neg/d_pos near 1.",
    ]
    return "\n".join(lines)


SEEDED = ("baseline", "dfnet (mining+rvs)")
"""The rows rerun with more seeds (``--seeds``): the headline comparison."""


def seeds_markdown(per_seed: list[dict]) -> str:
    """Per-seed baseline and DFNet medians, and the ratio of their means over the seeds."""
    lines = [
        "",
        f"Seeds (model initialisation, batch order, RVS draws), {len(per_seed)} of them; seed 0 is the table above:",
        "",
        "| seed | baseline t / r | DFNet t / r | DFNet / baseline t / r |",
        "|---|---|---|---|",
    ]
    for k, (b, d) in enumerate((r[SEEDED[0]], r[SEEDED[1]]) for r in per_seed):
        lines.append(
            f"| {k} | {b['median_t_m']:.3f} m / {b['median_r_deg']:.2f}° | {d['median_t_m']:.3f} m / "
            f"{d['median_r_deg']:.2f}° | {d['median_t_m'] / b['median_t_m']:.2f} / "
            f"{d['median_r_deg'] / b['median_r_deg']:.2f} |"
        )
    mean = {
        v: {k: sum(r[v][k] for r in per_seed) / len(per_seed) for k in ("median_t_m", "median_r_deg")} for v in SEEDED
    }
    b, d = mean[SEEDED[0]], mean[SEEDED[1]]
    lines.append(
        f"| mean | {b['median_t_m']:.3f} m / {b['median_r_deg']:.2f}° | {d['median_t_m']:.3f} m / "
        f"{d['median_r_deg']:.2f}° | **{d['median_t_m'] / b['median_t_m']:.2f} / "
        f"{d['median_r_deg'] / b['median_r_deg']:.2f}** |"
    )
    lines.append("")
    for v in SEEDED:
        runs = [r[v] for r in per_seed]
        early = [f"{r['train_s']:.0f} s" for r in runs if r.get("stop_reason") == "early stop"]
        if not early:
            lines.append(f"- {v}: every run used the whole budget.")
            continue
        which = "every run" if len(early) == len(runs) else f"{len(early)} of {len(runs)} runs"
        rest = "" if len(early) == len(runs) else "; the others used the whole budget"
        lines.append(
            f"- {v}: {which} stopped early (the validation loss no better for the preset's patience), "
            f"after {', '.join(early)}{rest}."
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=3.0, help="training budget per variant")
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "bench-apr")
    ap.add_argument("--scene", type=Path, default=None)
    ap.add_argument("--nerf", type=Path, default=None)
    ap.add_argument("--nerf-steps", type=int, default=1500, help="NeRF-H steps (CPU preset grid field)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: fastest for these small nets)")
    ap.add_argument(
        "--clock",
        choices=["wall", "process"],
        default="process",
        help="budget clock: process CPU time (robust to other jobs on a shared machine) or wall time",
    )
    ap.add_argument("--only", nargs="*", default=None, help="variant names to run (default: all)")
    ap.add_argument("--quick", action="store_true", help="0.25 min per variant, no EfficientNet rows")
    ap.add_argument("--load-note", default="machine shared with other jobs (timings pessimistic)")
    ap.add_argument("--no-write", action="store_true", help="do not touch docs/")
    ap.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="train the baseline and DFNet with this many seeds (0, 1, ...) and report their mean",
    )
    ap.add_argument(
        "--parallel",
        type=int,
        default=1,
        help="train this many runs side by side, one process and one torch thread each",
    )
    ap.add_argument(
        "--extend-from",
        type=float,
        default=None,
        metavar="MINUTES",
        help="start each run from the finished run of the same variant and seed with this smaller "
        "budget (in --work), instead of from scratch; gives the same result, in less time",
    )
    ap.add_argument("--section", default="apr", help="docs/benchmarks.md section to write")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.quick:
        args.minutes = 0.25
    args.work.mkdir(parents=True, exist_ok=True)
    scene, nerf = ensure_scene_and_nerf(args.work, args.scene, args.nerf, args.nerf_steps)
    names = args.only or [n for n in VARIANTS if not (args.quick and "efficientnet" in n)]
    work = args.work / f"{args.minutes:g}min"
    jobs = [(n, {**VARIANTS[n], "budget_clock": args.clock}, work / slug(n)) for n in names]
    if args.seeds > 1:
        jobs += [
            (n, {**VARIANTS[n], "seed": k, "budget_clock": args.clock}, work / f"seed{k}" / slug(n))
            for k in range(1, args.seeds)
            for n in SEEDED
        ]
    if args.extend_from is not None:
        for _, _, out in jobs:
            start_from_shorter(out, args.work / f"{args.extend_from:g}min" / out.relative_to(work))
    train_pending([(out, ov) for _, ov, out in jobs], scene, nerf, args.minutes, args.parallel)
    results = [result(n, ov, out, scene) for n, ov, out in jobs]
    rows = results[: len(names)]
    md = markdown(rows, args, scene, nerf)
    per_seed = []
    if args.seeds > 1:
        by_name = {r["variant"]: r for r in rows}
        extra = iter(results[len(names) :])
        per_seed = [{n: by_name[n] for n in SEEDED}] + [{n: next(extra) for n in SEEDED} for _ in range(1, args.seeds)]
        md += "\n" + seeds_markdown(per_seed)
    print(md)
    if not args.no_write:
        write_section(
            args.section,
            md,
            {
                "minutes": args.minutes,
                "threads": args.threads,
                "machine": machine(),
                "scene": str(scene),
                "nerf": str(nerf),
                "rows": rows,
                "seeds": per_seed,
            },
        )


if __name__ == "__main__":
    main()
