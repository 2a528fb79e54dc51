"""The project's error types. Only these escape the library for bad input; each names the file."""

from __future__ import annotations

from pathlib import Path


class DfnetError(Exception):
    """Base class of every error the project raises on purpose."""


class DataError(DfnetError):
    """A dataset file is missing, malformed or inconsistent.

    The message always names the file (and the line or frame when there is one) and what was expected.
    """

    def __init__(self, path: str | Path, message: str, *, line: int | None = None):
        self.path = Path(path)
        self.line = line
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")


class CheckpointError(DfnetError):
    """A checkpoint or run folder cannot be read safely (corrupt, unsafe pickle, wrong kind)."""


class ConfigError(DfnetError):
    """Options that do not fit together, or a run folder whose saved config is unusable."""


class TrainingDiverged(DfnetError):
    """A loss became non-finite; the stage stopped and the last good checkpoint is kept."""
