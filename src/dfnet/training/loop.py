"""What every training stage's loop shares: the budget and its clock, the resume-and-overwrite rule, the stop
signal, agreement between ranks, the checkpoint timer, the progress bar and the RNG state of an exact resume.

A stage (:func:`dfnet.training.nerf.train_nerf`, :func:`dfnet.training.dfnet.train_dfnet`,
:func:`dfnet.training.finetune.finetune`) keeps its own state dataclass and step function and runs them
inside a :class:`Loop`::

    start_run(out, resume, force, "dfnet")          # refuses to overwrite a run silently
    with Loop(budget, ctx, elapsed=state.elapsed_s, ...) as loop:
        while not loop.done(steps=..., epochs=...):
            ...one step...
            loop.tick(steps=..., epochs=...)         # shared clock, agreed stop flag, progress bar

Budget rules (one set for every stage): the run ends when any given limit is reached (``steps``,
``epochs``, ``minutes``); the clock ('wall' or 'process' CPU time) counts across resumes; under torchrun
the clock is the mean over ranks and a stop on any rank stops every rank, so all leave on the same step.
"""

from __future__ import annotations

import json
import logging
import random
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from dfnet.errors import ConfigError
from dfnet.training.distributed import DistContext, all_reduce_sum, any_rank

log = logging.getLogger(__name__)

Clock = Literal["wall", "process"]
STATE_FILES = ("checkpoint.pt", "model.pt", "pairs.pt", "metrics.json", "history.json")
"""What a stage leaves in its run folder besides config.json; removed by ``force``."""


@dataclass(frozen=True)
class Budget:
    """How long a stage trains: the first limit reached ends it. Limits left None do not apply."""

    steps: int | None = None
    epochs: int | None = None
    minutes: float | None = None
    clock: Clock = "wall"
    """'wall' (elapsed time) or 'process' (this process's CPU time)."""

    def __post_init__(self) -> None:
        if self.steps is None and self.epochs is None and self.minutes is None:
            raise ConfigError("give a budget: steps, epochs or minutes")
        if self.minutes is not None and self.minutes <= 0:
            raise ConfigError(f"minutes must be positive, got {self.minutes}")

    @property
    def seconds(self) -> float | None:
        return None if self.minutes is None else self.minutes * 60.0

    def fractions(self, steps: int = 0, epochs: float = 0, elapsed: float = 0.0) -> dict[str, float]:
        """How far along each given limit the run is (1: reached)."""
        out = {}
        if self.steps is not None:
            out["steps"] = steps / max(1, self.steps)
        if self.epochs is not None:
            out["epochs"] = epochs / max(1, self.epochs)
        if self.seconds is not None:
            out["time"] = elapsed / self.seconds
        return out

    def done(self, steps: int = 0, epochs: float = 0, elapsed: float = 0.0) -> bool:
        return any(f >= 1 for f in self.fractions(steps, epochs, elapsed).values())

    def spent(self, steps: int = 0, epochs: float = 0, elapsed: float = 0.0) -> float:
        """How much of the budget is used: the fraction of the limit furthest along (at most 1)."""
        return min(1.0, max(self.fractions(steps, epochs, elapsed).values()))

    def binding(self, steps: int = 0, epochs: float = 0, elapsed: float = 0.0) -> str:
        """The limit that ends the run first at the rates so far: the one furthest along."""
        f = self.fractions(steps, epochs, elapsed)
        return max(f, key=f.__getitem__)


def start_run(out: Path, resume: bool, force: bool, stage: str) -> bool:
    """The one resume-and-overwrite rule: ``resume`` continues ``out/checkpoint.pt`` (an error when there is
    none); otherwise a folder holding a run is refused unless ``force``, which removes its state files.
    Returns whether the stage resumes."""
    ckpt = Path(out) / "checkpoint.pt"
    if resume:
        if not ckpt.is_file():
            raise ConfigError(f"{out}: nothing to resume (no checkpoint.pt)")
        return True
    if ckpt.exists() and not force:
        raise ConfigError(
            f"{out}: already holds a {stage} run; pass resume=True (--resume) to continue it, "
            "force=True (--force) to overwrite it, or choose another folder"
        )
    if force:
        for name in STATE_FILES:
            (Path(out) / name).unlink(missing_ok=True)
    return False


def rng_state() -> dict[str, Any]:
    """Every RNG a stage draws from (python, numpy, torch CPU and CUDA), as checkpoint-safe values."""
    np_state = np.random.get_state()
    state = {
        "python": json.dumps(random.getstate()),
        "numpy": {
            "keys": torch.from_numpy(np_state[1].astype(np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "gauss": float(np_state[4]),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    py = json.loads(state["python"])
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


class StopRequest:
    """Turns SIGINT/SIGTERM into a flag so a loop can checkpoint and exit cleanly (context manager).

    A second signal restores the default behaviour (so a second Ctrl-C kills at once).
    """

    def __init__(self):
        self.requested = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum, frame):
        self.requested = True
        signal.signal(signum, self._old.get(signum, signal.SIG_DFL))

    def __enter__(self) -> StopRequest:
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[s] = signal.signal(s, self._handler)
            except ValueError:  # not in the main thread
                pass
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


class Every:
    """True once every ``seconds`` of wall-clock time (for periodic checkpoints)."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self._last = time.monotonic()

    def due(self) -> bool:
        now = time.monotonic()
        if now - self._last >= self.seconds:
            self._last = now
            return True
        return False


def _clock_text(seconds: float) -> str:
    s = max(0, int(round(seconds)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """A tqdm bar along the binding limit of a :class:`Budget`: time left when the time budget binds,
    ``done/total steps`` (or epochs) with their ETA otherwise. Disabled: every method is a no-op."""

    def __init__(self, budget: Budget, desc: str, enabled: bool):
        self.budget, self._bar = budget, None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(
                total=1000, desc=desc, dynamic_ncols=True, bar_format="{desc}: {percentage:3.0f}%|{bar}|{postfix}"
            )
        self._start: tuple[float, float] | None = None  # (monotonic time, fraction) when this process started
        self._fields: dict[str, str] = {}
        self._where = ""

    def set_description(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_description(text, refresh=False)

    def set_postfix(self, **fields: Any) -> None:
        self._fields = {k: str(v) for k, v in fields.items()}
        self._render()

    def update(self, steps: int, epochs: float, elapsed: float) -> None:
        if self._bar is None:
            return
        kind = self.budget.binding(steps, epochs, elapsed)
        frac = self.budget.spent(steps, epochs, elapsed)
        now = time.monotonic()
        if self._start is None:
            self._start = (now, frac)
        if kind == "time":
            self._where = f"{_clock_text(self.budget.seconds - elapsed)} left"
        else:
            t0, f0 = self._start
            eta = "?" if frac <= f0 else _clock_text((now - t0) * (1 - frac) / (frac - f0))
            done, total = (steps, self.budget.steps) if kind == "steps" else (epochs, self.budget.epochs)
            self._where = f"{int(done)}/{total} {kind}, ETA {eta}"
        self._bar.n = int(1000 * frac)
        self._render()

    def _render(self) -> None:
        if self._bar is not None:
            parts = [self._where, *(f"{k}={v}" for k, v in self._fields.items())]
            self._bar.set_postfix_str(", ".join(p for p in parts if p))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


class Loop:
    """The budget's clock, the stop signal, rank agreement, the checkpoint timer and the bar of one stage run.

    ``elapsed`` is the time already trained (from the checkpoint when resuming). Use as a context manager.
    """

    def __init__(
        self,
        budget: Budget,
        ctx: DistContext,
        *,
        elapsed: float = 0.0,
        checkpoint_seconds: float,
        progress: bool,
        desc: str,
    ):
        self.budget, self.ctx = budget, ctx
        self._now = time.process_time if budget.clock == "process" else time.monotonic
        self._base = self.elapsed = float(elapsed)
        self._t0 = self._now()
        self.timer = Every(checkpoint_seconds)
        self.stop = StopRequest()
        self.bar = Progress(budget, desc, enabled=progress and ctx.is_main)

    def __enter__(self) -> Loop:
        self._t0 = self._now()
        self.stop.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.__exit__(*exc)
        self.bar.close()

    @property
    def stopped(self) -> bool:
        """A stop signal arrived (on any rank, after the last :meth:`tick`)."""
        return self.stop.requested

    def clock(self) -> float:
        """The time trained so far, this process's clock (see :meth:`tick` for the shared one)."""
        self.elapsed = self._base + self._now() - self._t0
        return self.elapsed

    def tick(self, steps: int, epochs: float = 0) -> float:
        """After a step: read the clock (the mean over ranks), agree on the stop flag, move the bar.
        Returns the elapsed time."""
        elapsed = self.clock()
        if self.ctx.enabled:
            self.elapsed = elapsed = (
                float(all_reduce_sum(torch.tensor([elapsed], device=self.ctx.device), self.ctx)[0])
                / self.ctx.world_size
            )
            self.stop.requested = any_rank([self.stop.requested], self.ctx)[0]
        self.bar.update(steps, epochs, elapsed)
        return elapsed

    def spent(self, steps: int = 0, epochs: float = 0) -> float:
        """How much of the budget is used at ``steps`` and ``epochs`` and the time trained (0 to 1)."""
        return self.budget.spent(steps, epochs, self.elapsed)

    def out_of_time(self) -> bool:
        """The time budget is spent (at the last :meth:`tick` or :meth:`clock`)."""
        seconds = self.budget.seconds
        return seconds is not None and self.elapsed >= seconds

    def done(self, steps: int = 0, epochs: float = 0) -> bool:
        """The budget is spent, or a stop was requested."""
        return self.stop.requested or self.budget.done(steps, epochs, self.elapsed)

    def checkpoint_due(self) -> bool:
        """The checkpoint timer fired (on rank 0: only it writes)."""
        return self.timer.due() and self.ctx.is_main
