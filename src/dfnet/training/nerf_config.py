"""``NerfTrainConfig`` and the named presets of the NeRF-H stage."""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any, Literal

from dfnet.config import Config
from dfnet.data.splits import SplitRule
from dfnet.models.nerfh.grid import GridFieldConfig

FieldKind = Literal["grid", "mlp"]
AppearanceKind = Literal["histogram", "frame", "none"]
MappingKind = Literal["auto", "lookup", "linear", "exposure", "match"]


@dataclass(frozen=True)
class NerfTrainConfig(Config):
    """Options of :func:`dfnet.training.nerf.train_nerf` (saved resolved in ``RUN/config.json``).

    ``from_dict`` is strict: no option of this stage was ever removed, so every saved key is known."""

    LABEL = "NeRF training"

    field: FieldKind = "grid"
    """'grid': the fast factorised-plane field; 'mlp': the official NeRF-W / NeRF-H MLPs."""
    appearance: AppearanceKind = "histogram"
    """Conditioning: the image's luma histogram (paper), a per-frame code (NeRF-W), or nothing."""
    mapping: MappingKind = "auto"
    """Histogram mapping ('auto': 'match' (histogram-matched exposure) for the grid, the official 'lookup' for
    the MLP; on the synthetic scene 'match' came close to an oracle exposure fit: docs/benchmarks.md,
    "Measurements behind the defaults")."""
    size_hw: tuple[int, int] | None = (60, 80)
    """Training resolution (H, W); None uses the full size divided by ``downscale``."""
    downscale: int = 4
    """Resolution divisor when ``size_hw`` is None (the paper: df = 4)."""
    rays_per_step: int = 1024
    """Rays per optimiser step (the official 1536)."""
    ray_sampling: Literal["all", "image"] = "all"
    """'all': rays drawn across every training image; 'image': from one image per step (official)."""
    lr: float = 1e-2
    """Initial Adam learning rate."""
    lr_schedule: Literal["exp", "official"] = "exp"
    """'exp': decays to ``lr_final`` over the run (by step, or by time with ``minutes``);
    'official': ``lr * 0.1 ** (epoch / (lrate_decay * 1000))`` with one epoch = one pass over the images."""
    lr_final: float = 1e-3
    """Final learning rate of the 'exp' schedule."""
    lrate_decay: float = 0.754
    """Official decay constant (7-Scenes 0.754, Cambridge 5)."""
    steps: int | None = None
    """Stop after this many steps (wins over ``minutes`` when both are given)."""
    minutes: float | None = 5.0
    """Stop after this much training time (the clock survives ``--resume``)."""
    checkpoint_seconds: float = 60.0
    """Seconds between periodic checkpoints."""
    seed: int = 0
    """Seed of the ray and sample draws (and of the field initialisation)."""
    jitter_shards: int = 1
    """1: the sample jitter comes from the run's generator. N > 1: the step's rays are rendered as N equal
    shards, shard k jittered by a generator seeded from (seed, step, k), so a run under ``torchrun`` with
    N (or any divisor of N) processes follows the same trajectory as a 1-process run with this value
    (set automatically to the number of processes when left at 1)."""
    split: str = "train"
    """Split the field is trained on."""
    split_rule: SplitRule = "files"
    """How the scene's 'train'/'test' splits are made (:mod:`dfnet.data.splits`): its split files, or a rule."""
    dfnet_setup: str | None = None
    """Folder with DFNet's ``pose_avg_stats.txt`` + ``world_setup.json`` (None: the automatic normalisation)."""
    intrinsics: tuple[float, float, float, float] | None = None
    """(fx, fy, cx, cy) of the full-size images replacing the dataset's; saved in the run's normalisation, so the
    stages built on this run use the same camera (7-Scenes colour images: 525 525 320 240, docs/training.md)."""
    grid: GridFieldConfig = dc_field(default_factory=GridFieldConfig)
    """Sizes and regulariser weights of the grid field."""
    transient_at_test: bool = True
    """Rendered images include the transient layer (official) instead of the static part only."""

    def resolved_mapping(self) -> str:
        if self.mapping != "auto":
            return self.mapping
        return "match" if self.field == "grid" else "lookup"

    def override(self, **changes: Any) -> NerfTrainConfig:
        """Some fields replaced (``None`` keeps one). Switching a grid config to ``field="mlp"`` also switches to
        :data:`MLP_OPTIMISER` unless those are changed too (grid rates make the MLP diverge)."""
        if changes.get("field") == "mlp" and self.field == "grid":
            changes = {**MLP_OPTIMISER, **{k: v for k, v in changes.items() if v is not None}}
        return super().override(**changes)


_OFFICIAL = dict(
    field="mlp",
    size_hw=None,
    downscale=4,
    rays_per_step=1536,
    ray_sampling="image",
    lr=5e-4,
    lr_schedule="official",
    minutes=None,
    mapping="lookup",
)

PRESETS: dict[str, NerfTrainConfig] = {
    "synthetic": NerfTrainConfig(lr=2e-2, lr_final=2e-3, grid=GridFieldConfig(view_dirs=False)),
    "7scenes": NerfTrainConfig(**_OFFICIAL, lrate_decay=0.754, steps=600 * 1000),
    "cambridge": NerfTrainConfig(**_OFFICIAL, lrate_decay=5.0, steps=600 * 1000),
    # Real frames on a CPU: the synthetic preset's grid field at 60x80 with a step budget instead of a
    # wall-clock one (a shared CPU then changes nothing but the time it takes), plus the sparsity prior
    # (on 7-Scenes redkitchen +0.15 dB on the held-out sequence3, +0.2 dB on test). What it reached:
    # docs/benchmarks.md, section redkitchen-camera; why not 120x160: its "Measurements behind the defaults".
    "cpu": NerfTrainConfig(
        lr=2e-2,
        lr_final=2e-3,
        grid=GridFieldConfig(view_dirs=False, sparsity_weight=1e-3),
        size_hw=(60, 80),
        steps=3000,
        minutes=None,
    ),
}
"""Named presets: 'synthetic' (CPU, the embedded scene at 60x80, grid field); 'cpu' (real data without a GPU:
the same field for a fixed number of steps); '7scenes' and 'cambridge' (the paper: df = 4, the official MLP,
1536 rays from one image per step, lr 5e-4 with the official decay; ``steps`` is an upper bound: 600 epochs
of a 1000-frame sequence, set ``steps``/``minutes`` for less)."""


MLP_OPTIMISER = dict(lr=5e-4, lr_final=5e-5, lr_schedule="exp")
"""Learning rates used when a grid preset is switched to the MLP field (grid rates make the MLP diverge)."""
