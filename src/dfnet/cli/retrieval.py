"""``dfnet retrieval``: the image-retrieval baseline (nearest training image by a global descriptor)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import Choices, arg
from dfnet.cli.main import Command


@dataclass(frozen=True)
class RetrievalOptions:
    data: Path = arg(help="dataset folder (its training split is the database)", positional=True)
    out: Path = arg(help="run folder to write (works with dfnet eval, report and export-poses)")
    descriptor: str = arg(
        "imagenet",
        help="pooled ImageNet VGG16 features, or the backbone of --dfnet-run",
        choices=Choices("dfnet.evaluation.retrieval:Descriptor"),
    )
    weights: str = arg("imagenet", help="ImageNet weights: imagenet (torchvision's cache; see dfnet weights) or a file")
    dfnet_run: Path | None = arg(None, help="DFNet run whose backbone gives the descriptor (--descriptor run)")
    size: tuple[int, ...] | None = arg(None, help="image size H W for the ImageNet descriptor (default 120 160)")
    split_rule: str = arg(
        "files", help="train/test split of the dataset", choices=Choices("dfnet.data.splits:SplitRule")
    )
    split: str = arg("test", help="split to evaluate after building the database")
    device: str | None = arg(None, help="cpu, cuda, cuda:1 (default: CUDA when present)")


def run_retrieval(o: RetrievalOptions) -> int:
    from dfnet.cli.args import check_numbers
    from dfnet.cli.dfnet import format_result
    from dfnet.device import pick_device
    from dfnet.evaluation.retrieval import RetrievalConfig, build_retrieval
    from dfnet.evaluation.run_eval import evaluate_run

    check_numbers("--size", o.size, ("H", "W"))
    cfg = RetrievalConfig(
        descriptor=o.descriptor,
        weights=o.weights,
        dfnet_run=None if o.dfnet_run is None else str(Path(o.dfnet_run).resolve()),
        split_rule=o.split_rule,
        **({} if o.size is None else {"input_hw": tuple(o.size)}),
    )
    dev = pick_device(o.device)
    build_retrieval(o.data, o.out, cfg, device=dev)
    print(format_result(o.out, evaluate_run(o.out, o.split, device=dev)))
    return 0


COMMANDS = [
    Command(
        path=("retrieval",),
        options=RetrievalOptions,
        run=run_retrieval,
        help="retrieval baseline: the pose of the nearest training image by a global descriptor",
    ),
]
