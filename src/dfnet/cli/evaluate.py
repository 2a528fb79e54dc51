"""``dfnet eval-poses``, ``dfnet export-poses`` and ``dfnet report``: pose files and reports."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import Choices, arg
from dfnet.cli.main import Command

_FORMATS = Choices("dfnet.evaluation.posefiles:PoseFormat")


@dataclass(frozen=True)
class EvalPosesOptions:
    pred: Path = arg(help="predicted poses, one frame per line")
    gt: Path = arg(help="ground-truth poses (a pose file, or a dataset folder with --gt-format scene)")
    format: str = arg("12col", help="format of --pred (12col: name? + camera-to-world 3x4 row-major)", choices=_FORMATS)
    gt_format: str | None = arg(
        None,
        help="format of --gt (default: same as --format); scene: a dataset folder",
        choices=Choices("dfnet.evaluation.compare:GtFormat"),
    )
    split: str = arg("test", help="split of the dataset used as ground truth with --gt-format scene")
    json: bool = arg(False, help="print the metrics as JSON (the keys of `dfnet eval`)")
    outdoor: bool = arg(False, help="add the outdoor thresholds (0.25m/2deg, 0.5m/5deg, 5m/10deg)")
    errors_out: Path | None = arg(None, help="also write per-frame errors here (name t_err_m r_err_deg)")


def format_summary(s: dict) -> str:
    """Two-line human-readable form of a metrics dict."""
    acc = "  ".join(f"{k}: {v * 100:.1f}%" for k, v in s["acc"].items())
    return (
        f"n={s['n']}  median {s['median_t_m']:.3f} m / {s['median_r_deg']:.2f} deg  "
        f"mean {s['mean_t_m']:.3f} m / {s['mean_r_deg']:.2f} deg\n{acc}"
    )


def run_eval_poses(o: EvalPosesOptions) -> int:
    from dfnet.evaluation.compare import evaluate_matched, write_frame_errors

    m, s = evaluate_matched(o.pred, o.gt, o.format, o.gt_format, split=o.split, outdoor=o.outdoor)
    if o.errors_out is not None:
        write_frame_errors(m, o.errors_out)
    print(json.dumps(s, indent=2) if o.json else format_summary(s))
    return 0


@dataclass(frozen=True)
class ExportPosesOptions:
    run: Path = arg(help="a DFNet or DFNet_dm run folder", positional=True)
    out: Path = arg(help="pose file to write")
    split: str = arg("test", help="dataset split to predict")
    format: str = arg("12col", help="output format (see `dfnet.evaluation.posefiles`)", choices=_FORMATS)
    gt_out: Path | None = arg(None, help="also write the ground truth of the split in the same format here")
    refine: int = arg(0, help="test-time refinement steps per image")


def run_export_poses(o: ExportPosesOptions) -> int:
    from dfnet.evaluation.run_eval import export_poses

    paths = export_poses(o.run, o.out, split=o.split, format=o.format, gt_out=o.gt_out, refine=o.refine)
    for p in paths:
        print(p)
    return 0


@dataclass(frozen=True)
class ReportOptions:
    runs: tuple[Path, ...] = arg(help="run folders (NeRF-H, DFNet, DFNet_dm, ...)", positional=True)
    out: Path = arg(Path("report"), help="folder for report.md, report.html and the figures")
    split: str = arg("test", help="split whose evaluation files are reported")
    renders: bool = arg(True, help="render NeRF/feature figures (needs the models; slower)")


def run_report(o: ReportOptions) -> int:
    from dfnet.evaluation.report import write_report

    path = write_report(list(o.runs), o.out, split=o.split, renders=o.renders)
    print(path)
    print(path.with_suffix(".html"))
    return 0


COMMANDS = [
    Command(
        ("eval-poses",),
        EvalPosesOptions,
        run_eval_poses,
        help="evaluate a per-frame pose file against ground truth (median/mean errors, accuracies)",
    ),
    Command(
        ("export-poses",),
        ExportPosesOptions,
        run_export_poses,
        help="write a run's predictions for a split as a pose file, in the dataset's metric frame",
    ),
    Command(
        ("report",),
        ReportOptions,
        run_report,
        help="write report.md and a self-contained report.html with tables and figures",
    ),
]
