"""``dfnet nerf train | eval | render``: the NeRF-H stage."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import Choices, arg
from dfnet.cli.main import Command

_CFG = "dfnet.training.nerf_config:NerfTrainConfig"


@dataclass(frozen=True)
class NerfTrainOptions:
    data: Path = arg(help="dataset folder (any supported format)", positional=True)
    """Dataset folder."""
    out: Path = arg(help="run folder to write")
    """Run folder."""
    preset: str = arg(
        "auto",
        help="named settings to start from (auto: from the dataset and the device)",
        choices=Choices("dfnet.training.nerf_config:PRESETS", "auto"),
    )
    """Preset."""
    field: str | None = arg(
        None, help="field: fast 'grid' or the official 'mlp' (preset's)", choices=Choices(f"{_CFG}.field")
    )
    """Field kind."""
    appearance: str | None = arg(None, help="appearance conditioning", choices=Choices(f"{_CFG}.appearance"))
    """Appearance conditioning."""
    mapping: str | None = arg(None, help="histogram mapping", choices=Choices(f"{_CFG}.mapping"))
    """Histogram mapping."""
    split_rule: str | None = arg(
        None,
        help="train/test split: the dataset's files, or a rule (llff: every 8th frame held out)",
        choices=Choices(f"{_CFG}.split_rule"),
    )
    """Split rule."""
    dfnet_setup: str | None = arg(
        None, help="folder with DFNet's pose_avg_stats.txt and world_setup.json (default: the automatic normalisation)"
    )
    """DFNet alignment files."""
    intrinsics: tuple[float, ...] | None = arg(
        None, help="fx fy cx cy of the full-size images, replacing the dataset's (kept for the stages built on the run)"
    )
    """Camera override."""
    minutes: float | None = arg(None, help="training time budget in minutes")
    """Time budget."""
    steps: int | None = arg(None, help="number of steps (wins over --minutes)")
    """Step budget."""
    seed: int | None = arg(None, help="random seed")
    """Seed."""
    size: tuple[int, ...] | None = arg(None, help="training resolution H W (default: the preset's)")
    """Training resolution."""
    resume: bool = arg(False, help="continue the run in --out from its checkpoint")
    """Resume."""
    force: bool = arg(False, help="overwrite the run already in --out (instead of refusing; see --resume)")
    """Overwrite."""
    device: str | None = arg(None, help="torch device (default: CUDA when present)")
    """Device."""


def run_train(o: NerfTrainOptions) -> int:
    from dataclasses import replace

    from dfnet.cli.args import check_numbers, chosen_preset
    from dfnet.config import preset
    from dfnet.training.nerf import train_nerf
    from dfnet.training.nerf_config import PRESETS

    check_numbers("--size", o.size, ("H", "W"))
    check_numbers("--intrinsics", o.intrinsics, ("fx", "fy", "cx", "cy"))
    name = chosen_preset(PRESETS, o.preset, o.data, o.device)
    logging.getLogger(__name__).info("dfnet nerf train: preset %s", name)
    cfg = preset(
        PRESETS,
        name,
        field=o.field,
        appearance=o.appearance,
        mapping=o.mapping,
        seed=o.seed,
        size_hw=o.size,
        split_rule=o.split_rule,
        dfnet_setup=o.dfnet_setup,
        intrinsics=o.intrinsics,
    )
    if o.steps is not None or o.minutes is not None:
        cfg = replace(cfg, steps=o.steps, minutes=o.minutes)
    print(train_nerf(o.data, o.out, cfg, resume=o.resume, force=o.force, device=o.device))
    return 0


@dataclass(frozen=True)
class NerfEvalOptions:
    run: Path = arg(help="NeRF-H run folder", positional=True)
    """Run folder."""
    split: str = arg("test", help="split to evaluate")
    """Split."""
    json: bool = arg(False, help="print the metrics as JSON")
    """JSON output."""
    device: str | None = arg(None, help="torch device")
    """Device."""


def run_eval(o: NerfEvalOptions) -> int:
    from dfnet.atomic import atomic_write_json
    from dfnet.device import pick_device
    from dfnet.evaluation.nerf import evaluate_nerf

    res = evaluate_nerf(o.run, o.split, device=pick_device(o.device))
    atomic_write_json(Path(o.run) / f"eval-{o.split}.json", res)
    res.pop("psnr_per_frame")
    if o.json:
        print(json.dumps(res))
    else:
        print(
            f"{o.split}: PSNR {res['psnr']:.2f} dB  SSIM {res['ssim']:.3f}  {res['fps_80x60']:.1f} fps at 80x60"
            f"  ({res['n']} frames)"
        )
    return 0


@dataclass(frozen=True)
class NerfRenderOptions:
    run: Path = arg(help="NeRF-H run folder", positional=True)
    """Run folder."""
    out: Path = arg(help="folder for the PNG strips")
    """Output folder."""
    split: str = arg("test", help="split to render")
    """Split."""
    limit: int | None = arg(None, help="render at most this many frames")
    """Frame limit."""
    device: str | None = arg(None, help="torch device")
    """Device."""


def run_render(o: NerfRenderOptions) -> int:
    from dfnet.device import pick_device
    from dfnet.evaluation.nerf import write_render_strips

    print(write_render_strips(o.run, o.split, o.out, device=pick_device(o.device), limit=o.limit))
    return 0


COMMANDS = [
    Command(
        path=("nerf", "train"),
        options=NerfTrainOptions,
        run=run_train,
        help="train NeRF-H (histogram-assisted NeRF) on a dataset",
    ),
    Command(
        path=("nerf", "eval"),
        options=NerfEvalOptions,
        run=run_eval,
        help="PSNR/SSIM of a NeRF-H run on a split, and render speed at 80x60",
    ),
    Command(
        path=("nerf", "render"),
        options=NerfRenderOptions,
        run=run_render,
        help="PNG strips: real | render | render with another frame's histogram",
    ),
]
