"""Run-state helpers shared by every training stage: RNG capture/restore, stop signals, timers, run folders."""

from __future__ import annotations

import json
import random
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dfnet.atomic import atomic_write_json
from dfnet.errors import ConfigError


def rng_state() -> dict[str, Any]:
    """Every RNG a stage draws from (python, numpy, torch CPU and CUDA), as checkpoint-safe values."""
    np_state = np.random.get_state()
    state = {
        "python": json.dumps(random.getstate()),
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "gauss": float(np_state[4])},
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


def generator_state(g: torch.Generator) -> torch.Tensor:
    return g.get_state()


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


def write_run_config(run: Path, stage: str, config: dict[str, Any], **extra: Any) -> None:
    """Save the resolved config of a stage as ``RUN/config.json`` (stage name, options, anything extra)."""
    atomic_write_json(Path(run) / "config.json", {"stage": stage, "config": config, **extra})


def read_run_config(run: Path, stage: str | None = None) -> dict[str, Any]:
    """Read ``RUN/config.json``; with ``stage``, check the run is of that stage."""
    path = Path(run) / "config.json"
    if not path.is_file():
        raise ConfigError(f"{run}: not a run folder (no config.json)")
    try:
        cfg = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not valid JSON: {e}") from None
    if stage is not None and cfg.get("stage") != stage:
        raise ConfigError(f"{run}: expected a {stage!r} run, found a {cfg.get('stage')!r} run")
    return cfg
