"""Real-scene benchmark on a CPU: 7-Scenes redkitchen (1000 frames), every stage of the method, one section.

Rows: NeRF-H test PSNR / SSIM for histogram, frame and no appearance conditioning; the nearest-camera
oracle, the retrieval baseline, the PoseNet-style baseline and DFNet at an equal CPU budget; DFNet_dm under
the paper protocol (every 5th test frame unlabeled, all test frames evaluated) and the clean protocol
(sequence3), feature and photometric; test-time refinement (feature and photometric) with ms per image.

Every stage is a ``dfnet`` command run as a child process with one torch thread (``OMP_NUM_THREADS=1``);
its CPU time (the child's user + system time) is recorded in ``WORK/<stage>/bench-stage.json``. A stage
whose result file exists is reused, so the script resumes: run pieces as they become possible
(``--stages nerf-histogram retrieval``) and write the section from whatever is there (``--stages none``).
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
STAGE_FILE = "bench-stage.json"


@dataclass(frozen=True)
class Stage:
    name: str
    commands: tuple[tuple[str, ...], ...]
    """``dfnet`` argument lists, run in order."""
    done: str
    """File (relative to the stage folder) whose presence means the stage is finished."""
    needs: tuple[str, ...] = ()


def stages(a: argparse.Namespace) -> list[Stage]:
    w, data = a.work, str(a.data)
    out: list[Stage] = []
    for app in ("histogram", "frame", "none"):
        steps = a.nerf_steps if app == "histogram" else a.nerf_compare_steps
        out.append(Stage(f"nerf-{app}", (
            ("nerf", "train", data, "--out", f"{w}/nerf-{app}", "--preset", "cpu", "--appearance", app,
             "--steps", str(steps), "--seed", "0"),
            ("nerf", "eval", f"{w}/nerf-{app}", "--split", "test", "--json")), "eval-test.json"))
    out.append(Stage("nerf-histogram-compare", (
        ("nerf", "train", data, "--out", f"{w}/nerf-histogram-compare", "--preset", "cpu", "--appearance",
         "histogram", "--steps", str(a.nerf_compare_steps), "--seed", "0"),
        ("nerf", "eval", f"{w}/nerf-histogram-compare", "--split", "test", "--json")), "eval-test.json"))
    out.append(Stage("retrieval", (("retrieval", data, "--out", f"{w}/retrieval", "--weights", a.weights,
                                    "--device", "cpu"),), "eval-test.json"))
    budget = ("--minutes", str(a.budget), "--budget-clock", "process", "--weights", a.weights, "--device", "cpu")
    for s in a.seeds:
        out.append(Stage(f"baseline-s{s}", (
            ("train", data, "--out", f"{w}/baseline-s{s}", "--preset", "cpu", "--triplet", "none", "--no-rvs",
             "--no-render-pairs", "--seed", str(s), "--no-progress", *budget),
            ("eval", f"{w}/baseline-s{s}", "--json", "--device", "cpu")), "eval-test.json"))
        out.append(Stage(f"dfnet-s{s}", (
            ("train", data, "--nerf", f"{w}/nerf-histogram", "--out", f"{w}/dfnet-s{s}", "--preset", "cpu",
             "--seed", str(s), "--no-progress", *budget),
            ("eval", f"{w}/dfnet-s{s}", "--json", "--device", "cpu")), "eval-test.json", ("nerf-histogram",)))
    src = f"dfnet-s{a.seeds[0]}"
    for protocol in ("paper", "clean"):
        unl = f"{data}:test" if protocol == "paper" else data
        for matching in ("feature", "photometric"):
            name = f"dm-{protocol}-{matching}"
            out.append(Stage(name, (
                ("finetune", f"{w}/{src}", "--nerf", f"{w}/nerf-histogram", "--unlabeled", unl, "--out",
                 f"{w}/{name}", "--preset", "cpu", "--protocol", protocol, "--matching", matching, "--minutes",
                 str(a.finetune_minutes), "--budget-clock", "process", "--device", "cpu", "--no-progress"),
                ("eval", f"{w}/{name}", "--json", "--device", "cpu")), "eval-test.json", (src, "nerf-histogram")))
    for run in (src, "dm-paper-feature", "dm-paper-photometric", "dm-clean-feature", "dm-clean-photometric"):
        out.append(Stage(f"refine-{run}", (("@refine", f"{w}/{run}", str(a.refine_frames), str(a.refine_steps)),),
                         "refine.json", (run, "nerf-histogram")))
    return out


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_stage(st: Stage, work: Path) -> dict:
    """Run the stage's commands (each one thread); their CPU and wall times."""
    folder = work / st.name
    folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    rec = {"commands": [], "cpu_s": [], "wall_s": []}
    for cmd in st.commands:
        argv = ([sys.executable, "-m", "bench.redkitchen", "--refine-one", *cmd[1:]] if cmd[0] == "@refine"
                else [sys.executable, "-m", "dfnet", *cmd])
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


def refine_one(run: Path, n_frames: int, steps: int) -> None:
    """Refinement (feature and photometric, ``steps`` steps) of ``n_frames`` evenly spread test frames."""
    import torch

    from bench.dm import REFINE_CONFIGS, refine_gains

    torch.set_num_threads(1)
    cfgs = {"feature": REFINE_CONFIGS["pivot 0.01 / 0.03"],
            "photometric": REFINE_CONFIGS["pivot 0.01 / 0.03, photometric"]}
    data = json.loads((run / "config.json").read_text())["data"]
    t0 = time.process_time()
    res = refine_gains(run, Path(data), n_frames, (steps,), cfgs)
    res["cpu_s"] = round(time.process_time() - t0, 1)
    out = run.parent / f"refine-{run.name}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "refine.json").write_text(json.dumps(res, indent=2) + "\n")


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
    from dfnet.evaluation.oracle import oracle_summary

    res: dict = {"nerf": {}, "poses": {}, "refine": {}, "cpu_min": {}}
    for name in ("nerf-histogram", "nerf-frame", "nerf-none", "nerf-histogram-compare"):
        if (e := _load(work, name)) is not None:
            steps = json.loads((work / name / "config.json").read_text())["config"].get("steps")
            res["nerf"][name] = {"psnr": e["psnr"], "ssim": e["ssim"], "n": e["n"], "steps": steps}
    res["poses"]["oracle"] = oracle_summary(load_scene(a.data), "test")
    for name in ["retrieval", *(f"{k}-s{s}" for k in ("baseline", "dfnet") for s in a.seeds),
                 *(f"dm-{p}-{m}" for p in ("paper", "clean") for m in ("feature", "photometric"))]:
        if (e := _load(work, name)) is not None:
            res["poses"][name] = e
            if name.startswith(("dfnet", "baseline")):
                res["poses"][name]["train"] = json.loads((work / name / "metrics.json").read_text())
            if name.startswith("dm-"):
                res["poses"][name]["finetune"] = json.loads((work / name / "metrics.json").read_text())
    for p in sorted(work.glob("refine-*/refine.json")):
        res["refine"][p.parent.name[len("refine-"):]] = json.loads(p.read_text())
    for p in sorted(work.glob(f"*/{STAGE_FILE}")):
        res["cpu_min"][p.parent.name] = _cpu_min(work, p.parent.name)
    return res


def markdown(res: dict, a: argparse.Namespace, command: str) -> str:
    cpu = res["cpu_min"]
    lines = [heading("Real frames on a CPU: 7-Scenes redkitchen, 1000 frames", a.title), "",
             f"Command: `{command}` (stages resumed from `{a.work}`; each stage's commands and CPU times are in "
             f"`docs/bench-{a.section}.json`). Machine: {machine()}; every stage one torch thread, budgets in "
             "process CPU time (the 2 cores were shared with other jobs, so wall times are longer). "
             "Data: train = sequence1 (700 frames, 10% held out for DFNet's selection), test = sequence2 "
             "(200), unlabeled = sequence3 (100). ImageNet VGG16 from `dfnet weights` (the PyPI sdist route).",
             "", "NeRF-H (`--preset cpu`: grid field at 60x80), test split:", ""]
    rows = [[name[len("nerf-"):], _fmt(r["steps"], "d"), _fmt(cpu.get(name), ".1f"), f"{r['psnr']:.2f}",
             f"{r['ssim']:.3f}"] for name, r in res["nerf"].items()]
    lines += table(["appearance", "steps", "CPU-min (train+eval)", "test PSNR (dB)", "SSIM"], rows)
    label = {"oracle": "nearest-camera oracle (ground truth)", "retrieval": "retrieval (ImageNet VGG16 pool5)"}
    lines += ["", f"Poses on the 200 test frames (DFNet and baseline: `--preset cpu`, {a.budget} CPU-min each; "
              f"DFNet_dm: {a.finetune_minutes} CPU-min from `dfnet-s{a.seeds[0]}`):", ""]
    rows = []
    for name, r in res["poses"].items():
        tr = r.get("train") or r.get("finetune") or {}
        rows.append([label.get(name, name), f"{r['median_t_m']:.3f}", f"{r['median_r_deg']:.2f}",
                     f"{r['mean_t_m']:.3f}", f"{r['mean_r_deg']:.2f}", _fmt(r.get("ms_per_image"), ".1f"),
                     _fmt(tr.get("steps"), "d"), _fmt(cpu.get(name), ".1f")])
    lines += table(["method", "median t (m)", "median r (deg)", "mean t (m)", "mean r (deg)", "ms/image", "steps",
                    "CPU-min"], rows)
    for kind in ("baseline", "dfnet"):
        runs = [res["poses"].get(f"{kind}-s{s}") for s in a.seeds]
        done = [r for r in runs if r is not None]
        if len(done) > 1:
            lines.append(f"\n{kind} over {len(done)} seeds: mean of the medians {_mean(done, 'median_t_m'):.3f} m / "
                         f"{_mean(done, 'median_r_deg'):.2f} deg.")
    if res["refine"]:
        lines += ["", "Test-time refinement (pivot update, lr 0.01 rad / 0.03 m; evenly spread test frames):", ""]
        rows = []
        for run, r in res["refine"].items():
            for x in r["runs"]:
                rows.append([run, x["config"], str(r["n_frames"]),
                             f"{r['before']['median_t_m']:.3f} / {r['before']['median_r_deg']:.2f}", str(x["steps"]),
                             f"{x['median_t_m']:.3f} / {x['median_r_deg']:.2f}", f"{x['ms_per_image']:.0f}"])
        lines += table(["run", "matching", "frames", "before (m / deg)", "steps", "after (m / deg)", "ms/image"],
                       rows)
    missing = [s.name for s in stages(a) if s.name not in cpu]
    if missing:
        lines += ["", f"Not run yet (no result in the work folder): {', '.join(missing)}."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--refine-one"]:
        refine_one(Path(argv[1]), int(argv[2]), int(argv[3]))
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--work", type=Path, default=Path("bench-out/redkitchen"))
    ap.add_argument("--weights", default="imagenet", help="ImageNet VGG16: imagenet (the cache) or a file")
    ap.add_argument("--nerf-steps", type=int, default=7000, help="steps of the NeRF-H that DFNet renders with")
    ap.add_argument("--nerf-compare-steps", type=int, default=2000, help="steps of the appearance comparison")
    ap.add_argument("--budget", type=float, default=30.0, help="CPU-minutes of the baseline and of DFNet")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--finetune-minutes", type=float, default=5.0, help="CPU-minutes of each DFNet_dm run")
    ap.add_argument("--refine-frames", type=int, default=20)
    ap.add_argument("--refine-steps", type=int, default=50)
    ap.add_argument("--stages", nargs="*", default=None, help="stages to run (default all; 'none': only write)")
    add_section_args(ap, "redkitchen")
    a = ap.parse_args(argv)
    a.work = a.work.resolve()
    todo = stages(a)
    wanted = None if a.stages is None else set(a.stages)
    for st in todo:
        if (wanted is not None and st.name not in wanted) or (a.work / st.name / st.done).is_file():
            continue
        if (a.work / st.name / STAGE_FILE).is_file():  # commands ran, the result is missing: rerun
            (a.work / st.name / STAGE_FILE).unlink()
        run_stage(st, a.work)
    res = collect(a.work, a)
    res["stages"] = {p.parent.name: json.loads(p.read_text()) for p in sorted(a.work.glob(f"*/{STAGE_FILE}"))}
    write_section(a.section, markdown(res, a, command_line("bench.redkitchen", argv)), res)


if __name__ == "__main__":
    main()
