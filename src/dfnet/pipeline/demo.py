"""``dfnet demo``: the whole DFNet pipeline on the embedded synthetic scene, stage by stage, resumable.

Stages: generate the scene; train NeRF-H, a short frame-code NeRF-W (for the report's render comparison)
and the PoseNet-style baseline, which needs no renders (on CPU side by side, one core and one thread
each); train DFNet, which needs NeRF-H, with the whole machine (one process, two threads: faster here than
two processes splitting each batch); fine-tune DFNet_dm as the paper does (every 5th test frame, unlabeled;
``DemoConfig.finetune_protocol``); evaluate every model on the test sequence, DFNet and DFNet_dm also with
test-time refinement (the matching kind and step count chosen by ``python -m bench.demo_refine``), beside
the retrieval baseline (the nearest training image by DFNet's own pooled backbone features) and the
nearest-camera oracle; write the report. The
baseline is not refined: its feature heads are never trained (no feature loss), so matching its features
against renders measures nothing.

Every stage stops on a count, never on a clock: NeRF-H and NeRF-W on optimiser steps, the baseline, DFNet
and DFNet_dm on epochs (the baseline and DFNet also stop early on their validation loss, which is as
deterministic as the rest). So one machine prints the same numbers on every run, whatever else it is
doing and however the side-by-side jobs are scheduled (each job has its own seeds and thread count); only
the wall-clock times, which are reported, change. The counts are calibrated so that the 'full' preset
takes at most 10 minutes of pipeline on 2 CPU cores (docs/benchmarks.md, section demo, has the times).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from dfnet.config import Config
from dfnet.pipeline.parallel import run_side_by_side, side_by_side_possible
from dfnet.pipeline.stages import Stage, run_stages

if TYPE_CHECKING:  # the training modules load torch; the demo imports them when a stage runs
    from dfnet.training.dfnet_config import DfnetConfig
    from dfnet.training.finetune_config import FinetuneConfig
    from dfnet.training.nerf_config import NerfTrainConfig


@dataclass(frozen=True)
class DemoConfig(Config):
    """Sizes and budgets of the demo."""

    LABEL = "demo"

    height: int = 120
    """Synthetic scene image height (pixels)."""
    width: int = 160
    """Synthetic scene image width (pixels)."""
    n_train: int = 300
    """Training frames. Fewer than a 7-Scenes sequence's 1000, so that the trainings run enough epochs within
    the demo's time; a sparse map is also where random view synthesis pays (docs/benchmarks.md,
    "Measurements behind the defaults")."""
    n_test: int = 80
    """Test frames (the evaluated sequence)."""
    n_unlabeled: int = 100
    """Frames of the scene's unlabeled sequence (what DFNet_dm fine-tunes on under the clean protocol)."""
    unlabeled_walk: Literal["route", "test"] = "route"
    """Walk of the unlabeled sequence (``make_scene``'s ``unlabeled_walk``): 'test' covers the test frames'
    area, 'route' is another revisit of the training route (docs/benchmarks.md, sections dm-ceiling and
    demo-unl-test)."""
    nerf_steps: int = 1800
    """NeRF-H optimiser steps (on CPU on one core, beside the baseline)."""
    nerfw_steps: int = 150
    """Steps of the frame-code NeRF-W shown beside NeRF-H in the report (0: skip it); on CPU it takes the
    first core that frees up."""
    baseline_epochs: int = 27
    """Epochs of the PoseNet-style baseline (fewer when its validation loss stays flat for the preset's
    ``early_stop_patience`` epochs), on one core beside NeRF-H: about as long as NeRF-H's steps take."""
    dfnet_epochs: int = 18
    """DFNet epochs (render pairs, triplet mining and random view synthesis, refreshed every ``rvs_every``)."""
    finetune_protocol: Literal["paper", "clean"] = "paper"
    """Where DFNet_dm's unlabeled frames come from: 'paper', every 5th test frame (the paper's protocol, under
    which its DFNet_dm gains are reported; nothing is held out and selection scores the trained frames), or
    'clean', the scene's unlabeled sequence (never evaluated). On real frames at CPU budgets only the paper's
    protocol gains (docs/benchmarks.md, section ``redkitchen-cosine``: 0.6x against 0.98x)."""
    finetune_epochs: int = 32
    """DFNet_dm epochs over its unlabeled frames (under 'paper' 16 frames, so 512 steps of batch 1)."""
    refine_steps: int = 10
    """Test-time refinement steps per image."""
    refine_matching: Literal["feature", "photometric"] = "photometric"
    """What test-time refinement matches: 'feature' (L_dm) or 'photometric' (RGB); chosen by
    ``python -m bench.demo_refine`` (docs/benchmarks.md, section ``demo-refine``)."""
    report_renders: bool = True
    """Make the render, feature-map, L_dm and RVS figures."""


DEMO_PRESETS: dict[str, DemoConfig] = {
    "full": DemoConfig(),
    "quick": DemoConfig(
        height=48,
        width=64,
        n_train=40,
        n_test=16,
        n_unlabeled=16,
        nerf_steps=400,
        nerfw_steps=100,
        baseline_epochs=20,
        dfnet_epochs=5,
        finetune_epochs=2,
        refine_steps=2,
        report_renders=True,
    ),
}
"""'full' (at most 10 minutes of pipeline on 2 CPU cores) and 'quick' (the test suite's run, the whole
pipeline at toy size)."""


def _eval_keys(m: dict) -> dict:
    keys = ("median_t_m", "median_r_deg", "mean_t_m", "mean_r_deg", "acc", "n", "ms_per_image")
    return {k: m[k] for k in keys} | ({"refine_matching": m["refine_matching"]} if "refine_matching" in m else {})


def _resumable(run_dir: Path, resume: bool) -> bool:
    return resume and (run_dir / "checkpoint.pt").is_file()


def _evaluate_all(runs: dict[str, Path], cfg: DemoConfig, device: str | None) -> dict:
    """Evaluate every run on the test split, all but the baseline also refined; label -> metrics."""
    from dfnet.evaluation.run_eval import evaluate_run

    evals: dict[str, tuple[Path, int]] = {}  # label -> (run, refinement steps), in the table's order
    for label, run_dir in runs.items():
        evals[label] = (run_dir, 0)
        if label not in ("baseline", "retrieval") and cfg.refine_steps > 0:
            evals[f"{label}+refine{cfg.refine_steps}"] = (run_dir, cfg.refine_steps)
    slow_first = sorted(evals, key=lambda label: -evals[label][1])  # so that two workers finish together
    jobs = [
        partial(
            evaluate_run,
            evals[label][0],
            "test",
            refine=evals[label][1],
            refine_matching=cfg.refine_matching if evals[label][1] else None,
            device=device,
        )
        for label in slow_first
    ]
    done = run_side_by_side(jobs, threads=1, workers=2 if side_by_side_possible(device) else 1)
    got = dict(zip(slow_first, done, strict=True))
    return {label: _eval_keys(got[label]) for label in evals}


def _build_retrieval(scene: Path, out: Path, dfnet_run: Path, device: str | None) -> None:
    """The retrieval baseline in ``out``, described by ``dfnet_run``'s own pooled backbone features (no ImageNet
    weights to fetch)."""
    from dfnet.device import pick_device
    from dfnet.evaluation.retrieval import RetrievalConfig, build_retrieval

    build_retrieval(scene, out, RetrievalConfig(descriptor="run", dfnet_run=str(dfnet_run)), device=pick_device(device))


UNLABELED_SOURCES: dict[str, tuple[str, str]] = {
    "paper": ("test", "every 5th test frame, unlabeled (the paper's protocol)"),
    "clean": ("unlabeled", "the unlabeled sequence (the clean protocol)"),
}
"""``DemoConfig.finetune_protocol`` -> (the scene split DFNet_dm fine-tunes on, what it is in words)."""


def demo_unlabeled(scene: Path, cfg: DemoConfig) -> str:
    """DFNet_dm's ``DATA:SPLIT``."""
    return f"{scene}:{UNLABELED_SOURCES[cfg.finetune_protocol][0]}"


def _unlabeled_count(cfg: DemoConfig, ft: FinetuneConfig) -> int:
    """Frames DFNet_dm trains on (the paper's protocol subsamples the indoor room's test sequence)."""
    from dfnet.training.unlabeled import default_skip, holdout_positions

    n = math.ceil(cfg.n_test / default_skip(outdoor=False)) if cfg.finetune_protocol == "paper" else cfg.n_unlabeled
    return n - (len(holdout_positions(n, ft.holdout_every, ft.max_holdout)) if ft.holdout_every else 0)


def _estimates(cfg: DemoConfig, ft: FinetuneConfig) -> dict[str, float]:
    """Rough seconds per stage on 2 CPU cores, for the progress line's ETA only (nothing stops on them)."""
    px = (cfg.height * cfg.width) / (120 * 160)
    train = cfg.n_train * 0.9  # the rest is held out for validation
    nerf_s = 0.08 * cfg.nerf_steps  # a grid step on one core, beside the baseline
    baseline_s = 0.018 * train * cfg.baseline_epochs + 0.08 * cfg.nerfw_steps  # then NeRF-W on that core
    return {
        "scene": 2 + 25 * px * (cfg.n_train + cfg.n_test + cfg.n_unlabeled) / 500,
        "nerf": 5 + max(nerf_s, baseline_s),
        "apr": 5 + 0.046 * train * cfg.dfnet_epochs,
        "dfnet_dm": 5 + 0.07 * _unlabeled_count(cfg, ft) * cfg.finetune_epochs,
        "eval": 5 + 0.07 * px * cfg.n_test * cfg.refine_steps,
        "report": 10,
    }


def demo_scene(scene: Path, cfg: DemoConfig, seed: int = 0) -> Path:
    """The demo's synthetic scene in ``scene``, made with ``cfg``'s sizes unless a finished one is there
    (``seed``: ``make_scene``'s; the demo's room is 0)."""
    from dfnet.data.synthetic import make_scene

    if not (scene / "TrainSplit.txt").is_file():
        sizes = {"height": cfg.height, "width": cfg.width, "n_train": cfg.n_train, "n_test": cfg.n_test}
        make_scene(
            scene, **sizes, n_unlabeled=cfg.n_unlabeled, unlabeled_walk=cfg.unlabeled_walk, seed=seed, overwrite=True
        )
    return scene


@dataclass(frozen=True)
class DemoTrainings:
    """The training settings of the demo's stages (counts only: every time budget of the presets is off)."""

    nerf: NerfTrainConfig
    nerf_w: NerfTrainConfig
    dfnet: DfnetConfig
    baseline: DfnetConfig
    """DFNet's settings without render pairs, feature loss and RVS: the PoseNet-style baseline."""
    finetune: FinetuneConfig


def demo_trainings(cfg: DemoConfig, **dfnet_overrides) -> DemoTrainings:
    """The stages' settings for ``cfg``; ``dfnet_overrides`` replace fields of the ``synthetic`` DFNet preset
    that both regressors start from (``bench.demo_seeds``' variants)."""
    from dfnet.config import preset
    from dfnet.training.dfnet_config import PRESETS as DFNET_PRESETS
    from dfnet.training.finetune_config import PRESETS as FT_PRESETS
    from dfnet.training.nerf_config import PRESETS as NERF_PRESETS

    # ``override`` keeps a None, so replace
    nerf = dataclasses.replace(preset(NERF_PRESETS, "synthetic"), steps=cfg.nerf_steps, minutes=None)
    start = dataclasses.replace(preset(DFNET_PRESETS, "synthetic"), **dfnet_overrides)
    apr = dataclasses.replace(start, epochs=cfg.dfnet_epochs, minutes=None)
    return DemoTrainings(
        nerf=nerf,
        nerf_w=dataclasses.replace(nerf, steps=cfg.nerfw_steps, appearance="frame"),
        dfnet=apr,
        baseline=dataclasses.replace(apr.pose_only(), epochs=cfg.baseline_epochs),
        finetune=dataclasses.replace(
            preset(FT_PRESETS, "demo"),
            epochs=cfg.finetune_epochs,
            minutes=None,
            protocol=cfg.finetune_protocol,
            **({"holdout_every": 0} if cfg.finetune_protocol == "paper" else {}),
        ),
    )


def demo_stages(out: Path, cfg: DemoConfig, device: str | None = None, progress: bool = True) -> list[Stage]:
    from dfnet.evaluation.report import write_report
    from dfnet.training.dfnet import dfnet_run_finished, train_dfnet
    from dfnet.training.finetune import finetune
    from dfnet.training.nerf import train_nerf

    names = ("scene", "nerf", "nerf_w", "baseline", "retrieval", "dfnet", "dfnet_dm")
    scene, nerf, nerfw, base, retrieval, dfn, dm = (out / n for n in names)
    t = demo_trainings(cfg)

    def make(resume: bool) -> dict:
        return {"path": str(demo_scene(scene, cfg))}

    def maps_and_baseline(resume: bool) -> dict:
        together = side_by_side_possible(device)

        def job(train, *args, run: Path):
            return partial(
                train, *args, resume=_resumable(run, resume), device=device, progress=progress and not together
            )

        # a NeRF run writes model.pt at every periodic checkpoint, so only its own resume knows whether it is
        # done (resuming a finished one returns at once); a DFNet run's metrics.json also ends an interrupted run
        jobs = [job(train_nerf, scene, nerf, t.nerf, run=nerf)]
        if not dfnet_run_finished(base):
            jobs.append(job(train_dfnet, scene, None, base, t.baseline, run=base))
        if cfg.nerfw_steps > 0:  # last: on CPU it waits for a free core
            jobs.append(job(train_nerf, scene, nerfw, t.nerf_w, run=nerfw))
        run_side_by_side(jobs, threads=1, workers=2 if together else 1)
        nerf_w = str(nerfw) if cfg.nerfw_steps > 0 else None
        return {"nerf": str(nerf), "baseline": str(base), "nerf_w": nerf_w, "side_by_side": together}

    def dfnet_stage(resume: bool) -> dict:
        train_dfnet(scene, nerf, dfn, t.dfnet, resume=_resumable(dfn, resume), device=device, progress=progress)
        return {"path": str(dfn)}

    def dm_stage(resume: bool) -> dict:
        unlabeled, again = demo_unlabeled(scene, cfg), _resumable(dm, resume)
        finetune(dfn, nerf, unlabeled, dm, t.finetune, resume=again, device=device, progress=progress)
        return {"path": str(dm)}

    def evaluate(resume: bool) -> dict:
        _build_retrieval(scene, retrieval, dfn, device)
        return _evaluate_all({"baseline": base, "retrieval": retrieval, "dfnet": dfn, "dfnet_dm": dm}, cfg, device)

    def report(resume: bool) -> dict:
        runs = [base, retrieval, dfn, dm, nerf] + ([nerfw] if cfg.nerfw_steps > 0 else [])
        path = write_report(runs, out / "report", renders=cfg.report_renders, title="dfnet demo: the synthetic room")
        return {"path": str(path), "html": str(Path(path).with_suffix(".html"))}

    eta = _estimates(cfg, t.finetune)
    stages = [
        Stage("scene", "generate the synthetic scene", eta["scene"], make, scene / "TrainSplit.txt"),
        Stage(
            "nerf",
            "train NeRF-H"
            + (", a frame-code NeRF-W" if cfg.nerfw_steps > 0 else "")
            + " and the PoseNet-style baseline (side by side on CPU)",
            eta["nerf"],
            maps_and_baseline,
            nerf / "model.pt",
        ),
        Stage("apr", "train DFNet (render pairs, triplet mining, RVS)", eta["apr"], dfnet_stage, dfn / "model.pt"),
        Stage(
            "dfnet_dm",
            f"fine-tune DFNet_dm on {UNLABELED_SOURCES[cfg.finetune_protocol][1]}",
            eta["dfnet_dm"],
            dm_stage,
            dm / "model.pt",
        ),
        Stage("eval", "evaluate every model (with and without refinement)", eta["eval"], evaluate),
        Stage("report", "write the report", eta["report"], report),
    ]
    return stages


@dataclass(frozen=True)
class DemoResult:
    out: Path
    results: dict[str, dict]
    """Method -> evaluation metrics."""
    report: Path
    oracle: dict | None = None
    """The nearest-training-camera oracle on the test sequence (:func:`dfnet.evaluation.oracle.oracle_summary`)."""


def summary_table(results: dict[str, dict], oracle: dict | None = None) -> str:
    """The printed results table; ``oracle`` (the nearest-training-camera bound) as its last row."""
    lines = [f"{'method':<22} {'median t (m)':>12} {'median r (deg)':>14} {'5cm/5deg':>9} {'ms/img':>8}", "-" * 69]
    rows = {**results, **({"oracle (nearest train)": oracle} if oracle is not None else {})}
    for name, m in rows.items():
        ms = f"{m['ms_per_image']:>8.1f}" if "ms_per_image" in m else f"{'-':>8}"
        lines.append(
            f"{name:<22} {m['median_t_m']:>12.3f} {m['median_r_deg']:>14.2f} {100 * m['acc']['5cm_5deg']:>8.1f}% {ms}"
        )
    kinds = sorted({m["refine_matching"] for m in results.values() if m.get("refine_matching")})
    if kinds:
        lines.append(f"(+refineN: N steps of test-time {' / '.join(kinds)} matching from the model's prediction)")
    return "\n".join(lines)


def scene_oracle(scene: Path) -> dict:
    """The nearest-training-camera oracle of a scene's test sequence (ground truth: the bound of retrieval)."""
    from dfnet.data.loading import load_scene
    from dfnet.evaluation.oracle import oracle_summary

    return oracle_summary(load_scene(scene), "test")


def run_demo(
    out: str | Path,
    config: DemoConfig = DEMO_PRESETS["full"],
    *,
    device: str | None = None,
    progress: bool = True,
    echo=print,
) -> DemoResult:
    """Run (or resume) the demo in ``out``; returns the metrics and the report path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = run_stages(demo_stages(out, config, device, progress), out / "state.json", echo)
    return DemoResult(
        out=out, results=results["eval"], report=Path(results["report"]["path"]), oracle=scene_oracle(out / "scene")
    )
