"""Runs one training stage from a JSON spec; launched by the DDP and kill/resume tests (directly or by torchrun).

Usage: ``python _stage_runner.py SPEC.json``. The spec names the stage (``nerf`` or ``dfnet``), the scene,
the run folder, ``resume`` and config overrides; one thread and deterministic algorithms are forced.
"""

import dataclasses
import json
import os
import sys

import torch

os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(1)
torch.use_deterministic_algorithms(True)


def nerf_config(overrides: dict):
    from dfnet.training.nerf import preset

    cfg = preset("synthetic", size_hw=(6, 8), rays_per_step=64, lr=1e-2, lr_final=1e-3, minutes=None)
    cfg = dataclasses.replace(cfg, grid=dataclasses.replace(cfg.grid, resolutions=(8, 16), proposal_resolution=8,
                                                            n_proposal=12, n_samples=6))
    return dataclasses.replace(cfg, **overrides)


def main(spec_path: str) -> None:
    spec = json.loads(open(spec_path).read())
    if spec["stage"] == "nerf":
        from dfnet.training.nerf import train_nerf

        train_nerf(spec["scene"], spec["out"], nerf_config(spec.get("config", {})), resume=spec.get("resume", False),
                   device="cpu", progress=False)
    elif spec["stage"] == "dfnet":
        from apr_spec import dfnet_config  # noqa: PLC0415 (the test folder is on sys.path)

        from dfnet.training.apr import train_dfnet

        train_dfnet(spec["scene"], spec["nerf"], spec["out"], dfnet_config(spec.get("config", {})),
                    resume=spec.get("resume", False), device="cpu", progress=False)
    else:
        raise SystemExit(f"unknown stage {spec['stage']!r}")
    from dfnet.training.distributed import cleanup, init_distributed

    cleanup(init_distributed("cpu"))


if __name__ == "__main__":
    main(sys.argv[1])
