"""Split rules: which frames of a scene train and which test, when the dataset's own split files are not used.

Every stage takes the same rule (``--split-rule``, saved in the run's config), so a capture with no split
files (COLMAP, LLFF, nerfstudio without split lists) can be trained on and evaluated on held-out views.
"""

from __future__ import annotations

import dataclasses
import typing
from fractions import Fraction
from typing import Literal

import numpy as np

from dfnet.data.scene import Scene
from dfnet.errors import ConfigError

SplitRule = Literal["files", "even-odd", "llff"]
"""``files``: the dataset's own split files. ``even-odd``: frames in name order, even positions train, odd
test (e.g. one 7-Scenes sequence). ``llff``: every 8th frame in name order is held out for test, starting
with the first (LLFF's and NeRF's convention, ``llffhold = 8``), the rest train."""

SPLIT_RULES: tuple[str, ...] = typing.get_args(SplitRule)

LLFF_HOLD = 8
"""Every this many frames one is held out under the ``llff`` rule."""


def _name_order(scene: Scene) -> np.ndarray:
    return np.argsort(np.asarray(scene.names, dtype=object), kind="stable")


def _with_splits(scene: Scene, train: np.ndarray, test: np.ndarray) -> Scene:
    splits = {k: v for k, v in scene.splits.items() if k not in ("train", "test")}
    splits.update(train=np.sort(train), test=np.sort(test))
    return dataclasses.replace(scene, splits=splits)


def hold_out_every(scene: Scene, n: int) -> Scene:
    """The scene with every ``n``-th frame in name order (positions 0, n, 2n, ...) as 'test', the rest 'train'."""
    if n < 2:
        raise ConfigError(f"hold-out period must be >= 2, got {n}")
    order = _name_order(scene)
    held = np.zeros(len(order), dtype=bool)
    held[::n] = True
    return _with_splits(scene, order[~held], order[held])


def evenly_spread(n: int, k: int) -> list[int]:
    """``min(k, n)`` positions of ``range(n)``, evenly spread with the first and the last included: the i-th is
    ``i (n - 1) / (k - 1)`` rounded half to even, computed exactly, so that no float error moves a pick."""
    k = min(k, n)
    if k <= 1:
        return [0] * max(k, 0)
    return [round(Fraction(i * (n - 1), k - 1)) for i in range(k)]


def apply_split_rule(scene: Scene, rule: SplitRule) -> Scene:
    """The scene with its 'train'/'test' splits set by ``rule`` (see :data:`SplitRule`); other splits are kept."""
    if rule == "files":
        return scene
    if rule == "even-odd":
        order = _name_order(scene)
        return _with_splits(scene, order[0::2], order[1::2])
    if rule == "llff":
        return hold_out_every(scene, LLFF_HOLD)
    raise ConfigError(f"unknown split rule {rule!r}; expected one of {', '.join(SPLIT_RULES)}")
