"""Run (or resume) the full demo and record its results table in docs/benchmarks.md (section 'demo').

    python -m bench.demo [--out demo-out]

A finished demo folder is only read again (every stage is recorded as done in its state.json).
"""

from __future__ import annotations

import argparse
import json
import os

from bench._report import machine, write_section
from dfnet.pipeline.demo import DEMO_PRESETS, run_demo, summary_table


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="demo-out")
    p.add_argument("--note", default="", help="how the demo folder was made, printed with the results")
    a = p.parse_args(argv)
    cfg = DEMO_PRESETS["full"]
    res = run_demo(a.out, cfg, progress=False)
    state = json.loads((res.out / "state.json").read_text())
    times = ", ".join(f"{k} {v['seconds']:.0f} s" for k, v in state.items())
    total = sum(v["seconds"] for v in state.values())
    md = (f"## Full demo (`make demo`, i.e. `dfnet demo`)\nMachine: {machine()} "
          f"(OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}). Pipeline time {total:.0f} s "
          f"({times}).{(' ' + a.note) if a.note else ''}\n\n"
          f"Settings: {cfg.n_train} training frames; NeRF-H {cfg.nerf_minutes:g} min (then the frame-code NeRF-W, "
          f"{cfg.nerfw_minutes:g} min) on one core beside the baseline ({cfg.apr_minutes:g} CPU-min); DFNet "
          f"{cfg.apr_minutes:g} min on both cores; DFNet_dm {cfg.finetune_minutes:g} min; refinement "
          f"{cfg.refine_steps} steps.\n\nTest sequence of the synthetic room (100 frames):\n\n"
          f"```\n{summary_table(res.results)}\n```\n")
    write_section("demo", md, {"results": res.results, "stage_seconds": {k: v["seconds"] for k, v in state.items()}})
    print(md)


if __name__ == "__main__":
    main()
