"""``dfnet demo``: the whole pipeline on the embedded synthetic scene."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import arg
from dfnet.cli.main import Command


@dataclass(frozen=True)
class DemoOptions:
    out: Path = arg(Path("demo-out"), help="output folder (rerun the same command to resume)")
    quick: bool = arg(False, help="a shortened run (under 2 minutes), as the tests use")
    device: str | None = arg(None, help="cpu, cuda, cuda:1 (default: CUDA when present)")
    progress: bool = arg(True, help="show progress bars inside each stage")


def run(o: DemoOptions) -> int:
    import time

    from dfnet.config import preset
    from dfnet.pipeline.demo import DEMO_PRESETS, run_demo, summary_table

    t0 = time.monotonic()
    res = run_demo(o.out, preset(DEMO_PRESETS, "quick" if o.quick else "full"), device=o.device, progress=o.progress)
    print()
    print(summary_table(res.results, res.oracle))
    print(
        f"\npipeline time {time.monotonic() - t0:.0f} s; report: {res.report} (and {res.report.with_suffix('.html')})"
    )
    return 0


COMMANDS = [Command(("demo",), DemoOptions, run, "run the whole pipeline on the synthetic scene and write a report")]
