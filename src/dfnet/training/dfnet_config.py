"""``DfnetConfig``: everything the DFNet stage (and the PoseNet-style baseline) is trained with, and presets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace
from dataclasses import field as dc_field
from typing import Any, Literal

from dfnet.config import Config
from dfnet.data.splits import SplitRule
from dfnet.errors import ConfigError
from dfnet.models.dfnet import DFNetArch
from dfnet.training.losses import PoseLossKind, TripletDistance, TripletMode

ARCH_FIELDS = tuple(f.name for f in dataclasses.fields(DFNetArch))
"""The network's options (``backbone``, ``width_mult``, ``adapt_channels``, ``feature_channels``): one
:class:`DFNetArch` in :attr:`DfnetConfig.arch`, flat keys in ``config.json`` and on the command line."""


@dataclass(frozen=True)
class DfnetConfig(Config):
    """Options of ``dfnet train`` (paper section 3.1 and 3.3, supplementary; defaults: 7-Scenes).

    ``to_dict`` writes the network's options as the flat keys of :data:`ARCH_FIELDS` (the ``config.json``
    layout every DFNet run has had); ``from_dict`` reads them into ``arch`` (a nested ``arch`` dict works
    too) and is otherwise strict. ``override`` takes the flat names as well."""

    LABEL = "DFNet training"

    arch: DFNetArch = dc_field(default_factory=DFNetArch)
    """The network: backbone ('vgg16', the paper, or 'efficientnet_b0', paper table 7), its channel multiplier
    (1.0 = the exact torchvision network; smaller only for the CPU presets), and the 1x1 adaptation and
    feature-map channels (paper: 64 and 128)."""
    weights: str = "imagenet"
    """Initial weights: 'imagenet', 'random' or a path to a local state dict."""
    input_hw: tuple[int, int] = (240, 320)
    """Network input size (H, W); real images are resized to it (paper: shorter side 240)."""
    render_hw: tuple[int, int] = (60, 80)
    """Size NeRF-H renders at (intrinsics scaled to it), then bicubic-upsampled to ``input_hw`` (paper: 1/4)."""
    triplet: TripletMode = "mining"
    """Feature loss: 'mining' (eq. 4-5), 'plain' (eq. 3), 'mse' (collapse ablation, fig. 6a) or 'none'."""
    triplet_distance: TripletDistance = "official"
    """Triplet distance: 'official' (the code: norm over the width axis) or 'paper' (per-location, see losses)."""
    triplet_margin: float = 1.0
    """Triplet margin (paper: 1.0)."""
    levels: tuple[int, ...] = (0, 1, 2)
    """Feature levels the feature loss uses (paper: all three)."""
    pose_loss: PoseLossKind = "mse"
    """Pose loss on the raw 12-D pose: 'mse' (the official code) or 'l1'."""
    render_pairs: bool = True
    """Train on NeRF-H renders at the training poses next to the real images (needed by the feature loss)."""
    rvs: bool = True
    """Random view synthesis: extra rendered views at perturbed training poses (section 3.3)."""
    rvs_every: int = 20
    """Epochs between RVS refreshes (paper: N = 20; refreshed at epoch 0, N, 2N, ...)."""
    rvs_trans: float = 0.2
    """RVS translation range per axis, metres (7-Scenes 0.2, Cambridge 3)."""
    rvs_rot_deg: float = 10.0
    """RVS rotation range per world axis, degrees (7-Scenes 10, Cambridge 7.5)."""
    rvs_d_max: float = 0.2
    """RVS camera centres are clamped to the training cameras' box grown by this, metres (0.2 / 1)."""
    exposure_jitter: float = 0.0
    """Photometric augmentation of the real and RVS images: log2 gain uniform in +-this, log2 gamma in a quarter
    of it (0: none, as the paper and the official code; see :mod:`dfnet.training.augment`)."""
    triplet_weight: float = 1.0
    """Weight of the feature loss (the official code: 1)."""
    rvs_weight: float = 1.0
    """Weight of the RVS pose loss (the official code: 1)."""
    batch_size: int = 4
    """Frames per batch (each gives a real and a rendered image; paper: 4)."""
    lr: float = 1e-4
    """Adam learning rate (paper: 1e-4)."""
    plateau_factor: float = 0.95
    """ReduceLROnPlateau factor on the validation loss (paper: 0.95)."""
    plateau_patience: int = 50
    """ReduceLROnPlateau patience, epochs (paper: 50)."""
    lr_schedule: Literal["plateau", "cosine"] = "plateau"
    """'plateau': ReduceLROnPlateau on the validation loss (the paper); 'cosine': the rate falls along a half
    cosine from ``lr`` to ``lr * lr_final`` as the budget is spent (the epochs or the minutes, whichever is
    further along), for budgets far shorter than the paper's, in which the plateau rule barely lowers it."""
    lr_final: float = 0.01
    """The 'cosine' schedule's last rate, as a fraction of ``lr``."""
    early_stop_patience: int = 200
    """Stop after this many epochs without a better validation loss (paper: 200)."""
    epochs: int = 2000
    """Maximum epochs (official code: 2000)."""
    minutes: float | None = None
    """Time budget in minutes (rendering included); None: only ``epochs`` limits the run."""
    budget_clock: Literal["wall", "process"] = "wall"
    """Clock of ``minutes``: 'wall' (elapsed time) or 'process' (this process's CPU time: with one torch
    thread, a budget that other jobs on a shared machine do not eat into)."""
    val_fraction: float = 0.1
    """Share of the *training* frames held out (evenly spread) for model selection, LR schedule and early stop."""
    split_rule: SplitRule = "files"
    """How the scene's 'train'/'test' splits are made (:mod:`dfnet.data.splits`): its split files, or a rule."""
    render_batch: int = 8
    """Views rendered per renderer call."""
    checkpoint_every_s: float = 120.0
    """Seconds between periodic checkpoints (also written at the end and on SIGINT/SIGTERM)."""
    seed: int = 0
    """Seed of the model initialisation, batch order and RVS draws."""
    frozen_layers: int = 0
    """The first this many layers of the backbone trunk (``features[:k]``) are not trained (0: none, the paper).
    With ImageNet weights on a CPU this skips the backward pass through the full-resolution blocks."""

    def validate(self) -> None:
        if self.triplet != "none" and not self.render_pairs:
            raise ConfigError(f"--triplet {self.triplet} needs rendered pairs; use --render-pairs or --triplet none")
        if self.batch_size < 2 and self.triplet in ("mining", "plain"):
            raise ConfigError("the triplet loss needs --batch-size >= 2 (negatives come from another frame)")
        if self.rvs_every < 1 or self.epochs < 1:
            raise ConfigError("rvs_every and epochs must be >= 1")
        if self.minutes is not None and self.minutes <= 0:
            raise ConfigError(f"minutes must be positive, got {self.minutes}")
        if not 0 < self.lr_final <= 1:
            raise ConfigError(f"lr_final must be in (0, 1], got {self.lr_final}")

    def pose_only(self) -> DfnetConfig:
        """These settings without render pairs, feature loss and RVS: the PoseNet-style baseline."""
        return replace(self, triplet="none", rvs=False, render_pairs=False)

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        return {**d.pop("arch"), **d}

    @classmethod
    def _upgrade(cls, d: dict[str, Any]) -> dict[str, Any]:
        flat = {k: d.pop(k) for k in ARCH_FIELDS if k in d}
        if flat:
            d["arch"] = {**dataclasses.asdict(DFNetArch()), **(d.get("arch") or {}), **flat}
        return d

    def override(self, **changes: Any) -> DfnetConfig:
        flat = {k: changes.pop(k) for k in ARCH_FIELDS if changes.get(k) is not None}
        if flat:
            changes["arch"] = replace(changes.get("arch") or self.arch, **flat)
        return super().override(**changes)


PRESETS: dict[str, DfnetConfig] = {
    "7scenes": DfnetConfig(),
    "cambridge": DfnetConfig(input_hw=(240, 427), render_hw=(60, 106), rvs_trans=3.0, rvs_rot_deg=7.5, rvs_d_max=1.0),
    # CPU preset: the same VGG16 topology at a quarter of the channels (feature heads at 1/8: 8 -> 16),
    # 60x80 input, renders at 30x40 (the paper's 1/4 ratio would be 15x20: too coarse), random init (ImageNet
    # weights exist only for the full width: synthetic-imagenet below), schedules scaled to the few tens of
    # epochs CPU minutes allow, the paper's 7-Scenes RVS ranges (+-0.2 m / +-10 deg), learning rate 5e-4 (from
    # random init the paper's 1e-4 under-fits in CPU minutes) falling along a half cosine over the budget (in so
    # few epochs the paper's plateau rule barely lowers it), the feature loss at weight 0.03 (at the official 1
    # it slows the pose regression of this thin random-init backbone; chosen on held-out frames), RVS refreshed
    # every 5 epochs, and exposure jitter of +-1 stop (the test and unlabeled sequences are shot at exposures
    # outside the training range). The measurements behind these choices: docs/benchmarks.md, "Measurements
    # behind the defaults".
    "synthetic": DfnetConfig(
        arch=DFNetArch(width_mult=0.25, adapt_channels=8, feature_channels=16),
        weights="random",
        input_hw=(60, 80),
        render_hw=(30, 40),
        triplet_distance="paper",
        triplet_weight=0.03,
        lr=5e-4,
        exposure_jitter=1.0,
        rvs_every=5,
        plateau_patience=10,
        lr_schedule="cosine",
        early_stop_patience=40,
        epochs=400,
        minutes=2.0,
        checkpoint_every_s=30.0,
    ),
}
# The CPU preset with the exact VGG16 (and the paper's 64 / 128 feature-head channels), for ImageNet weights:
# torchvision's cache, or a local file via --weights (bench.imagenet_vgg16 makes one on a machine that
# reaches PyPI only). The paper's rate 1e-4 and feature-loss weight 1: the 5e-4 and 0.03 above are for the thin
# random-init network. Much slower per step than the synthetic preset (docs/benchmarks.md, "Measurements behind
# the defaults").
PRESETS["synthetic-imagenet"] = PRESETS["synthetic"].override(
    arch=DFNetArch(), weights="imagenet", lr=1e-4, triplet_weight=1.0
)
# Real data without a GPU: the synthetic preset's network and schedule with the budget in this process's CPU
# time (a shared machine then changes only the wall time). On real 7-Scenes frames it beat the exact VGG16 from
# ImageNet weights (early blocks frozen) at an equal CPU budget (docs/benchmarks.md, section redkitchen).
PRESETS["cpu"] = PRESETS["synthetic"].override(budget_clock="process", minutes=4.0)
