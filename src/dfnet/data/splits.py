"""Split rules: which frames of a scene train and which test, when the dataset's own split files are not used."""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from dfnet.data.scene import Scene
from dfnet.errors import ConfigError

SplitRule = Literal["files", "even-odd"]


def apply_split_rule(scene: Scene, rule: SplitRule) -> Scene:
    """The scene with its 'train'/'test' splits set by ``rule``.

    ``files``: the dataset's own split files (unchanged). ``even-odd``: frames in name order, even
    positions train, odd positions test (for a capture with no split files, e.g. one 7-Scenes sequence).
    """
    if rule == "files":
        return scene
    if rule == "even-odd":
        order = np.argsort(np.asarray(scene.names, dtype=object), kind="stable")
        splits = {k: v for k, v in scene.splits.items() if k not in ("train", "test")}
        splits.update(train=np.sort(order[0::2]), test=np.sort(order[1::2]))
        return dataclasses.replace(scene, splits=splits)
    raise ConfigError(f"unknown split rule {rule!r}; expected 'files' or 'even-odd'")
