"""``dfnet data info`` and ``dfnet data poses``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import Choices, arg
from dfnet.cli.main import Command


@dataclass(frozen=True)
class InfoOptions:
    path: Path = arg(help="dataset folder (any supported format)", positional=True)
    json: bool = arg(False, help="print JSON instead of text")
    dfnet_setup: Path | None = arg(None, help="folder with DFNet's pose_avg_stats.txt and world_setup.json")
    skip_missing: bool = arg(False, help="drop frames whose image file is missing (with a warning)")
    format: str | None = arg(None, help="force a parser: 7scenes, cambridge, dsacstar, nerfstudio, colmap, llff")
    trainskip: int = arg(1, help="keep every k-th train frame")
    testskip: int = arg(1, help="keep every k-th frame of the other splits")


@dataclass(frozen=True)
class PosesOptions:
    path: Path = arg(help="dataset folder (any supported format)", positional=True)
    out: Path = arg(help="output text file: image path then 12 numbers per line")
    split: str = arg("all", help="split name (every format has 'all')")
    frame: str = arg("raw", help="pose frame to write", choices=Choices("dfnet.data.normalization:Frame"))
    dfnet_setup: Path | None = arg(None, help="folder with DFNet's pose_avg_stats.txt and world_setup.json")
    skip_missing: bool = arg(False, help="drop frames whose image file is missing (with a warning)")
    format: str | None = arg(None, help="force a parser")
    trainskip: int = arg(1, help="keep every k-th train frame")
    testskip: int = arg(1, help="keep every k-th frame of the other splits")


def _load(o):
    from dfnet.data.loading import load_scene

    return load_scene(
        o.path,
        format=o.format,
        dfnet_setup=o.dfnet_setup,
        skip_missing=o.skip_missing,
        trainskip=o.trainskip,
        testskip=o.testskip,
    )


def run_info(o: InfoOptions) -> int:
    from dfnet.data.inspect import format_info, scene_info

    info = scene_info(_load(o))
    print(json.dumps(info, indent=2) if o.json else format_info(info))
    return 0


def run_poses(o: PosesOptions) -> int:
    from dfnet.atomic import atomic_write_text
    from dfnet.data.inspect import format_poses
    from dfnet.data.loading import require_split

    scene = _load(o)
    require_split(scene, o.split)
    atomic_write_text(o.out, format_poses(scene, o.split, o.frame))
    print(f"wrote {len(scene.split(o.split))} poses ({o.frame} frame, split {o.split}) to {o.out}")
    return 0


COMMANDS = [
    Command(
        path=("data", "info"),
        options=InfoOptions,
        run=run_info,
        help="summarise a dataset: format, splits, image size, intrinsics, camera spread, problems",
    ),
    Command(
        path=("data", "poses"),
        options=PosesOptions,
        run=run_poses,
        help="write a split's camera-to-world poses (raw, apr or nerf frame), one line per image",
    ),
]
