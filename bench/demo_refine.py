"""Which test-time refinement the demo shows: feature or photometric matching, and how many steps.

    python -m bench.demo_refine --demo demo-out [--frames 30] [--steps 5 10 20]

Refines the demo's DFNet and DFNet_dm runs (``DEMO/dfnet``, ``DEMO/dfnet_dm``) on evenly spread test frames
of its scene with each matching kind and step count (the refinement's own rates and pivot update:
:class:`dfnet.localization.refine.RefineConfig`), and reports the median errors before and after and the
milliseconds per image (one torch thread). The demo's ``refine_steps`` and ``refine_matching`` are read off
this table. Writes section ``demo-refine``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from bench._report import add_section_args, command_line, heading, machine, table, write_section
from bench.dm import refine_gains
from dfnet.localization.matching import MatchingConfig
from dfnet.localization.refine import RefineConfig

RUNS = ("dfnet", "dfnet_dm")
KINDS = ("feature", "photometric")


def markdown(res: dict, command: str, title: str = "") -> str:
    rows = []
    for run, r in res["runs"].items():
        b = r["before"]
        for x in r["runs"]:
            rows.append(
                [
                    run,
                    x["config"],
                    str(x["steps"]),
                    f"{b['median_t_m']:.3f} / {b['median_r_deg']:.2f}",
                    f"{x['median_t_m']:.3f} / {x['median_r_deg']:.2f}",
                    f"{x['median_t_m'] / b['median_t_m']:.2f} / {x['median_r_deg'] / b['median_r_deg']:.2f}",
                    f"{x['ms_per_image']:.0f}",
                ]
            )
    header = ["run", "matching", "steps", "before (m / deg)", "after (m / deg)", "after / before", "ms/image"]
    return "\n".join(
        [
            heading("Which refinement the demo shows", title),
            "",
            f"Command: `{command}`. Machine: {res['machine']}, one torch thread. Demo folder `{res['demo']}`; "
            f"{res['frames']} evenly spread test frames of its scene.",
            "",
            *table(header, rows),
        ]
    )


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--demo", type=Path, required=True, help="a finished `dfnet demo` folder")
    ap.add_argument("--frames", type=int, default=30, help="test frames refined")
    ap.add_argument("--steps", type=int, nargs="+", default=[5, 10, 20], help="refinement step counts")
    add_section_args(ap, "demo-refine")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfgs = {kind: RefineConfig(matching=MatchingConfig(matching=kind)) for kind in KINDS}
    runs = {
        name: refine_gains(a.demo / name, a.demo / "scene", a.frames, tuple(a.steps), cfgs)
        for name in RUNS
        if (a.demo / name / "model.pt").is_file()
    }
    res = {"machine": machine(), "demo": str(a.demo), "frames": a.frames, "runs": runs}
    md = markdown(res, command_line("bench.demo_refine", argv), a.title)
    write_section(a.section, md, res)
    print(md)


if __name__ == "__main__":
    main()
