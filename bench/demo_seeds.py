"""The demo's first links over rooms and seeds: the PoseNet-style baseline, DFNet and DFNet_dm at the demo's counts.

    python -m bench.demo_seeds --work bench-out/demo-seeds --rooms 0 1 --seeds 0 1 [--set lr=1e-3] [--tag lr1e3]

``make demo`` prints one draw: room 0 (the demo's scene) and training seed 0. This script trains both
regressors of the 'full' demo preset (``DemoConfig.baseline_epochs`` / ``dfnet_epochs`` of the ``synthetic``
preset, NeRF-H at ``nerf_steps``) on rooms made with other ``make_scene`` seeds and with other training
seeds, and writes the test medians side by side, so that a difference can be told from the spread of the
draws. ``--set KEY=VALUE`` overrides a field of both regressors' preset (a variant, named by ``--tag``);
``--dfnet-epochs`` changes DFNet's count only. ``--from-baseline`` is the warm-start control: each regressor
starts from the finished baseline run of its draw (``--weights BASELINE/model.pt``) and trains DFNet's
epoch count, so DFNet (pose-only phase, then its own losses) is compared with the baseline trained on for the
same epochs (variant 'from-baseline'). ``--kinds dfnet_dm`` adds the second link: the demo's fine-tuning of
each draw's DFNet (every 5th test frame, unlabeled, under the demo's paper protocol). Everything runs with
one torch thread; a finished run is only evaluated again, so the script resumes and several invocations
(other seeds, other variants) can run side by side on one WORK folder before a last one writes the section
from all of them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from bench._report import add_section_args, command_line, heading, machine, table, write_section
from dfnet.pipeline.demo import DEMO_PRESETS, demo_scene, demo_trainings, demo_unlabeled

KINDS = ("baseline", "dfnet", "dfnet_dm")
"""'dfnet_dm': the demo's fine-tuning (``DemoConfig.finetune_epochs``, ``finetune_protocol``) of the draw's DFNet."""
FROM_BASELINE = "from-baseline"
"""Variant of ``--from-baseline``: both regressors start from the draw's baseline run."""


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def room(work: Path, seed: int) -> tuple[Path, Path]:
    """Scene and NeRF-H of room ``seed`` (made and trained unless finished)."""
    from dfnet.training.nerf import train_nerf

    cfg, base = DEMO_PRESETS["full"], work / f"room-{seed}"
    scene, nerf = demo_scene(base / "scene", cfg, seed), base / "nerf"
    if not (nerf / "model.pt").is_file():
        train_nerf(scene, nerf, demo_trainings(cfg).nerf, resume=(nerf / "checkpoint.pt").is_file(), progress=False)
    return scene, nerf


def regressor(
    scene: Path,
    nerf: Path,
    out: Path,
    kind: str,
    seed: int,
    overrides: dict,
    tag: str,
    epochs: dict[str, int],
) -> None:
    """Train one regressor unless finished (``bench-run.json``: what it is and its training CPU seconds), then
    evaluate it. ``epochs``: 'baseline' and 'dfnet' -> epoch count."""
    from dfnet.evaluation.run_eval import evaluate_run
    from dfnet.training.dfnet import train_dfnet

    demo = dataclasses.replace(DEMO_PRESETS["full"], dfnet_epochs=epochs["dfnet"], baseline_epochs=epochs["baseline"])
    t = demo_trainings(demo, seed=seed, **overrides)
    cfg = t.baseline if kind == "baseline" else t.dfnet
    if not (out / "bench-run.json").is_file():
        t0 = time.process_time()
        train_dfnet(scene, nerf, out, cfg, resume=(out / "checkpoint.pt").is_file(), progress=False)
        _record(out, kind, seed, tag, time.process_time() - t0)
    evaluate_run(out, "test")


def finetuned(scene: Path, nerf: Path, dfnet_run: Path, out: Path, seed: int, tag: str) -> None:
    """The demo's DFNet_dm of ``dfnet_run`` (fine-tuned on the frames the demo fine-tunes on,
    ``demo_unlabeled``) unless finished, then evaluated."""
    from dfnet.evaluation.run_eval import evaluate_run
    from dfnet.training.finetune import finetune

    if not (out / "bench-run.json").is_file():
        t0 = time.process_time()
        demo = DEMO_PRESETS["full"]
        unlabeled = demo_unlabeled(scene, demo)
        cfg = demo_trainings(demo).finetune
        finetune(dfnet_run, nerf, unlabeled, out, cfg, resume=(out / "checkpoint.pt").is_file(), progress=False)
        _record(out, "dfnet_dm", seed, tag, time.process_time() - t0)
    evaluate_run(out, "test")


def _record(out: Path, kind: str, seed: int, tag: str, cpu_s: float) -> None:
    """``bench-run.json``: what the finished run in ``out`` is and its training CPU seconds."""
    who = {"room": out.parent.name.removeprefix("room-"), "kind": kind, "seed": seed, "variant": tag or "demo"}
    (out / "bench-run.json").write_text(json.dumps({**who, "train_cpu_s": round(cpu_s, 1)}))


def collect(work: Path) -> dict[str, dict]:
    """Every evaluated run under ``work``: 'ROOM / KIND / SEED / VARIANT / EPOCHS' -> its record and results."""
    runs = {}
    for path in sorted(work.glob("room-*/*/bench-run.json")):
        if (path.parent / "eval-test.json").is_file():
            rec = json.loads(path.read_text())
            ev = json.loads((path.parent / "eval-test.json").read_text())
            met = json.loads((path.parent / "metrics.json").read_text())
            rec |= {k: ev[k] for k in ("median_t_m", "median_r_deg")} | {k: met[k] for k in ("steps", "epochs")}
            runs[" / ".join(str(rec[k]) for k in ("room", "kind", "seed", "variant", "epochs"))] = rec
    return runs


def markdown(res: dict, a: argparse.Namespace, cmd: str) -> str:
    demo = DEMO_PRESETS["full"]
    lines = [
        heading("The demo's first link over rooms and seeds", a.title),
        "",
        f"Command: `{cmd}` (the last of the invocations that filled `--work`; each run's folder holds its model; "
        "how runs not trained by it were made is below). "
        f"Machine: {machine()}, one torch thread per run. Demo preset 'full': {demo.n_train} training frames at "
        f"{demo.height}x{demo.width}, NeRF-H {demo.nerf_steps} steps, the baseline {demo.baseline_epochs} "
        "epochs, DFNet the epochs shown (the demo: "
        f"{demo.dfnet_epochs}), the `synthetic` preset otherwise. Room 0 is the demo's scene. Test medians "
        "(m / °) and training CPU-seconds ('-': trained on 2 threads inside a demo).",
        *([a.note] if a.note else []),
        "",
    ]
    rows = []
    for key, r in sorted(res["runs"].items()):
        rows.append(
            [
                key,
                f"{r['median_t_m']:.3f} / {r['median_r_deg']:.2f}",
                str(r["steps"]),
                "-" if r["train_cpu_s"] is None else f"{r['train_cpu_s']:.0f}",
            ]
        )
    lines += table(["run (room / kind / seed / variant / epochs)", "test median t / r", "steps", "CPU-s"], rows)
    lines.append("")
    for group in sorted({(r["kind"], r["variant"], r["epochs"]) for r in res["runs"].values()}):
        got = [r for r in res["runs"].values() if (r["kind"], r["variant"], r["epochs"]) == group]
        t, rot = (sum(r[k] for r in got) / len(got) for k in ("median_t_m", "median_r_deg"))
        lines.append(
            f"- {group[0]}, variant '{group[1]}', {group[2]} epochs, {len(got)} run{'s' * (len(got) > 1)}: mean of "
            f"the medians {t:.3f} m / {rot:.2f}°"
        )
    counts = {"baseline": demo.baseline_epochs, "dfnet": demo.dfnet_epochs, "dfnet_dm": demo.finetune_epochs}
    lines += _wins(res["runs"].values(), counts)
    return "\n".join(lines) + "\n"


def _wins(runs, demo_epochs: dict[str, int]) -> list[str]:
    """Per variant, in how many draws (room, seed) DFNet is below the baseline and DFNet_dm below DFNet (at the
    demo's counts; variant 'from-baseline': both regressors at DFNet's count from the same baseline run)."""
    by_draw: dict[tuple, dict] = {}
    for r in runs:
        counts = demo_epochs if r["variant"] != FROM_BASELINE else {**demo_epochs, "baseline": demo_epochs["dfnet"]}
        if r["epochs"] == counts[r["kind"]]:
            by_draw.setdefault((r["variant"], r["room"], r["seed"]), {})[r["kind"]] = r
    lines = []
    for variant in sorted({v for v, _, _ in by_draw}):
        what = (
            "both from the draw's baseline run"
            if variant == FROM_BASELINE
            else f"variant '{variant}' at the demo's counts"
        )
        for lower, upper, link in (
            ("dfnet", "baseline", "DFNet below the baseline"),
            ("dfnet_dm", "dfnet", "DFNet_dm below DFNet"),
        ):
            pairs = [d for (v, _, _), d in by_draw.items() if v == variant and lower in d and upper in d]
            if pairs:
                wins = [sum(d[lower][k] < d[upper][k] for d in pairs) for k in ("median_t_m", "median_r_deg")]
                lines.append(
                    f"- {what}, {link} in {wins[0]} of {len(pairs)} draws (room, seed) in median translation and in "
                    f"{wins[1]} in median rotation"
                )
    return lines


def draw_run(a: argparse.Namespace, scene: Path, nerf: Path, r: int, s: int, kind: str, overrides: dict) -> str:
    """Train and evaluate one regressor of draw (room ``r``, seed ``s``) as ``a`` asks; its run name.
    With ``--from-baseline`` the draw's baseline run (trained first if missing) is its starting point."""
    demo = DEMO_PRESETS["full"]
    tag = FROM_BASELINE if a.from_baseline else a.tag
    longer = kind != "baseline" and a.dfnet_epochs != demo.dfnet_epochs
    name = f"{kind}-s{s}" + (f"-{tag}" if tag else "") + (f"-{a.dfnet_epochs}ep" if longer else "")
    if kind == "dfnet_dm":  # from the draw's DFNet of the same variant
        dfnet = a.work / f"room-{r}" / draw_run(a, scene, nerf, r, s, "dfnet", overrides)
        finetuned(scene, nerf, dfnet, a.work / f"room-{r}" / name, s, tag)
        return name
    epochs = {"baseline": demo.baseline_epochs, "dfnet": a.dfnet_epochs}
    if a.from_baseline:
        start = a.work / f"room-{r}" / f"baseline-s{s}"
        if not (start / "bench-run.json").is_file():
            regressor(scene, nerf, start, "baseline", s, {}, "", epochs)
        overrides, epochs = {"weights": str(start / "model.pt")}, {"baseline": a.dfnet_epochs, "dfnet": a.dfnet_epochs}
    regressor(scene, nerf, a.work / f"room-{r}" / name, kind, s, overrides, tag, epochs)
    return name


def main(argv: list[str] | None = None) -> None:
    import sys

    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=Path("bench-out/demo-seeds"))
    ap.add_argument("--rooms", type=int, nargs="+", default=[0, 1], help="make_scene seeds")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds")
    ap.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="override of both regressors' preset")
    ap.add_argument("--tag", default="", help="name of the --set variant in run names")
    ap.add_argument("--dfnet-epochs", type=int, default=DEMO_PRESETS["full"].dfnet_epochs)
    ap.add_argument(
        "--from-baseline",
        action="store_true",
        help="both regressors start from the draw's finished baseline run and train DFNet's epochs",
    )
    ap.add_argument("--note", default="", help="how runs not trained by this script were made")
    ap.add_argument("--only-run", action="store_true", help="train and evaluate, but write no section")
    add_section_args(ap, "demo-seeds")
    a = ap.parse_args(argv)
    if a.set and not a.tag:
        ap.error("--set needs a --tag to name the variant")
    if a.from_baseline and (a.set or a.tag):
        ap.error("--from-baseline is its own variant; leave out --set and --tag")
    torch.set_num_threads(1)
    overrides = {k: _value(v) for k, v in (s.split("=", 1) for s in a.set)}
    for r in a.rooms:
        scene, nerf = room(a.work, r)
        for s in a.seeds:
            for kind in a.kinds:
                name = draw_run(a, scene, nerf, r, s, kind, overrides)
                print(f"room {r}: {name} done", flush=True)
    if a.only_run:
        return
    res = {"runs": collect(a.work)}
    write_section(a.section, markdown(res, a, command_line("bench.demo_seeds", argv, drop=("--note",))), res)


if __name__ == "__main__":
    main()
