"""Learning-rate schedules that training and refinement share, and the one way a stage sets its rate."""

from __future__ import annotations

import math
from collections.abc import Sequence


def half_cosine(spent: float, final: float = 0.0) -> float:
    """Factor of a rate that falls along half a cosine from 1 (``spent`` 0) to ``final`` (``spent`` 1)."""
    return final + (1 - final) * 0.5 * (1 + math.cos(math.pi * spent))


def set_lr(optimizer, lr: float | Sequence[float]) -> None:
    """Give every parameter group of ``optimizer`` the rate ``lr``, or each group its own rate of the
    sequence ``lr`` (one per group, in order)."""
    rates = [lr] * len(optimizer.param_groups) if isinstance(lr, int | float) else list(lr)
    for group, rate in zip(optimizer.param_groups, rates, strict=True):
        group["lr"] = rate
