"""Run (or resume) the full demo and record its results table in docs/benchmarks.md (section 'demo').

    python -m bench.demo [--out demo-out [MORE_DEMO_FOLDERS...]]

A finished demo folder is only read again (every stage is recorded as done in its state.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

from bench._report import add_section_args, heading, machine, write_section
from dfnet.pipeline.demo import DEMO_PRESETS, run_demo, summary_table


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", nargs="+", default=["demo-out"], help="demo folders (several: one table each, "
                   "e.g. repeated fresh-clone runs)")
    p.add_argument("--note", default="", help="how the demo folders were made, printed with the results")
    p.add_argument("--unlabeled-walk", choices=["route", "test"], default=DEMO_PRESETS["full"].unlabeled_walk,
                   help="the demo's unlabeled walk (DemoConfig.unlabeled_walk) the folders were made with")
    add_section_args(p, "demo")
    a = p.parse_args(argv)
    cfg = dataclasses.replace(DEMO_PRESETS["full"], unlabeled_walk=a.unlabeled_walk)
    md = (f"{heading('Full demo (`make demo`, i.e. `dfnet demo`)', a.title)}\nMachine: {machine()} "
          f"(OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}).{(' ' + a.note) if a.note else ''}\n\n"
          f"Settings: {cfg.n_train} training frames; NeRF-H {cfg.nerf_minutes:g} min (then the frame-code NeRF-W, "
          f"{cfg.nerfw_minutes:g} min) on one core beside the baseline ({cfg.apr_minutes:g} CPU-min); DFNet "
          f"{cfg.apr_minutes:g} min on both cores; DFNet_dm {cfg.finetune_minutes:g} min; refinement "
          f"{cfg.refine_steps} steps; unlabeled walk '{cfg.unlabeled_walk}'. Test sequence of the synthetic room "
          f"(100 frames).\n")
    runs = []
    for i, out in enumerate(a.out, 1):
        res = run_demo(out, cfg, progress=False)
        state = json.loads((res.out / "state.json").read_text())
        seconds = {k: v["seconds"] for k, v in state.items()}
        times = ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items())
        md += (f"\n{f'Run {i}: p' if len(a.out) > 1 else 'P'}ipeline time {sum(seconds.values()):.0f} s ({times})."
               f"\n\n```\n{summary_table(res.results)}\n```\n")
        runs.append({"results": res.results, "stage_seconds": seconds})
    write_section(a.section, md, runs[0] if len(runs) == 1 else {"runs": runs})
    print(md)


if __name__ == "__main__":
    main()
