"""``dfnet train`` (DFNet and the PoseNet-style baseline) and ``dfnet eval`` (pose errors of a run)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from dfnet.cli.args import Choices, arg, refine_matching_arg, refine_render_scale_arg
from dfnet.cli.main import Command

_CFG = "dfnet.training.dfnet_config:DfnetConfig"


@dataclass(frozen=True)
class TrainOptions:
    data: Path = arg(help="dataset folder (any supported layout)", positional=True)
    out: Path = arg(help="output run folder")
    nerf: Path | None = arg(None, help="NeRF-H run to render pairs and RVS views with (not needed by the baseline)")
    preset: str = arg(
        "auto",
        help="starting settings: auto = synthetic for a 'dfnet make-scene' folder, cambridge for "
        "Cambridge layouts, else 7scenes (then the flags below); synthetic-imagenet = synthetic "
        "with the exact VGG16 for ImageNet weights",
        choices=Choices("dfnet.training.dfnet_config:PRESETS", "auto"),
    )
    backbone: str | None = arg(None, help="backbone network", choices=Choices("dfnet.models.dfnet:BackboneName"))
    width_mult: float | None = arg(None, help="channel multiplier of the backbone (1: the exact network)")
    adapt_channels: int | None = arg(None, help="channels of the 1x1 adaptation layers (paper: 64)")
    feature_channels: int | None = arg(None, help="channels of the feature maps (paper: 128)")
    weights: str | None = arg(None, help="initial weights: imagenet, random or a local state-dict file")
    triplet: str | None = arg(
        None,
        help="feature loss: in-triplet mining (eq. 4-5), plain triplet (eq. 3), mse (collapse ablation), none",
        choices=Choices(f"{_CFG}.triplet"),
    )
    triplet_distance: str | None = arg(
        None, help="triplet distance (dfnet.training.losses)", choices=Choices(f"{_CFG}.triplet_distance")
    )
    triplet_weight: float | None = arg(None, help="weight of the feature loss in eq. 5 (the official code: 1)")
    rvs: bool | None = arg(None, help="random view synthesis")
    render_pairs: bool | None = arg(None, help="train on NeRF-H renders at the training poses too")
    minutes: float | None = arg(None, help="wall-clock budget in minutes, rendering included (across resumes)")
    epochs: int | None = arg(None, help="maximum epochs")
    pose_warmup: float | None = arg(
        None,
        help="minutes of the --minutes budget spent first on a pose-only run (the baseline's settings, in "
        "OUT-pose) that DFNet then starts from; with --preset cpu on real frames it converges further",
    )
    budget_clock: str | None = arg(
        None,
        help="clock of --minutes: wall time, or this process's CPU time (fair on a shared machine)",
        choices=Choices(f"{_CFG}.budget_clock"),
    )
    batch_size: int | None = arg(None, help="frames per batch")
    lr: float | None = arg(None, help="Adam learning rate")
    lr_schedule: str | None = arg(
        None,
        help="learning-rate schedule: plateau (the paper's, on the validation loss) or cosine (to a hundredth "
        "of --lr as the budget is spent)",
        choices=Choices(f"{_CFG}.lr_schedule"),
    )
    split_rule: str | None = arg(
        None,
        help="train/test split: the dataset's split files, even frames train / odd frames test, or llff "
        "(every 8th frame held out for test)",
        choices=Choices(f"{_CFG}.split_rule"),
    )
    seed: int | None = arg(None, help="random seed")
    resume: bool = arg(False, help="continue the run in --out exactly from its checkpoint.pt")
    force: bool = arg(False, help="overwrite the run already in --out (instead of refusing; see --resume)")
    device: str | None = arg(None, help="cpu, cuda, cuda:1 (default: CUDA when present)")
    progress: bool = arg(True, help="show a progress bar")


def run_train(o: TrainOptions) -> int:
    import dataclasses

    from dfnet.cli.args import chosen_preset
    from dfnet.config import preset
    from dfnet.training.dfnet import train_dfnet, train_dfnet_after_pose_run
    from dfnet.training.dfnet_config import PRESETS

    name = chosen_preset(PRESETS, o.preset, o.data, o.device)
    keys = (
        "backbone",
        "width_mult",
        "adapt_channels",
        "feature_channels",
        "weights",
        "triplet",
        "triplet_distance",
        "triplet_weight",
        "rvs",
        "render_pairs",
        "epochs",
        "batch_size",
        "lr",
        "lr_schedule",
        "split_rule",
        "seed",
        "budget_clock",
    )
    cfg = preset(PRESETS, name, **{k: getattr(o, k) for k in keys})
    if o.minutes is not None:
        cfg = dataclasses.replace(cfg, minutes=o.minutes)
    elif o.epochs is not None:  # an explicit epoch budget replaces the preset's time budget
        cfg = dataclasses.replace(cfg, minutes=None)
    run = {"resume": o.resume, "force": o.force, "device": o.device, "progress": o.progress}
    if o.pose_warmup:
        out = train_dfnet_after_pose_run(o.data, o.nerf, o.out, cfg, o.pose_warmup, **run)
    else:
        out = train_dfnet(o.data, o.nerf, o.out, cfg, **run)
    m = json.loads((out / "metrics.json").read_text())
    print(
        f"{out}: preset {name}, stopped ({m['stop_reason']}) after {m['epochs']} epochs / {m['steps']} steps in "
        f"{m['elapsed_s']:.1f} s ({m['render_s']:.1f} s rendering); best validation loss {m['best_val_loss']:.5f} "
        f"at epoch {m['best_epoch']}"
    )
    return 0


@dataclass(frozen=True)
class EvalOptions:
    run: Path = arg(help="a DFNet or DFNet_dm run folder", positional=True)
    split: str = arg("test", help="split of the run's dataset to evaluate")
    json: bool = arg(False, help="print the result as JSON")
    refine: int = arg(0, help="test-time refinement steps per image (direct feature matching against NeRF-H)")
    refine_matching: str | None = refine_matching_arg()
    refine_render_scale: float | None = refine_render_scale_arg()
    split_rule: str | None = arg(
        None,
        help="train/test split of the dataset (default: the run's own)",
        choices=Choices("dfnet.data.splits:SplitRule"),
    )
    device: str | None = arg(None, help="cpu, cuda, cuda:1 (default: CUDA when present)")


def format_result(run: Path, r: dict) -> str:
    acc = ", ".join(f"{k} {100 * v:.1f}%" for k, v in r["acc"].items())
    how = "".join(f", {k.removeprefix('refine_')} {r[k]}" for k in ("refine_matching", "refine_render_scale") if k in r)
    return (
        f"{run} [{r['split']}, n={r['n']}, refine {r['refine']}{how}]\n"
        f"  median {r['median_t_m']:.4f} m, {r['median_r_deg']:.3f} deg\n"
        f"  mean   {r['mean_t_m']:.4f} m, {r['mean_r_deg']:.3f} deg\n"
        f"  within {acc}\n"
        f"  {r['ms_per_image']:.2f} ms per image"
    )


def run_eval(o: EvalOptions) -> int:
    from dfnet.evaluation.run_eval import evaluate_run

    r = evaluate_run(
        o.run,
        o.split,
        o.refine,
        o.refine_matching,
        o.refine_render_scale,
        device=o.device,
        split_rule=o.split_rule,
    )
    print(json.dumps(r, indent=2) if o.json else format_result(o.run, r))
    return 0


COMMANDS = [
    Command(
        path=("train",),
        options=TrainOptions,
        run=run_train,
        help="train DFNet (or, with --triplet none --no-rvs --no-render-pairs, the PoseNet-style baseline)",
    ),
    Command(
        path=("eval",),
        options=EvalOptions,
        run=run_eval,
        help="pose errors of a DFNet run on a split (writes RUN/eval-<split>.json, RUN/predictions-<split>.txt)",
    ),
]
