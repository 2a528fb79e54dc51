"""A resumable sequence of pipeline stages with stage-level progress and an ETA.

Each finished stage is recorded in ``state.json`` (written atomically) with its wall time, its CPU time
(this process and the worker processes it waited for) and a small JSON result; a rerun skips recorded
stages, and a stage that was interrupted is called again with ``resume=True`` so its trainer continues
from its own checkpoint.
"""

from __future__ import annotations

import json
import logging
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dfnet.atomic import atomic_write_json

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Stage:
    name: str
    """Key in state.json."""
    title: str
    """What a person reads in the progress line."""
    estimate_s: float
    """Expected wall time, for the ETA."""
    run: Callable[[bool], Any]
    """Called with ``resume`` (True when an earlier attempt was interrupted); returns a JSON-able result."""
    output: Path | None = None
    """What the stage writes; a stage recorded as done whose output has since disappeared runs again."""


def cpu_seconds() -> float:
    """User + system CPU time of this process and of its finished child processes."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _fmt(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    return f"{seconds // 60:d}:{seconds % 60:02d}"


def run_stages(stages: list[Stage], state_path: Path, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the stages not yet recorded as done in ``state_path``; returns ``{name: result}`` for all of them."""
    state: dict[str, Any] = json.loads(state_path.read_text()) if state_path.is_file() else {}
    results: dict[str, Any] = {}
    spent_ratio = 1.0
    for i, stage in enumerate(stages, 1):
        rec = state.get(stage.name, {})
        if rec.get("status") == "done" and (stage.output is None or stage.output.exists()):
            results[stage.name] = rec.get("result")
            echo(f"[{i}/{len(stages)}] {stage.title}: done earlier ({_fmt(rec.get('seconds', 0))}), skipped")
            continue
        remaining = sum(s.estimate_s for s in stages[i - 1 :] if state.get(s.name, {}).get("status") != "done")
        echo(
            f"[{i}/{len(stages)}] {stage.title} (about {_fmt(stage.estimate_s * spent_ratio)}; "
            f"pipeline ETA {_fmt(remaining * spent_ratio)})"
        )
        resume = rec.get("status") == "started"
        state[stage.name] = {"status": "started"}
        atomic_write_json(state_path, state)
        t0, c0 = time.monotonic(), cpu_seconds()
        result = stage.run(resume)
        seconds, cpu = time.monotonic() - t0, cpu_seconds() - c0
        spent_ratio = 0.5 * spent_ratio + 0.5 * (seconds / max(stage.estimate_s, 1e-3))
        state[stage.name] = {"status": "done", "seconds": seconds, "cpu_seconds": cpu, "result": result}
        atomic_write_json(state_path, state)
        results[stage.name] = result
        echo(f"[{i}/{len(stages)}] {stage.title}: finished in {_fmt(seconds)}")
    return results
