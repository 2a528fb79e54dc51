"""How much can fine-tuning on the unlabeled sequence lower the test error at all? (clean protocol)

Run: ``.venv/bin/python -m bench.research.dm_ceiling --dfnet RUN --nerf NERF_RUN --scene SCENE``. Writes
docs/bench-SECTION.json (``--section``, default ``dm-ceiling``: one variant) and rebuilds the ``dm-ceiling``
section of docs/benchmarks.md from every saved variant, one column each (VARIANTS); ``--render-only`` only
rebuilds it.

DFNet_dm learns from the unlabeled frames through the matching loss, so however good the loss, it can do
no better than fine-tuning on those frames with their poses known. This benchmark fine-tunes a copy of the
DFNet run's pose regressor (BatchNorm frozen, as DFNet_dm) on the unlabeled sequence with the pose loss
against (a) poses found by per-image photometric refinement from the regressor's predictions (no labels;
pseudo-labels) and (b) the true poses (labels this protocol never has: the ceiling), and reports the test
median as it trains. It also asks whether lowering L_dm moves the poses toward the truth at all from
where the regressor starts: DFNet_dm's own steps (feature matching, the paper's rate) on a few unlabeled
frames only, with the loss and the pose error of those same frames as it fits them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from bench._report import (
    ROOT,
    add_section_args,
    command_line,
    heading,
    load_results,
    machine,
    save_results,
    table,
    write_markdown,
)
from dfnet.data.frames import Frames, load_frames
from dfnet.data.loading import load_scene
from dfnet.data.splits import evenly_spread
from dfnet.geometry import error_medians, pose12_from_matrix, pose_errors
from dfnet.localization.localize import RunLocalizer
from dfnet.localization.refine import refine_config_for_run
from dfnet.models.dfnet import load_dfnet
from dfnet.training.finetune import trainable_models
from dfnet.training.finetune_config import FinetuneConfig, matching_config
from dfnet.training.finetune_step import batch_loss, finetune_step, freeze_batchnorm, predicted_pose


def medians(pred: torch.Tensor, gt: torch.Tensor) -> list[float]:
    median_t, median_r = error_medians(*pose_errors(pred, gt))
    return [round(median_t, 3), round(median_r, 2)]


def pseudo_labels(loc: RunLocalizer, frames: Frames, steps: int, batch: int = 20) -> torch.Tensor:
    """Poses of ``frames`` after ``steps`` of photometric refinement from the regressor's predictions."""
    loc.refine_config = refine_config_for_run(loc.info, "photometric")
    init = loc.predict_apr(frames.images)
    return torch.cat(
        [
            loc.refine(frames.images[s], init[s], frames.intrinsics[s], frames.histograms[s], steps).world_from_cam_apr
            for s in (slice(i, i + batch) for i in range(0, len(frames), batch))
        ]
    )


def fine_tune_on(
    run: Path,
    frames: Frames,
    targets: torch.Tensor,
    test: Frames,
    lr: float,
    epochs: int,
    every: int = 5,
    seed: int = 0,
) -> list[dict]:
    """Pose-loss fine-tuning of the run's regressor on ``frames`` toward ``targets`` (B, 3, 4); the test
    medians every ``every`` epochs."""
    model = load_dfnet(run, "cpu")
    model.train()
    freeze_batchnorm(model)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr)
    goal = pose12_from_matrix(targets).float()
    g = torch.Generator().manual_seed(seed)

    def on_test() -> list[float]:
        model.eval()
        with torch.no_grad():
            pred = torch.cat([predicted_pose(model, test.images[i : i + 32]) for i in range(0, len(test), 32)])
        model.train()
        freeze_batchnorm(model)
        return medians(pred, test.world_from_cam_apr)

    curve = [{"epoch": 0, "test": on_test()}]
    for epoch in range(1, epochs + 1):
        perm = torch.randperm(len(frames), generator=g)
        for i in range(0, len(frames), 4):
            idx = perm[i : i + 4]
            loss = torch.nn.functional.mse_loss(model.predict_pose(frames.images[idx]), goal[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
        if epoch % every == 0:
            curve.append({"epoch": epoch, "test": on_test()})
    return curve


def fit_few(
    loc: RunLocalizer, frames: Frames, n: int, steps: int, lr: float = 1e-5, every: int = 100, seed: int = 0
) -> list[dict]:
    """DFNet_dm's feature-matching steps (batch 1) on ``n`` evenly spread ``frames`` only: their mean L_dm and
    median pose error every ``every`` steps (the frames it trains on, so this measures the loss, not
    generalisation)."""
    cfg = FinetuneConfig(lr=lr, render_scale=loc.refine_config.matching.render_scale)
    extractor, model, params = trainable_models(loc.run, cfg, "cpu")
    mc = matching_config(cfg)
    sub = torch.tensor(evenly_spread(len(frames), n))
    opt = torch.optim.Adam(params, lr=lr)
    g = torch.Generator().manual_seed(seed)

    def record(step: int) -> dict:
        model.eval()
        with torch.no_grad():
            loss = float(batch_loss(model, extractor, loc.renderer, frames, sub, mc).mean())
            err = medians(predicted_pose(model, frames.images[sub]), frames.world_from_cam_apr[sub])
        model.train()
        freeze_batchnorm(model)
        return {"step": step, "loss": round(loss, 4), "median": err}

    curve = [record(0)]
    for step in range(1, steps + 1):
        finetune_step(
            model, extractor, loc.renderer, frames, sub[torch.randint(len(sub), (1,), generator=g)], mc, opt, params
        )
        if step % every == 0:
            curve.append(record(step))
    return curve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dfnet", type=Path)
    ap.add_argument("--nerf", type=Path)
    ap.add_argument("--scene", type=Path)
    ap.add_argument("--refine-steps", type=int, default=50)
    ap.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate of the pose-loss fine-tuning")
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--fit-frames", type=int, default=8, help="frames of the L_dm fitting check")
    ap.add_argument("--fit-steps", type=int, default=400, help="DFNet_dm steps of the L_dm fitting check")
    add_section_args(ap, "dm-ceiling")
    ap.add_argument("--note", default="", help="where the runs come from, printed with the results")
    ap.add_argument(
        "--render-only",
        action="store_true",
        help="only rebuild the dm-ceiling section from the saved docs/bench-dm-ceiling*.json",
    )
    a = ap.parse_args()
    if a.render_only:
        render()
        return
    if not (a.dfnet and a.nerf and a.scene):
        ap.error("--dfnet, --nerf and --scene are required (except with --render-only)")
    torch.set_num_threads(1)
    t0 = time.process_time()
    loc = RunLocalizer(a.dfnet, "cpu", nerf_run=a.nerf)
    scene = load_scene(a.scene, normalization=loc.normalization)
    unlabeled, test = load_frames(scene, "unlabeled", loc.hw), load_frames(scene, "test", loc.hw)
    before = medians(loc.predict_apr(unlabeled.images), unlabeled.world_from_cam_apr)
    labels = pseudo_labels(loc, unlabeled, a.refine_steps)
    res = {
        "machine": machine(),
        "dfnet": str(a.dfnet),
        "lr": a.lr,
        "epochs": a.epochs,
        "refine_steps": a.refine_steps,
        "unlabeled_before": before,
        "pseudo_labels": medians(labels, unlabeled.world_from_cam_apr),
        "pseudo": fine_tune_on(a.dfnet, unlabeled, labels, test, a.lr, a.epochs),
        "true": fine_tune_on(a.dfnet, unlabeled, unlabeled.world_from_cam_apr, test, a.lr, a.epochs),
        "fit": fit_few(loc, unlabeled, a.fit_frames, a.fit_steps),
        "cpu_s": round(time.process_time() - t0),
    }
    res.update(
        command=command_line("bench.research.dm_ceiling", sys.argv[1:], drop=("--note",)),
        note=a.note,
        title=a.title,
        n_unlabeled=len(unlabeled),
        fit_frames=a.fit_frames,
    )
    save_results(a.section, res)
    render()


VARIANTS = {
    "dm-ceiling": "route walk",
    "dm-ceiling-unl-test": "unlabeled on the test walk",
    "dm-ceiling-demo": "the demo's DFNet",
    "dm-ceiling-redkitchen": "redkitchen s0, lr 1e-4",
    "dm-ceiling-redkitchen-lr1e-5": "redkitchen s0",
    "dm-ceiling-redkitchen-s1-lr1e-5": "redkitchen s1",
    "dm-ceiling-redkitchen-s2-lr1e-5": "redkitchen s2",
}
"""The saved variants (``--section`` of each run, so docs/bench-SECTION.json) and their column headings in
the ``dm-ceiling`` section, in column order; another saved docs/bench-dm-ceiling-*.json gets a column after
these, headed by its ``--title``."""


def render() -> None:
    """The ``dm-ceiling`` section from docs/bench-dm-ceiling*.json (the per-variant sections it replaces are
    removed)."""
    others = sorted(p.stem.removeprefix("bench-") for p in (ROOT / "docs").glob("bench-dm-ceiling-*.json"))
    variants = load_results(list(dict.fromkeys([*VARIANTS, *others])), has=("pseudo", "true", "fit"))
    write_markdown("dm-ceiling", markdown(variants), drop=tuple(variants))


def _pose(m: list[float]) -> str:
    return f"{m[0]:.3f} m / {m[1]:.2f}°"


def markdown(variants: dict[str, dict]) -> str:
    """The ``dm-ceiling`` section: one column per saved variant (two for the epoch table)."""
    cols = {n: VARIANTS.get(n) or r.get("title") or n for n, r in variants.items()}
    vs = list(variants.values())
    lines = [
        heading("Fine-tuning on the unlabeled sequence: what it can reach at most"),
        "",
        "The DFNet run's pose regressor (BatchNorm frozen) fine-tuned on the unlabeled frames with the pose "
        "loss (batch 4) toward pseudo-labels from photometric refinement of its own predictions, or toward "
        "their true poses (which the clean protocol never has). One column per variant; each is "
        "docs/bench-SECTION.json, written by its command below; `python -m bench.research.dm_ceiling "
        "--render-only` rebuilds this section from those files.",
        "",
        *table(
            [
                "variant",
                "section",
                "machine, CPU time",
                "unlabeled frames",
                "Adam lr, epochs",
                "refinement steps",
                "unlabeled median before",
                "pseudo-labels",
            ],
            [
                [
                    cols[n],
                    f"`{n}`",
                    f"{r['machine']}; one thread, {r['cpu_s']} CPU-s",
                    str(r.get("n_unlabeled", "-")),
                    f"{r['lr']:g}, {r['epochs']}",
                    str(r["refine_steps"]),
                    _pose(r["unlabeled_before"]),
                    _pose(r["pseudo_labels"]),
                ]
                for n, r in variants.items()
            ],
        ),
        "",
    ]
    for n, r in variants.items():
        what = f" ({r['title']})" if r.get("title") else ""
        note = f" {r['note']}" if r.get("note") else ""
        lines.append(f"- {cols[n]}{what}: `{r.get('command', 'python -m bench.research.dm_ceiling')}`.{note}")
    epochs = list(dict.fromkeys(p["epoch"] for r in vs for p in r["pseudo"]))

    def at(curve: list[dict], key: str, value: int) -> str:
        x = next((x for x in curve if x[key] == value), None)
        return "-" if x is None else _pose(x["test"])

    lines += [
        "",
        "Test median as the fine-tuning trains:",
        "",
        *table(
            ["epoch", *(f"{c}: {k}" for c in cols.values() for k in ("pseudo-labels", "true poses"))],
            [[str(e), *(at(r[k], "epoch", e) for r in vs for k in ("pseudo", "true"))] for e in epochs],
        ),
    ]
    steps = list(dict.fromkeys(f["step"] for r in vs for f in r["fit"]))

    def fit(r: dict, step: int) -> str:
        f = next((f for f in r["fit"] if f["step"] == step), None)
        return "-" if f is None else f"{f['loss']:.4f}, {_pose(f['median'])}"

    lines += [
        "",
        "L_dm fitting check: DFNet_dm's own steps (feature matching, Adam 1e-5, batch 1) on a few "
        "unlabeled frames only ("
        + ", ".join(f"{cols[n]}: {r.get('fit_frames', '-')}" for n, r in variants.items())
        + "); their mean L_dm and median error "
        "as it fits them.",
        "",
        *table(
            ["step", *(f"{c}: L_dm, median error" for c in cols.values())],
            [[str(s), *(fit(r, s) for r in vs)] for s in steps],
        ),
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
