"""Run (or resume) the full demo and record its results table in docs/benchmarks.md (section 'demo').

    python -m bench.demo [--out demo-out [MORE_DEMO_FOLDERS...]] [--preset full]

A finished demo folder is only read again (every stage is recorded as done in its state.json). With
several folders (repeated runs) the section also says whether their numbers are identical: every
evaluation key but the timing (``ms_per_image``) is compared exactly.
"""

from __future__ import annotations

import argparse
import json
import os

from bench._report import add_section_args, heading, machine, write_section
from dfnet.config import preset
from dfnet.data.synthetic.trajectory import TEST_VISIT
from dfnet.pipeline.demo import DEMO_PRESETS, UNLABELED_SOURCES, DemoConfig, run_demo, summary_table

TIMING_KEYS = ("ms_per_image",)
"""Evaluation keys that measure time, so differ between runs; every other key must be identical."""


def settings(cfg: DemoConfig) -> str:
    """The demo's sizes and budgets in one sentence."""
    unlabeled = UNLABELED_SOURCES[cfg.finetune_protocol][1]
    if cfg.finetune_protocol == "clean":
        unlabeled += f", walk '{cfg.unlabeled_walk}'"
    return (
        f"{cfg.n_train} training frames at {cfg.height}x{cfg.width}; NeRF-H {cfg.nerf_steps} steps (then the "
        f"frame-code NeRF-W, {cfg.nerfw_steps} steps) on one core beside the baseline (at most "
        f"{cfg.baseline_epochs} epochs, early stop on validation); DFNet {cfg.dfnet_epochs} epochs on both "
        f"cores; DFNet_dm {cfg.finetune_epochs} epochs on {unlabeled}; refinement {cfg.refine_steps} steps of "
        f"{cfg.refine_matching} matching. Test sequence of the synthetic room ({cfg.n_test} frames, "
        f"{TEST_VISIT.chunks} chunks). Every budget is a count of steps or epochs, never a time"
    )


def without_timing(results: dict[str, dict]) -> dict[str, dict]:
    return {k: {m: v for m, v in r.items() if m not in TIMING_KEYS} for k, r in results.items()}


def same_numbers(runs: list[dict]) -> bool:
    """Whether every run's evaluation results are identical, timing keys aside."""
    first = without_timing(runs[0]["results"])
    return all(without_timing(r["results"]) == first for r in runs[1:])


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--out",
        nargs="+",
        default=["demo-out"],
        help="demo folders (several: one table each, e.g. repeated fresh-clone runs)",
    )
    p.add_argument("--preset", choices=sorted(DEMO_PRESETS), default="full", help="the demo preset the folders use")
    p.add_argument("--note", default="", help="how the demo folders were made, printed with the results")
    p.add_argument(
        "--unlabeled-walk",
        choices=["route", "test"],
        default=None,
        help="the demo's unlabeled walk (DemoConfig.unlabeled_walk) the folders were made with",
    )
    add_section_args(p, "demo")
    a = p.parse_args(argv)
    cfg = preset(DEMO_PRESETS, a.preset, unlabeled_walk=a.unlabeled_walk)
    what = "Full demo (`make demo`, i.e. `dfnet demo`)" if a.preset == "full" else f"Demo, preset '{a.preset}'"
    md = (
        f"{heading(what, a.title)}\nMachine: {machine()} "
        f"(OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}).{(' ' + a.note) if a.note else ''}\n\n"
        f"Settings (preset '{a.preset}'): {settings(cfg)}.\n"
    )
    runs = []
    for i, out in enumerate(a.out, 1):
        res = run_demo(out, cfg, progress=False)
        state = json.loads((res.out / "state.json").read_text())
        seconds = {k: v["seconds"] for k, v in state.items()}
        cpu = {k: v["cpu_seconds"] for k, v in state.items() if "cpu_seconds" in v}
        times = ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items())
        cpu_note = (
            f"; CPU time {sum(cpu.values()):.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in cpu.items())})"
            if cpu
            else ""
        )
        md += (
            f"\n{f'Run {i}: p' if len(a.out) > 1 else 'P'}ipeline time {sum(seconds.values()):.0f} s ({times})"
            f"{cpu_note}.\n\n```\n{summary_table(res.results, res.oracle)}\n```\n"
        )
        runs.append({"results": res.results, "oracle": res.oracle, "stage_seconds": seconds, "stage_cpu_seconds": cpu})
    if len(runs) > 1:
        md += (
            "\nThe runs' numbers are "
            + ("identical" if same_numbers(runs) else "**not** identical")
            + f" (every evaluation key but {', '.join(TIMING_KEYS)}).\n"
        )
    write_section(a.section, md, runs[0] if len(runs) == 1 else {"runs": runs})
    print(md)


if __name__ == "__main__":
    main()
