"""Runs one training stage from a JSON spec; launched by the DDP and kill/resume tests (directly or by torchrun).

Usage: ``python _stage_runner.py SPEC.json``. The spec (or each of a list of specs, run in order) names
the stage (``nerf``, ``dfnet`` or ``finetune``), the scene, the run folder, ``resume`` and config overrides;
one thread and deterministic algorithms are forced.
"""

import dataclasses
import json
import os
import sys

import torch

os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(1)
torch.use_deterministic_algorithms(True)
ADAM = torch.optim.Adam


def nerf_config(overrides: dict):
    from dfnet.config import preset
    from dfnet.training.nerf_config import PRESETS

    cfg = preset(PRESETS, "synthetic", size_hw=(6, 8), rays_per_step=64, lr=1e-2, lr_final=1e-3, minutes=None)
    cfg = dataclasses.replace(
        cfg, grid=dataclasses.replace(cfg.grid, resolutions=(8, 16), proposal_resolution=8, n_proposal=12, n_samples=6)
    )
    return dataclasses.replace(cfg, **overrides)


def dfnet_config(overrides: dict):
    from dfnet.training.dfnet import DfnetConfig

    cfg = DfnetConfig().override(
        width_mult=0.125,
        adapt_channels=8,
        feature_channels=8,
        weights="random",
        input_hw=(32, 48),
        render_hw=(16, 24),
        triplet_distance="paper",
        lr=1e-3,
        rvs_every=1,
        epochs=2,
        batch_size=2,
        val_fraction=0.2,
        render_batch=16,
    )
    return dataclasses.replace(cfg, **overrides)


def main(spec_path: str) -> None:
    specs = json.loads(open(spec_path).read())
    for spec in specs if isinstance(specs, list) else [specs]:  # a list: stages one after another
        run(spec)
    from dfnet.training.distributed import cleanup, init_distributed

    cleanup(init_distributed("cpu"))


def run(spec: dict) -> None:
    torch.set_num_threads(spec.get("threads", 1))  # 2: another summation order, for a float-noise baseline
    # "sgd": plain SGD instead of Adam (linear in the gradients, so float noise stays noise)
    torch.optim.Adam = (lambda params, lr: torch.optim.SGD(params, lr=lr)) if spec.get("sgd") else ADAM
    if spec["stage"] == "nerf":
        from dfnet.training.nerf import train_nerf

        train_nerf(
            spec["scene"],
            spec["out"],
            nerf_config(spec.get("config", {})),
            resume=spec.get("resume", False),
            device="cpu",
            progress=False,
        )
    elif spec["stage"] == "dfnet":
        from dfnet.training.dfnet import train_dfnet

        train_dfnet(
            spec["scene"],
            spec["nerf"],
            spec["out"],
            dfnet_config(spec.get("config", {})),
            resume=spec.get("resume", False),
            device="cpu",
            progress=False,
        )
    elif spec["stage"] == "finetune":
        from dfnet.training.finetune import finetune
        from dfnet.training.finetune_config import FinetuneConfig

        finetune(
            spec["dfnet"],
            spec["nerf"],
            spec["scene"],
            spec["out"],
            FinetuneConfig(**spec.get("config", {})),
            resume=spec.get("resume", False),
            device="cpu",
        )
    else:
        raise SystemExit(f"unknown stage {spec['stage']!r}")


if __name__ == "__main__":
    main(sys.argv[1])
