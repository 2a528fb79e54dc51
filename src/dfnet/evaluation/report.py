"""``write_report``: a Markdown and a self-contained HTML report from run folders.

Reads, per run, its record (:func:`dfnet.runs.load_run`: stage, options, dataset path), ``RUN/eval-<split>*.json`` (the
metrics of ``dfnet eval``, one table row each) and ``RUN/predictions-<split>*.txt`` (12col, raw
frame). Ground truth for the trajectory and CDF figures comes from ``RUN/gt-<split>.txt`` when there
is one, else from the dataset named in the config. Figures that need the models (renders, feature
maps, the L_dm curve, RVS samples) come from :mod:`dfnet.evaluation.report_renders`, drawn from the
runs that :func:`render_runs` picks. Whatever cannot be drawn is listed under "Missing" with the reason;
nothing here raises for an incomplete run.
"""

from __future__ import annotations

import base64
import html
import json
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dfnet.atomic import atomic_write_text
from dfnet.errors import ConfigError
from dfnet.evaluation.compare import match_pose_files
from dfnet.evaluation.metrics import INDOOR_THRESHOLDS, threshold_key
from dfnet.evaluation.plots import plot_error_cdfs, plot_trajectories
from dfnet.evaluation.posefiles import PoseFile, read_poses
from dfnet.evaluation.report_renders import RenderFigureConfig, RenderRuns, render_figures
from dfnet.runs import PAPER_PROTOCOL_SUFFIX, Run, load_run

log = logging.getLogger(__name__)

ROW_ORDER = {"PoseNet-style baseline": 0, "DFNet": 1, "Direct-PN+U-style (photometric)": 2, "DFNet_dm": 3}
ORACLE_LABEL = "nearest-training-camera oracle"
"""The results table's last row: ground truth (:mod:`dfnet.evaluation.oracle`), the bound of any retrieval."""


@dataclass(frozen=True)
class RunInfo:
    """One run folder and its record (:func:`dfnet.runs.load_run`)."""

    path: Path
    stage: str
    label: str
    run: Run


@dataclass(frozen=True)
class MethodResult:
    """One row of the results table: a run's evaluation file and its predictions."""

    label: str
    run: RunInfo
    metrics: dict
    predictions: Path | None


@dataclass
class Report:
    """Blocks of the document, rendered to both Markdown and HTML. A block is (kind, payload)."""

    blocks: list[tuple[str, object]] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)

    def add(self, kind: str, payload: object) -> None:
        self.blocks.append((kind, payload))


def run_label(run: Run) -> str:
    """Method name of a run: its explicit ``label``, else from the stage and its options."""
    return run.method


def read_run(path: str | Path) -> RunInfo | None:
    """A run folder's record, or None when it is missing or unreadable (logged)."""
    path = Path(path)
    try:
        run = load_run(path)
    except ConfigError as e:
        log.warning("%s: not a readable run folder (%s)", path, e)
        return None
    return RunInfo(path, run.stage, run_label(run), run)


def render_runs(infos: Sequence[RunInfo]) -> RenderRuns:
    """The runs the model-based figures draw from; without a NeRF-H run, the one a DFNet run was trained against."""
    nerf = next((i for i in infos if i.stage == "nerf" and "NeRF-W" not in i.label), None)
    nerf_w = next((i for i in infos if i.stage == "nerf" and "NeRF-W" in i.label), None)
    dfnet = next((i for i in infos if i.label == "DFNet"), None) or next(
        (i for i in infos if i.stage in ("dfnet", "finetune")), None
    )
    if nerf is None:  # the NeRF-H a DFNet or DFNet_dm run was trained against
        for i in infos:
            ref = getattr(i.run, "nerf", None)
            nerf = read_run(ref) if ref is not None else None
            if nerf is not None and nerf.stage == "nerf":
                break
            nerf = None
    finetune = next((i for i in infos if i.stage == "finetune"), None)
    return RenderRuns(nerf, nerf_w, dfnet, finetune)


def collect_results(run: RunInfo, split: str) -> list[MethodResult]:
    """Every ``eval-<split>*.json`` of a run as a table row (``eval-test-refine10.json`` -> a '+ refine10' row)."""
    rows = []
    for f in sorted(run.path.glob(f"eval-{split}*.json")):
        suffix = f.stem[len(f"eval-{split}") :]
        try:
            metrics = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as e:
            log.warning("%s: unreadable (%s)", f, e)
            continue
        label = run.label
        refine = metrics.get("refine")
        if isinstance(refine, int) and refine > 0:
            kind, scale = metrics.get("refine_matching"), metrics.get("refine_render_scale")
            label += f" + {refine}-step {kind} refinement" if kind else f" + {refine}-step refinement"
            label += f" (render scale {scale:g})" if scale is not None else ""
        elif suffix:
            label += f" + {suffix.strip('-_')}"
        pred = run.path / f"predictions-{split}{suffix}.txt"
        rows.append(MethodResult(label, run, metrics, pred if pred.is_file() else None))
    return rows


def _sort_key(r: MethodResult) -> tuple:
    base = r.label.split(" + ")[0].removesuffix(PAPER_PROTOCOL_SUFFIX)
    order = ROW_ORDER.get(base, 0.5 if base.startswith("retrieval") else 9)  # retrieval beside the baseline
    return (order, " + " in r.label, r.label)


def oracle_result(infos: Sequence[RunInfo], split: str) -> MethodResult | None:
    """The nearest-training-camera oracle on ``split`` of the first pose-predicting run's dataset (with that
    run's split rule), as a table row without predictions; None when no such run names a readable dataset."""
    from dfnet.data.loading import load_scene  # data layer; only needed for the oracle row
    from dfnet.data.splits import apply_split_rule
    from dfnet.evaluation.oracle import oracle_summary

    for info in infos:
        if info.stage in ("dfnet", "finetune", "retrieval") and info.run.data:
            try:
                scene = apply_split_rule(load_scene(info.run.data, skip_missing=True), info.run.split_rule)
                return MethodResult(ORACLE_LABEL, info, oracle_summary(scene, split), None)
            except Exception as e:  # noqa: BLE001 - a report lists what it cannot show
                log.warning("%s: no oracle row (%s)", info.run.data, e)
    return None


def results_table(results: Sequence[MethodResult]) -> tuple[list[str], list[list[str]]]:
    """The paper's format: method | median m / deg | threshold accuracies | mean | n | ms/image."""
    keys = [threshold_key(t, r) for t, r in INDOOR_THRESHOLDS]
    extra = sorted({k for r in results for k in r.metrics.get("acc", {}) if k not in keys})
    header = ["method", "median (m / °)", *(k.replace("_", " / ") for k in keys + extra), "mean (m / °)", "n"]
    timed = any("ms_per_image" in r.metrics for r in results)
    if timed:
        header.append("ms / image")
    rows = []
    for r in results:
        m = r.metrics
        row = [r.label, f"{m.get('median_t_m', float('nan')):.3f} m / {m.get('median_r_deg', float('nan')):.2f}°"]
        row += [f"{100 * m['acc'][k]:.1f}%" if k in m.get("acc", {}) else "–" for k in keys + extra]
        row += [
            f"{m.get('mean_t_m', float('nan')):.3f} m / {m.get('mean_r_deg', float('nan')):.2f}°",
            str(m.get("n", "–")),
        ]
        if timed:
            row.append(f"{m['ms_per_image']:.1f}" if "ms_per_image" in m else "–")
        rows.append(row)
    return header, rows


def _scene_ground_truth(run: RunInfo, names: Sequence[str] | None) -> PoseFile:
    from dfnet.data.loading import load_scene  # data layer; only needed when the run has no gt file

    data = run.run.data
    if not data:
        raise ValueError(f"{run.run.file} names no dataset ('data')")
    if names is None:
        raise ValueError("the predictions have no image names to look up in the dataset")
    scene = load_scene(data, skip_missing=True)
    index = {n: i for i, n in enumerate(scene.names)}
    absent = [n for n in names if n not in index]
    if absent:
        raise ValueError(f"{len(absent)} predicted frames are not in the dataset {data} (e.g. {absent[0]})")
    idx = [index[n] for n in names]
    return PoseFile(Path(data), "scene", np.asarray(scene.world_from_cam_raw)[idx], tuple(names))


def ground_truth(run: RunInfo, split: str, names: Sequence[str] | None = None) -> PoseFile:
    """``RUN/gt-<split>.txt`` (12col) when present, else the frames ``names`` of the run's dataset (raw frame)."""
    gt_file = run.path / f"gt-{split}.txt"
    if gt_file.is_file():
        return read_poses(gt_file, "12col")
    return _scene_ground_truth(run, names)


def _pose_figures(rep: Report, results: Sequence[MethodResult], split: str, figs: Path) -> None:
    preds, errors, gt_ref = {}, {}, None
    for r in results:
        if r.predictions is None:
            rep.missing.append(f"{r.label}: no predictions-{split}.txt in {r.run.path} (trajectory and CDF figures)")
            continue
        try:
            pf = read_poses(r.predictions, "12col")
            m = match_pose_files(pf, ground_truth(r.run, split, pf.names))
        except Exception as e:  # noqa: BLE001 - a report lists what it cannot draw
            rep.missing.append(f"{r.label}: cannot match predictions to the ground truth: {e}")
            continue
        if gt_ref is None:
            gt_ref = m.gt_world_from_cam
        elif m.gt_world_from_cam.shape != gt_ref.shape or not np.allclose(m.gt_world_from_cam, gt_ref):
            rep.missing.append(
                f"{r.label}: evaluated on other frames than the first method; left out of the trajectory figure"
            )
            errors[r.label] = (m.t_err_m, m.r_err_deg)
            continue
        preds[r.label] = m.pred_world_from_cam
        errors[r.label] = (m.t_err_m, m.r_err_deg)
    if errors:
        p = plot_error_cdfs(figs / "error_cdfs.png", errors)
        rep.add("figure", (p, f"Cumulative distribution of the per-frame errors on the {split} split."))
    if preds:
        p = plot_trajectories(figs / "trajectories.png", gt_ref, preds)
        rep.add(
            "figure",
            (
                p,
                "Camera trajectories: ground truth (black) against each method's predictions, "
                "coloured by rotation error; grey lines join each true camera to its prediction. "
                "Top view (left) and side view (right).",
            ),
        )


def write_report(
    runs: Sequence[str | Path],
    out: str | Path,
    *,
    split: str = "test",
    renders: bool = True,
    title: str = "DFNet relocalization report",
    render_config=None,
) -> Path:
    """Write ``out/report.md``, ``out/report.html`` (figures embedded) and ``out/figures/*.png``; returns report.md.

    ``render_config``: a :class:`dfnet.evaluation.report_renders.RenderFigureConfig` (how much to render).
    """
    out = Path(out)
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    rep = Report()
    infos, seen = [], set()
    for r in runs:
        if Path(r).resolve() in seen:
            continue
        seen.add(Path(r).resolve())
        info = read_run(r)
        if info is None:
            rep.missing.append(f"{r}: not a readable run folder (no valid config.json)")
        else:
            infos.append(info)
    results = sorted([row for info in infos for row in collect_results(info, split)], key=_sort_key)
    for info in infos:
        if info.stage in ("dfnet", "finetune", "retrieval") and not any(r.run is info for r in results):
            rep.missing.append(f"{info.label} ({info.path}): no eval-{split}.json (run `dfnet eval {info.path}`)")
    rep.add("h2", f"Results ({split} split)")
    if results:
        oracle = oracle_result(infos, split)
        rep.add("table", results_table(results + ([oracle] if oracle is not None else [])))
        rep.add(
            "p",
            "Median translation / rotation error and the share of frames within each (m, °) threshold "
            "(both must hold), as in the paper's tables. Rotations are projected onto SO(3) before "
            "measuring."
            + (
                f" The {ORACLE_LABEL} gives every frame the pose of the training camera "
                "nearest to its true position: it uses the ground truth, so it is no method "
                "but the bound any retrieval of a training image can reach."
                if oracle is not None
                else ""
            ),
        )
        ranked = sorted((r for r in results if " + " not in r.label), key=lambda r: r.metrics.get("median_t_m", 1e9))
        if len(ranked) > 1:
            rep.add(
                "p",
                "Ordering by median translation error: "
                + " < ".join(f"{r.label} ({r.metrics['median_t_m']:.3f} m)" for r in ranked)
                + ".",
            )
    else:
        rep.add("p", "No evaluation results were found.")
    rep.add("h2", "Pose errors")
    _pose_figures(rep, results, split, figs)
    if renders:
        rep.add("h2", "Renders and features")
        before = len(rep.blocks)
        render_figures(rep, render_runs(infos), split, figs, render_config or RenderFigureConfig())
        if len(rep.blocks) == before:
            rep.add("p", "None could be made (see Missing).")
    else:
        rep.missing.append("render, feature, L_dm and RVS figures: skipped (renders=False)")
    _runs_section(rep, infos)
    return _write(rep, out, title)


def _runs_section(rep: Report, infos: Sequence[RunInfo]) -> None:
    rep.add("h2", "Runs")
    rows = []
    for info in infos:
        summary = ""
        mfile = info.path / "metrics.json"
        if mfile.is_file():
            try:
                m = json.loads(mfile.read_text())
                nums = [(k, v) for k, v in m.items() if isinstance(v, int | float) and not isinstance(v, bool)][:6]
                summary = ", ".join(f"{k}={v:.4g}" for k, v in nums)
            except (OSError, json.JSONDecodeError, AttributeError):
                summary = "(metrics.json unreadable)"
        rows.append([info.label, info.stage, str(info.path), str(info.run.data or "–"), summary or "–"])
    rep.add("table", (["method", "stage", "run folder", "dataset", "training metrics"], rows))


def _md(rep: Report, title: str, out: Path) -> str:
    lines = [f"# {title}", ""]
    for kind, payload in rep.blocks:
        if kind == "h2":
            lines += [f"## {payload}", ""]
        elif kind == "p":
            lines += [str(payload), ""]
        elif kind == "table":
            header, rows = payload
            lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows] + [""]
        elif kind == "figure":
            path, caption = payload
            lines += [f"![{Path(path).stem}]({Path(path).relative_to(out).as_posix()})", "", f"*{caption}*", ""]
    if rep.missing:
        lines += ["## Missing", ""] + [f"- {m}" for m in rep.missing] + [""]
    return "\n".join(lines)


_CSS = (
    "body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
    "td:first-child,th:first-child{text-align:left}th{background:#f3f3f3}img{max-width:100%}"
    "figcaption{color:#555;font-size:90%;margin-bottom:1.5em}"
)


def _html(rep: Report, title: str) -> str:
    e = html.escape
    parts = [
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{e(title)}</title>"
        f"<style>{_CSS}</style></head><body><h1>{e(title)}</h1>"
    ]
    for kind, payload in rep.blocks:
        if kind == "h2":
            parts.append(f"<h2>{e(str(payload))}</h2>")
        elif kind == "p":
            parts.append(f"<p>{e(str(payload))}</p>")
        elif kind == "table":
            header, rows = payload
            parts.append("<table><tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows]
            parts.append("</table>")
        elif kind == "figure":
            path, caption = payload
            data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
            parts.append(
                f"<figure><img src='data:image/png;base64,{data}' alt='{e(caption)}'>"
                f"<figcaption>{e(caption)}</figcaption></figure>"
            )
    if rep.missing:
        parts.append("<h2>Missing</h2><ul>" + "".join(f"<li>{e(m)}</li>" for m in rep.missing) + "</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _write(rep: Report, out: Path, title: str) -> Path:
    md = out / "report.md"
    atomic_write_text(md, _md(rep, title, out))
    atomic_write_text(out / "report.html", _html(rep, title))
    log.info(
        "report: %s (%d figures, %d missing pieces)", md, sum(k == "figure" for k, _ in rep.blocks), len(rep.missing)
    )
    return md


def figure_count(html_text: str) -> int:
    """Number of embedded PNG figures in a report.html (used by tests and the demo summary)."""
    return len(re.findall(r"data:image/png;base64,", html_text))
