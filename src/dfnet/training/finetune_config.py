"""Options of the DFNet_dm fine-tuning stage (:mod:`dfnet.training.finetune`) and its presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from dfnet.config import Config
from dfnet.data.splits import SplitRule
from dfnet.localization.matching import CosineForm, MatchingConfig, MatchingKind

Protocol = Literal["clean", "paper"]


@dataclass(frozen=True)
class FinetuneConfig(Config):
    """Options of the fine-tuning stage (``dfnet finetune``; the model it makes is DFNet_dm).

    ``from_dict`` drops ``target_refine_steps`` (the refiner-as-teacher option, since removed, that older
    run folders saved); any other unknown key is an error."""

    LABEL = "fine-tuning"
    RETIRED = frozenset({"target_refine_steps"})

    matching: MatchingKind = "feature"
    """'feature' (L_dm, DFNet_dm) or 'photometric' (RGB error, the Direct-PN+U baseline)."""
    cosine: CosineForm = "per_channel"
    """Cosine form of L_dm: 'per_channel' (official code) or 'per_pixel' (the paper's formula)."""
    levels: tuple[int, ...] = (0,)
    """Feature levels matched (0 finest; paper table 6(a): the finest alone is best)."""
    photometric_weight: float = 0.0
    """Feature matching only: L_dm plus this multiple of the RGB error (the official code's ``combine_loss_w``
    middle weight; the paper's DFNet_dm: 0)."""
    label_weight: float = 0.0
    """Plus this multiple of the pose loss (DFNet's MSE on the 12-D pose) on labelled frames that the DFNet run
    trained on (its ``split.json``), one drawn per unlabeled image (the paper's DFNet_dm: 0, unlabeled only)."""
    render_scale: float | None = None
    """Render size as a fraction of the input size per side, upsampled bicubically (paper: 1/4);
    None: the DFNet run's own ``render_hw`` / ``input_hw``."""
    protocol: Protocol = "clean"
    """Where the unlabeled images come from (see the module docstring)."""
    split_rule: SplitRule | None = None
    """Split rule of the unlabeled dataset (:mod:`dfnet.data.splits`; None: the DFNet run's own), which decides
    its 'test' split (trained on under 'paper', refused under 'clean')."""
    paper_skip: int | None = None
    """Subsampling of the test split under 'paper' (None: 5, or 2 for Cambridge)."""
    lr: float = 1e-5
    """Adam learning rate of F (paper: 1e-5)."""
    lr_schedule: Literal["constant", "cosine"] = "constant"
    """'constant' (the paper's: no scheduler) or 'cosine': from ``lr`` along half a cosine to 0 as the budget
    (epochs or minutes, whichever is further along) is spent."""
    batch_size: int = 1
    """Unlabeled images per step (paper: 1)."""
    epochs: int | None = None
    """Stop after this many passes over the unlabeled training frames (None: no epoch limit)."""
    minutes: float | None = None
    """Stop after this much training time, counted across resumes (None: no time limit)."""
    budget_clock: Literal["wall", "process"] = "wall"
    """Clock of ``minutes``: 'wall' (elapsed time) or 'process' (this process's CPU time: with one torch
    thread, a budget that other jobs on a shared machine do not eat into)."""
    holdout_every: int = 4
    """Every k-th unlabeled frame is held out for checkpoint selection (never trained on); 0: none is, and
    selection scores the frames it trains on (under 'paper', where those are the frames beside every evaluated
    one, and too few to spare)."""
    max_holdout: int = 12
    """At most this many frames (evenly spaced) are scored at each selection."""
    select_every: int = 0
    """Score the held-out frames every this many steps (0: at the end of every epoch)."""
    patience: int | None = None
    """Stop after this many selections without improvement (None: never; the paper used 200 epochs)."""
    checkpoint_seconds: float = 60.0
    """Write checkpoint.pt (for --resume) at most this often, and at the end."""
    seed: int = 0
    """Seed of the frame order."""


# Every preset keeps the paper's learning rate, 1e-5: on the synthetic scene higher rates lowered the held-out
# matching loss but raised the pose errors or diverged (docs/benchmarks.md, "Measurements behind the defaults").
# 'cpu' matches levels 0 and 1: at its 60x80 input and quarter-width trunk, adding the middle level brought
# DFNet_dm closer on redkitchen's sequence3 (the same "Measurements behind the defaults").
PRESETS: dict[str, FinetuneConfig] = {
    "paper": FinetuneConfig(epochs=2001, patience=200, holdout_every=10, max_holdout=64),
    "demo": FinetuneConfig(minutes=1.5, select_every=20),
    "cpu": FinetuneConfig(minutes=1.0, budget_clock="process", select_every=20, levels=(0, 1)),
    "quick": FinetuneConfig(minutes=0.25, max_holdout=4),
}
"""Named settings: 'paper' (the official schedule), 'demo' (the synthetic-scene demo, wall-clock budget),
'cpu' (real data without a GPU: a CPU-time budget, so a shared machine changes only the wall time), 'quick'
(tests)."""


RESUME_FIXED = (
    "matching",
    "cosine",
    "levels",
    "photometric_weight",
    "label_weight",
    "render_scale",
    "protocol",
    "paper_skip",
    "lr",
    "lr_schedule",
    "batch_size",
    "holdout_every",
    "max_holdout",
    "seed",
)
"""Options a resumed fine-tuning must keep (the budget, its clock and the checkpoint timer may change)."""


def resume_changes(saved: FinetuneConfig, config: FinetuneConfig) -> list[str]:
    """The :data:`RESUME_FIXED` options that differ between a run's saved config and ``config``."""
    return [k for k in RESUME_FIXED if getattr(saved, k) != getattr(config, k)]


def matching_config(config: FinetuneConfig) -> MatchingConfig:
    """The matching part of a fine-tuning config (shared with test-time refinement)."""
    return MatchingConfig(
        matching=config.matching,
        cosine=config.cosine,
        levels=tuple(config.levels),
        photometric_weight=config.photometric_weight,
        render_scale=config.render_scale,
    )


def with_budget(config: FinetuneConfig, minutes: float | None, epochs: int | None) -> FinetuneConfig:
    """``config`` with the budget replaced when either is given."""
    if minutes is None and epochs is None:
        return config
    return dataclasses.replace(config, minutes=minutes, epochs=epochs)
