"""Which unlabeled frames DFNet_dm fine-tunes on, and which it holds out for checkpoint selection.

``DATA[:SPLIT]`` names a dataset folder and optionally a split. ``paper`` protocol: the split defaults
to ``test`` and is subsampled every ``skip``-th frame of each sequence (5 for 7-Scenes-style scenes, 2
for Cambridge, as the paper). ``clean``: the split defaults to ``unlabeled`` and may not be ``test``.
Poses of these frames are loaded (the data layer always does) but never used for training or selection.
``labelled_frames`` are the DFNet run's own training frames, with their labels (``--label-weight``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dfnet.data.frames import Frames, load_frames
from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene
from dfnet.data.splits import apply_split_rule, evenly_spread
from dfnet.errors import ConfigError, DataError

EVAL_SPLIT = "test"
"""The split evaluated by ``dfnet eval``; the clean protocol refuses it."""


@dataclass(frozen=True)
class UnlabeledSet:
    """Unlabeled frames for fine-tuning and the ones checkpoint selection scores."""

    train: Frames
    holdout: Frames
    """The frames selection scores: held out from ``train``, or (``holdout_every`` 0) some of ``train`` itself."""
    data: str
    """Dataset folder."""
    split: str
    """Split the frames come from."""
    protocol: str
    skip: int
    """Subsampling applied to the split (1 under 'clean')."""
    holdout_trained: bool = False
    """True when ``holdout`` is part of ``train`` (nothing held out)."""

    def describe(self) -> dict:
        return {
            "data": self.data,
            "split": self.split,
            "protocol": self.protocol,
            "skip": self.skip,
            "n_train": len(self.train),
            "n_holdout": len(self.holdout),
            "holdout_names": list(self.holdout.names),
            "holdout_trained": self.holdout_trained,
        }


def parse_data_split(text: str | Path) -> tuple[Path, str | None]:
    """``DATA`` or ``DATA:SPLIT`` -> (path, split or None). A path that exists as given wins."""
    text = str(text)
    if Path(text).exists() or ":" not in text:
        return Path(text), None
    path, split = text.rsplit(":", 1)
    if not split:
        raise ConfigError(f"{text!r}: empty split name after ':'")
    return Path(path), split


def subsample_per_sequence(scene: Scene, indices: np.ndarray, skip: int) -> np.ndarray:
    """Every ``skip``-th frame counted from the first of each sequence (sequence order kept)."""
    if skip <= 1:
        return indices
    if not scene.sequence:
        return indices[::skip]
    seqs = np.asarray([scene.sequence[i] for i in indices])
    keep = np.zeros(len(indices), dtype=bool)
    for s in dict.fromkeys(seqs.tolist()):
        pos = np.flatnonzero(seqs == s)
        keep[pos[::skip]] = True
    return indices[keep]


def holdout_positions(n: int, every: int, cap: int) -> np.ndarray:
    """Positions held out for selection: every ``every``-th of ``n``, at most ``cap`` (evenly spaced); ``every``
    0: all ``n`` (then nothing is held out and these are the trained frames that selection scores)."""
    pos = np.arange(0, n, every or 1)
    if len(pos) > cap:
        pos = pos[evenly_spread(len(pos), cap)]
    return pos


def default_skip(outdoor: bool) -> int:
    """The paper protocol's subsampling of the test split: every 2nd frame outdoors, every 5th indoors."""
    return 2 if outdoor else 5


def split_frames(scene: Scene, indices: np.ndarray, name: str, hw: tuple[int, int]) -> Frames:
    """Decode the frames ``indices`` of ``scene`` at ``hw`` (a temporary split called ``name``)."""
    return load_frames(replace(scene, splits={**scene.splits, name: indices}), name, hw)


def resolve_unlabeled(
    unlabeled: str | Path,
    normalization: Normalization,
    hw: tuple[int, int],
    protocol: str,
    split_rule: str | None,
    paper_skip: int | None,
    holdout_every: int,
    max_holdout: int,
) -> UnlabeledSet:
    """Load the unlabeled frames of ``DATA[:SPLIT]`` under ``protocol`` at size ``hw``, split train/holdout.

    The scene is read with ``normalization`` (the DFNet run's), so its APR frame is the run's, and split by
    ``split_rule`` (:func:`dfnet.data.splits.apply_split_rule`; None: its split files).
    """
    from dfnet.data.loading import load_scene

    path, split = parse_data_split(unlabeled)
    scene = apply_split_rule(load_scene(path, normalization=normalization), split_rule or "files")
    if protocol == "paper":
        split = split or EVAL_SPLIT
        skip = paper_skip or default_skip(scene.outdoor)
    elif protocol == "clean":
        split = split or "unlabeled"
        skip = 1
        if split == EVAL_SPLIT:
            raise ConfigError(
                f"{unlabeled}: the clean protocol never trains on the evaluated split "
                f"{EVAL_SPLIT!r}; use --protocol paper for the paper's transductive setting"
            )
    else:
        raise ConfigError(f"unknown protocol {protocol!r}; expected 'clean' or 'paper'")
    if split not in scene.splits:
        raise DataError(path, f"no split {split!r} for the unlabeled frames; this scene has {sorted(scene.splits)}")
    indices = subsample_per_sequence(scene, np.asarray(scene.split(split)), skip)
    if len(indices) < (2 if holdout_every else 1):
        need = "at least 2 (one to train on, one held out)" if holdout_every else "at least 1 to train on"
        raise DataError(path, f"split {split!r} has {len(indices)} frame(s) after subsampling by {skip}; need {need}")
    hold = holdout_positions(len(indices), holdout_every, max_holdout)
    train_idx = np.delete(indices, hold) if holdout_every else indices
    return UnlabeledSet(
        train=split_frames(scene, train_idx, "dm-train", hw),
        holdout=split_frames(scene, indices[hold], "dm-holdout", hw),
        data=str(path),
        split=split,
        protocol=protocol,
        skip=skip,
        holdout_trained=not holdout_every,
    )


def labelled_frames(dfnet_run: Path, data: Path, normalization: Normalization, hw: tuple[int, int]) -> Frames:
    """The frames DFNet run ``dfnet_run`` trained on (the 'train' list of its ``split.json``, under its split
    rule), with their labels, decoded at ``hw``. Its validation frames are left out."""
    from dfnet.data.loading import load_scene

    file = Path(dfnet_run) / "split.json"
    try:
        saved = json.loads(file.read_text())
        rule, names = saved["rule"], set(saved["train"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{file}: expected the DFNet run's split, a JSON object with 'rule' and 'train' ({e})") from e
    scene = apply_split_rule(load_scene(data, normalization=normalization), rule or "files")
    indices = np.asarray([i for i in scene.split("train") if scene.names[i] in names], dtype=np.int64)
    if len(indices) != len(names) or not len(indices):
        found = f"the train split holds {len(indices)} of them"
        raise DataError(data, f"{file} lists {len(names)} training frames; {found}")
    return split_frames(scene, indices, "dm-labelled", hw)
