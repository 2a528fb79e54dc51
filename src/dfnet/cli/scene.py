"""``dfnet make-scene OUT``: write the embedded synthetic room in the 7-Scenes layout."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import Choices, arg
from dfnet.cli.main import Command


@dataclass(frozen=True)
class MakeSceneOptions:
    out: Path = arg(help="output folder (must not exist, or be empty, unless --overwrite)", positional=True)
    """Output folder."""
    height: int = arg(120, help="image height in pixels")
    """Image height, pixels."""
    width: int = arg(160, help="image width in pixels")
    """Image width, pixels."""
    n_train: int = arg(1000, help="frames in the train sequence (seq-01; a 7-Scenes sequence has 1000)")
    """Frames in the train sequence."""
    n_test: int = arg(100, help="frames in the test sequence (seq-02)")
    """Frames in the test sequence."""
    n_unlabeled: int = arg(100, help="frames in the unlabeled sequence (seq-03)")
    """Frames in the unlabeled sequence."""
    seed: int = arg(0, help="random seed (textures, paths, exposure, transients)")
    """Random seed."""
    unlabeled_walk: str = arg(
        "route",
        help="the unlabeled sequence's walk: another revisit of the training route, or along the test "
        "walk's path a few cm off it (covering the test area at other poses)",
        choices=Choices("dfnet.data.synthetic.writer:UnlabeledWalk"),
    )
    """Walk of the unlabeled sequence."""
    unlabeled_transients: float = arg(
        0.15, help="fraction of the unlabeled frames with a transient occluder (train and test: 0.15)"
    )
    """Fraction of unlabeled frames with a transient occluder."""
    overwrite: bool = arg(False, help="replace an existing non-empty OUT")
    """Replace an existing folder."""
    device: str | None = arg(
        None,
        help="torch device for the ray caster (default: CUDA when present); bytes are reproducible per kind of device",
    )
    """Torch device of the ray caster."""
    threads: int = arg(1, help="torch CPU threads while rendering (1 is fastest on a busy shared machine)")
    """Intra-op CPU threads."""


def run_make_scene(opts: MakeSceneOptions) -> int:
    from tqdm import tqdm

    from dfnet.data.synthetic import make_scene

    total = opts.n_train + opts.n_test + opts.n_unlabeled
    with tqdm(total=total, unit="frame", desc="make-scene") as bar:
        out = make_scene(
            opts.out,
            height=opts.height,
            width=opts.width,
            n_train=opts.n_train,
            n_test=opts.n_test,
            n_unlabeled=opts.n_unlabeled,
            seed=opts.seed,
            unlabeled_walk=opts.unlabeled_walk,
            unlabeled_transients=opts.unlabeled_transients,
            overwrite=opts.overwrite,
            device=opts.device,
            threads=opts.threads,
            progress=bar.update,
        )
    print(out)
    return 0


COMMANDS = [
    Command(
        path=("make-scene",),
        options=MakeSceneOptions,
        run=run_make_scene,
        help="write the embedded synthetic room (train/test/unlabeled) in the 7-Scenes layout",
    ),
]
