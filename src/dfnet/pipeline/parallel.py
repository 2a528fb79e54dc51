"""Run independent jobs side by side on the CPU cores, one process and ``threads`` torch threads each.

Two small trainings with one thread each use two cores better than the same trainings one after the
other with two threads each (the CPU presets' convolutions are too small for intra-op threads to scale).
Processes are spawned (not forked: a fork of a process whose OpenMP pool has started can hang), so each
job is a picklable callable such as a ``functools.partial`` of a module-level function.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any


def _call_with_threads(threads: int, job: Callable[[], Any]) -> Any:
    import torch

    torch.set_num_threads(threads)
    return job()


def side_by_side_possible(device: str | None) -> bool:
    """Whether jobs should run side by side: on a CPU with at least two cores (one GPU runs them best one
    after the other)."""
    import torch

    on_cpu = device == "cpu" or (device is None and not torch.cuda.is_available())
    return on_cpu and (os.cpu_count() or 1) >= 2


def run_side_by_side(jobs: Sequence[Callable[[], Any]], threads: int = 1, workers: int | None = None) -> list[Any]:
    """Run ``jobs`` in parallel processes (at most ``workers`` at a time; default all) and return their
    results in order; the first error is raised after every job has ended (so each trainer gets to write
    its checkpoint). With one worker (or one job) the jobs run one after the other in this process, its
    thread setting untouched, and the first error stops them."""
    workers = min(len(jobs), workers or len(jobs))
    if workers <= 1:
        return [job() for job in jobs]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(_call_with_threads, threads, job) for job in jobs]
        errors = [f.exception() for f in futures]
    for e in errors:
        if e is not None:
            raise e
    return [f.result() for f in futures]


__all__ = ["run_side_by_side", "side_by_side_possible"]
