"""``dfnet finetune`` (DFNet_dm by direct feature matching) and ``dfnet localize`` (single images)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import Choices, arg, refine_matching_arg, refine_render_scale_arg
from dfnet.cli.main import Command

_CFG = "dfnet.training.finetune_config:FinetuneConfig"


@dataclass(frozen=True)
class FinetuneOptions:
    dfnet_run: Path = arg(
        help="the DFNet run to fine-tune (its model is also the frozen feature extractor unless --extractor)",
        positional=True,
    )
    nerf: Path = arg(help="the NeRF-H run to render with")
    unlabeled: str = arg(
        help="unlabeled images: DATA or DATA:SPLIT (clean: default split 'unlabeled'; "
        "paper: the test split, every 5th / 2nd frame)"
    )
    out: Path = arg(help="output run folder")
    extractor: Path | None = arg(
        None, help="another DFNet run whose model is the frozen feature extractor (feature matching; same input size)"
    )
    preset: str = arg(
        "auto",
        help="starting settings (then the flags below); auto: cpu for a 'dfnet make-scene' "
        "folder or without a GPU, else paper",
        choices=Choices("dfnet.training.finetune_config:PRESETS", "auto"),
    )
    matching: str | None = arg(
        None, help="feature (L_dm) or photometric (baseline)", choices=Choices(f"{_CFG}.matching")
    )
    cosine: str | None = arg(None, help="cosine form of L_dm", choices=Choices(f"{_CFG}.cosine"))
    levels: tuple[int, ...] | None = arg(None, help="feature levels matched (0 finest, 1 middle, 2 coarse)")
    photometric_weight: float | None = arg(
        None, help="feature matching plus this multiple of the RGB error (official combine_loss_w; paper: 0)"
    )
    label_weight: float | None = arg(
        None,
        help="plus this multiple of the pose loss on the DFNet run's labelled training frames, one per "
        "unlabeled image (paper: 0)",
    )
    render_scale: float | None = arg(
        None, help="render size as a fraction of the input size per side (default: the DFNet run's own)"
    )
    protocol: str | None = arg(
        None, help="where unlabeled images come from (default clean)", choices=Choices(f"{_CFG}.protocol")
    )
    split_rule: str | None = arg(
        None,
        help="train/test split of the unlabeled dataset (default: the DFNet run's)",
        choices=Choices(f"{_CFG}.split_rule"),
    )
    lr: float | None = arg(None, help="Adam learning rate of the pose regressor")
    lr_schedule: str | None = arg(
        None,
        help="learning-rate schedule: constant (the paper's) or cosine (to 0 as the budget is spent)",
        choices=Choices(f"{_CFG}.lr_schedule"),
    )
    holdout_every: int | None = arg(
        None,
        help="hold out every k-th unlabeled frame for checkpoint selection (0: none; selection then scores "
        "trained frames)",
    )
    seed: int | None = arg(None, help="seed of the frame order (preset's: 0)")
    minutes: float | None = arg(None, help="training-time budget, minutes (counted across resumes)")
    epochs: int | None = arg(None, help="epoch budget (passes over the unlabeled frames)")
    budget_clock: str | None = arg(
        None,
        help="clock of --minutes: wall time, or this process's CPU time (fair on a shared machine)",
        choices=Choices(f"{_CFG}.budget_clock"),
    )
    resume: bool = arg(False, help="continue the run in --out from its checkpoint.pt")
    force: bool = arg(False, help="overwrite the run already in --out (instead of refusing; see --resume)")
    device: str | None = arg(None, help="cpu, cuda, cuda:1 (default: CUDA when present)")
    progress: bool = arg(True, help="show a progress bar")


def run_finetune(o: FinetuneOptions) -> int:
    from dfnet.cli.args import chosen_preset
    from dfnet.config import preset
    from dfnet.training.finetune import finetune
    from dfnet.training.finetune_config import PRESETS, with_budget
    from dfnet.training.unlabeled import parse_data_split

    name = chosen_preset(PRESETS, o.preset, parse_data_split(o.unlabeled)[0], o.device)
    keys = (
        "matching",
        "cosine",
        "levels",
        "photometric_weight",
        "label_weight",
        "render_scale",
        "protocol",
        "split_rule",
        "lr",
        "lr_schedule",
        "holdout_every",
        "seed",
        "budget_clock",
    )
    cfg = with_budget(preset(PRESETS, name, **{k: getattr(o, k) for k in keys}), o.minutes, o.epochs)
    out = finetune(
        o.dfnet_run,
        o.nerf,
        o.unlabeled,
        o.out,
        cfg,
        resume=o.resume,
        force=o.force,
        device=o.device,
        progress=o.progress,
        extractor=o.extractor,
    )
    metrics = json.loads((out / "metrics.json").read_text())
    print(
        f"{out}: {metrics['steps']} steps, protocol {metrics['protocol']}, matching loss of the "
        f"{'trained' if metrics['unlabeled']['holdout_trained'] else 'held-out'} frames selection scores "
        f"{metrics['initial_holdout_loss']:.4f} -> {metrics['best_holdout_loss']:.4f} (step {metrics['best_step']})"
    )
    return 0


@dataclass(frozen=True)
class LocalizeOptions:
    run: Path = arg(help="a DFNet or DFNet_dm run", positional=True)
    images: tuple[Path, ...] = arg(help="image files (PNG/JPEG), resized to the run's input size", positional=True)
    refine: int = arg(0, help="test-time refinement steps per image (direct matching against NeRF-H)")
    refine_matching: str | None = refine_matching_arg()
    refine_render_scale: float | None = refine_render_scale_arg()
    json: bool = arg(False, help="print one JSON document instead of text")
    nerf: Path | None = arg(None, help="NeRF-H run (default: the one recorded in the run)")
    intrinsics: tuple[float, ...] | None = arg(
        None, help="fx fy cx cy in pixels of the given images (default: the run's dataset)"
    )
    loss: bool = arg(True, help="report the matching loss at the pose (renders once per image)")
    device: str | None = arg(None, help="cpu, cuda, ... (default: CUDA when present)")


def format_localization(r) -> str:
    t, q = r.tum()
    m = " ".join(f"{v:.6f}" for v in r.world_from_cam.reshape(-1))
    loss = "n/a" if r.loss is None else f"{r.loss:.5f}"
    if r.refine_steps and r.initial_loss is not None:
        loss = f"{r.initial_loss:.5f} -> {loss} ({r.refine_steps} steps)"
    return (
        f"{r.name}  loss {loss}  {r.ms:.1f} ms\n"
        f"  12col {m}\n"
        f"  tum   {' '.join(f'{v:.6f}' for v in t)} {' '.join(f'{v:.6f}' for v in q)}"
    )


def run_localize(o: LocalizeOptions) -> int:
    from dfnet.cli.args import check_numbers
    from dfnet.localization.localize import localize_images

    check_numbers("--intrinsics", o.intrinsics, ("fx", "fy", "cx", "cy"))
    results = localize_images(
        o.run,
        list(o.images),
        refine=o.refine,
        intrinsics=o.intrinsics,
        nerf_run=o.nerf,
        device=o.device,
        with_loss=o.loss,
        refine_matching=o.refine_matching,
        refine_render_scale=o.refine_render_scale,
    )
    if o.json:
        print(
            json.dumps(
                {
                    "run": str(o.run),
                    "frame": "raw (dataset metric frame, OpenCV camera axes)",
                    "images": [r.to_dict() for r in results],
                },
                indent=2,
            )
        )
    else:
        for r in results:
            print(format_localization(r))
    return 0


COMMANDS = [
    Command(
        ("finetune",),
        FinetuneOptions,
        run_finetune,
        help="DFNet_dm: fine-tune a DFNet run's pose regressor on unlabeled images by direct feature matching",
    ),
    Command(
        ("localize",),
        LocalizeOptions,
        run_localize,
        help="localize image files with a DFNet / DFNet_dm run (pose in the dataset frame, matching loss, ms)",
    ),
]
