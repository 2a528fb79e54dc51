"""``dfnet demo``: the whole DFNet pipeline on the embedded synthetic scene, stage by stage, resumable.

Stages: generate the scene; train NeRF-H, a short frame-code NeRF-W (for the report's render comparison)
and the PoseNet-style baseline, which needs no renders (on CPU side by side, one core and one thread
each); train DFNet, which needs NeRF-H, with the whole machine; fine-tune DFNet_dm on the scene's
unlabeled sequence (the ``clean`` protocol); evaluate every model on the test sequence, DFNet and
DFNet_dm also with test-time refinement; write the report. The baseline is not refined: its feature heads
are never trained (no feature loss), so matching its features against renders measures nothing.

The baseline and DFNet get the same number of minutes. On CPU the baseline has one core and DFNet both
(DFNet is the one on the critical path: it waits for NeRF-H, DFNet_dm waits for it); the baseline stops
early, its validation error flat for ``early_stop_patience`` epochs, well inside its minutes, so more
cores would only have ended it sooner.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Literal

from dfnet.pipeline.parallel import run_side_by_side, side_by_side_possible
from dfnet.pipeline.stages import Stage, run_stages


@dataclass(frozen=True)
class DemoConfig:
    """Sizes and budgets of the demo."""

    height: int = 120
    """Synthetic scene image height (pixels)."""
    width: int = 160
    """Synthetic scene image width (pixels)."""
    n_train: int = 300
    """Training frames. Fewer than a 7-Scenes sequence's 1000: the demo's trainings then run enough epochs in
    their minutes, and a sparse map is where random view synthesis pays (4 CPU-minutes each, one thread,
    DFNet / baseline median t / r: 0.657 m / 14.4 deg against 0.618 / 16.4 on 300 frames; on 1000 frames,
    with RVS then refreshed every 2 epochs, 0.74 / 14.5 against 0.59 / 12.3)."""
    n_test: int = 100
    n_unlabeled: int = 100
    unlabeled_walk: Literal["route", "test"] = "route"
    """Walk of the unlabeled sequence DFNet_dm fine-tunes on (``make_scene``'s ``unlabeled_walk``). 'test'
    covers the test frames' area (on the 1000-frame scene, fine-tuning toward those frames' true poses reaches
    0.68x / 0.62x DFNet's test median, against 0.96x for 'route'); one demo run with it is in the benchmarks
    (section demo-unl-test: DFNet_dm's translation below DFNet's, its rotation not)."""
    nerf_minutes: float = 3.0
    """NeRF-H training budget (on CPU one core, beside the baseline: about as many steps as 1.9 minutes on
    two threads)."""
    nerfw_minutes: float = 0.5
    """Budget of the frame-code NeRF-W shown beside NeRF-H in the report (0: skip it); trained after NeRF-H,
    on its core."""
    apr_minutes: float = 3.75
    """Budget of the baseline and of DFNet each (the same). On CPU the baseline's is CPU time on its one core
    (it stops early, after about 3.4 minutes), DFNet's wall time with every core (about 6 one-core minutes
    of training: DFNet / baseline median translation went from 1.02 at 5 one-core minutes to 0.85 at 6,
    one run each; two fresh-clone demos with this layout gave 0.86 and 0.94)."""
    finetune_minutes: float = 0.75
    """DFNet_dm fine-tuning budget (the held-out matching loss was lowest at about half a minute of 1)."""
    refine_steps: int = 10
    """Test-time refinement steps per image."""
    report_renders: bool = True
    """Make the render, feature-map, L_dm and RVS figures."""


DEMO_PRESETS: dict[str, DemoConfig] = {
    "full": DemoConfig(),
    "quick": DemoConfig(height=48, width=64, n_train=40, n_test=16, n_unlabeled=16, nerf_minutes=0.3,
                        nerfw_minutes=0.1, apr_minutes=0.15, finetune_minutes=0.1, refine_steps=2, report_renders=True),
}
"""'full' (about 10 minutes of pipeline on 2 CPU cores) and 'quick' (the test suite's run, under 2 minutes)."""


def _eval_keys(m: dict) -> dict:
    return {k: m[k] for k in ("median_t_m", "median_r_deg", "mean_t_m", "mean_r_deg", "acc", "n", "ms_per_image")}


def demo_stages(out: Path, cfg: DemoConfig, device: str | None = None, progress: bool = True) -> list[Stage]:
    from dfnet.data.synthetic import make_scene
    from dfnet.evaluation.report import write_report
    from dfnet.evaluation.run_eval import evaluate_run
    from dfnet.training.dfnet import train_dfnet
    from dfnet.training.dfnet_config import preset as apr_preset
    from dfnet.training.finetune import finetune
    from dfnet.training.finetune_config import PRESETS as FT_PRESETS
    from dfnet.training.nerf import train_nerf
    from dfnet.training.nerf_config import preset as nerf_preset

    scene, nerf, nerfw, base, dfn, dm = (out / n for n in ("scene", "nerf", "nerf_w", "baseline", "dfnet",
                                                           "dfnet_dm"))
    apr = apr_preset("synthetic", minutes=cfg.apr_minutes)
    baseline_cfg = dataclasses.replace(apr, triplet="none", rvs=False, render_pairs=False)
    ft_cfg = dataclasses.replace(FT_PRESETS["cpu"], minutes=cfg.finetune_minutes)

    def resumable(run_dir: Path, resume: bool) -> bool:
        return resume and (run_dir / "checkpoint.pt").is_file()

    def finished(apr_run: Path) -> bool:
        metrics = apr_run / "metrics.json"
        return metrics.is_file() and json.loads(metrics.read_text())["stop_reason"] != "interrupted"

    def make(resume: bool) -> dict:
        if not (scene / "TrainSplit.txt").is_file():
            make_scene(scene, height=cfg.height, width=cfg.width, n_train=cfg.n_train, n_test=cfg.n_test,
                       n_unlabeled=cfg.n_unlabeled, unlabeled_walk=cfg.unlabeled_walk, overwrite=True)
        return {"path": str(scene)}

    def maps_and_baseline(resume: bool) -> dict:
        together = side_by_side_possible(device)
        # a NeRF run writes model.pt at every periodic checkpoint, so only its own resume knows whether it is
        # done (resuming a finished one returns at once); a DFNet run's metrics.json also ends an interrupted run
        jobs = [partial(train_nerf, scene, nerf, nerf_preset("synthetic", minutes=cfg.nerf_minutes),
                        resume=resumable(nerf, resume), device=device, progress=progress and not together)]
        if not finished(base):
            config = dataclasses.replace(baseline_cfg, budget_clock="process") if together else baseline_cfg
            jobs.append(partial(train_dfnet, scene, None, base, config, resume=resumable(base, resume), device=device,
                                progress=progress and not together))
        if cfg.nerfw_minutes > 0:  # last: on CPU it waits for a free core
            jobs.append(partial(train_nerf, scene, nerfw,
                                nerf_preset("synthetic", minutes=cfg.nerfw_minutes, appearance="frame"),
                                resume=resumable(nerfw, resume), device=device, progress=progress and not together))
        run_side_by_side(jobs, threads=1, workers=2 if together else 1)
        return {"nerf": str(nerf), "baseline": str(base), "nerf_w": str(nerfw) if cfg.nerfw_minutes > 0 else None,
                "side_by_side": together}

    def dfnet_stage(resume: bool) -> dict:
        train_dfnet(scene, nerf, dfn, apr, resume=resumable(dfn, resume), device=device, progress=progress)
        return {"path": str(dfn)}

    def dm_stage(resume: bool) -> dict:
        finetune(dfn, nerf, f"{scene}:unlabeled", dm, ft_cfg, resume=resumable(dm, resume), device=device,
                 progress=progress)
        return {"path": str(dm)}

    def evaluate(resume: bool) -> dict:
        evals: dict[str, tuple[Path, int]] = {}  # label -> (run, refinement steps), in the table's order
        for label, run_dir in (("baseline", base), ("dfnet", dfn), ("dfnet_dm", dm)):
            evals[label] = (run_dir, 0)
            if label != "baseline" and cfg.refine_steps > 0:
                evals[f"{label}+refine{cfg.refine_steps}"] = (run_dir, cfg.refine_steps)
        slow_first = sorted(evals, key=lambda label: -evals[label][1])  # so that two workers finish together
        jobs = [partial(evaluate_run, evals[label][0], "test", refine=evals[label][1], device=device)
                for label in slow_first]
        done = run_side_by_side(jobs, threads=1, workers=2 if side_by_side_possible(device) else 1)
        got = dict(zip(slow_first, done, strict=True))
        return {label: _eval_keys(got[label]) for label in evals}

    def report(resume: bool) -> dict:
        runs = [base, dfn, dm, nerf] + ([nerfw] if cfg.nerfw_minutes > 0 else [])
        path = write_report(runs, out / "report", renders=cfg.report_renders,
                            title="dfnet demo: the synthetic room")
        return {"path": str(path), "html": str(Path(path).with_suffix(".html"))}

    scale = (cfg.height * cfg.width) / (120 * 160)
    stages = [
        Stage("scene", "generate the synthetic scene", 10 * scale + 2, make, scene / "TrainSplit.txt"),
        Stage("nerf", "train NeRF-H" + (", a frame-code NeRF-W" if cfg.nerfw_minutes > 0 else "")
              + " and the PoseNet-style baseline (side by side on CPU)",
              max(cfg.nerf_minutes + cfg.nerfw_minutes, cfg.apr_minutes) * 60 + 10, maps_and_baseline,
              nerf / "model.pt"),
        Stage("apr", "train DFNet (render pairs, triplet mining, RVS)", cfg.apr_minutes * 60 + 10, dfnet_stage,
              dfn / "model.pt"),
        Stage("dfnet_dm", "fine-tune DFNet_dm on the unlabeled sequence", cfg.finetune_minutes * 60 + 5, dm_stage,
              dm / "model.pt"),
        Stage("eval", "evaluate every model (with and without refinement)", 10 + 45 * scale * cfg.refine_steps / 10,
              evaluate),
        Stage("report", "write the report", 10, report),
    ]
    return stages


@dataclass(frozen=True)
class DemoResult:
    out: Path
    results: dict[str, dict]
    """Method -> evaluation metrics."""
    report: Path


def summary_table(results: dict[str, dict]) -> str:
    lines = [f"{'method':<22} {'median t (m)':>12} {'median r (deg)':>14} {'5cm/5deg':>9} {'ms/img':>8}",
             "-" * 69]
    for name, m in results.items():
        lines.append(f"{name:<22} {m['median_t_m']:>12.3f} {m['median_r_deg']:>14.2f} "
                     f"{100 * m['acc']['5cm_5deg']:>8.1f}% {m['ms_per_image']:>8.1f}")
    return "\n".join(lines)


def run_demo(out: str | Path, config: DemoConfig = DEMO_PRESETS["full"], *, device: str | None = None,
             progress: bool = True, echo=print) -> DemoResult:
    """Run (or resume) the demo in ``out``; returns the metrics and the report path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = run_stages(demo_stages(out, config, device, progress), out / "state.json", echo)
    return DemoResult(out=out, results=results["eval"], report=Path(results["report"]["path"]))
