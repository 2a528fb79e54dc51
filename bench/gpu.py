"""Speed at the paper's settings, on whatever device is present (meant for a CUDA machine; runs on CPU too).

Prints and records: NeRF-H frames per second at 80x60 (the official MLP with 64 + 64 samples, and the
grid field), DFNet training steps per second at 240x320 (VGG16, 4 real + 4 rendered images, triplet
mining, RVS pass: the official step), and localisation milliseconds per image (one DFNet forward at
240x320, and with test-time refinement). Weights are random: speed does not depend on them.

    python -m bench.gpu [--seconds 20] [--refine 10] [--no-write]
"""

from __future__ import annotations

import argparse
import time

import torch

from bench._report import machine, write_section
from dfnet.data.normalization import Normalization
from dfnet.device import pick_device
from dfnet.localization.refine import refine_poses
from dfnet.models.dfnet import build_dfnet
from dfnet.models.dfnet.model import DFNetArch
from dfnet.models.nerfh import NerfRenderer, build_field
from dfnet.training.dfnet_config import PRESETS as APR_PRESETS
from dfnet.training.dfnet_step import TrainData, train_step


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def rate(fn, dev: torch.device, seconds: float, warmup: int = 2) -> float:
    """Calls per second of ``fn`` over about ``seconds`` (after ``warmup`` calls)."""
    for _ in range(warmup):
        fn()
    _sync(dev)
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        _sync(dev)
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def camera(b: int, hw: tuple[int, int], dev) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    pose = torch.eye(3, 4, device=dev).expand(b, 3, 4).clone()
    pose[:, 2, 3] = 0.5
    f = 585.0 * hw[1] / 640
    k = torch.tensor([[f, f, hw[1] / 2, hw[0] / 2]], device=dev).expand(b, 4)
    hist = torch.full((b, 10), 0.1, device=dev)
    return pose, k, hist


def nerf_fps(field_kind: str, dev, seconds: float) -> float:
    spec = {
        "field": field_kind,
        "appearance": "histogram",
        "mapping": "lookup",
        "aabb": [[-2.0, -2.0, -2.0], [2.0, 2.0, 2.0]],
    }
    renderer = NerfRenderer(
        build_field(spec).to(dev).eval().requires_grad_(False), Normalization.identity(near=0.0, far=2.0)
    )
    pose, k, hist = camera(1, (60, 80), dev)
    with torch.no_grad():
        return rate(lambda: renderer.render(pose, k, (60, 80), hist), dev, seconds)


def dfnet_steps(dev, seconds: float, autocast: bool) -> float:
    cfg = APR_PRESETS["7scenes"]
    model = build_dfnet(DFNetArch(), "random").to(dev)
    g = torch.Generator().manual_seed(0)
    n, (h, w) = 8, cfg.input_hw

    def rnd(*s):
        return torch.rand(*s, generator=g).to(dev)

    pose, k, hist = camera(n, (h, w), dev)
    data = TrainData(
        images=rnd(n, 3, h, w),
        poses=pose,
        intrinsics=k,
        hist=hist,
        pairs=rnd(n, 3, h, w),
        rvs_images=rnd(n, 3, h, w),
        rvs_poses=pose,
    )
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    idx = torch.arange(cfg.batch_size, device=dev)

    def step():
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast):
            train_step(model, opt, data, idx, cfg)

    return rate(step, dev, seconds)


def localize_ms(dev, seconds: float, refine: int) -> tuple[float, float]:
    model = build_dfnet(DFNetArch(), "random").to(dev).eval()
    img = torch.rand(1, 3, 240, 320, device=dev)
    with torch.no_grad():
        plain = 1000.0 / rate(lambda: model.predict_pose(img), dev, seconds)
    renderer = NerfRenderer(
        build_field({"field": "mlp", "appearance": "histogram", "mapping": "lookup"})
        .to(dev)
        .eval()
        .requires_grad_(False),
        Normalization.identity(near=0.0, far=2.0),
    )
    pose, k, hist = camera(1, (240, 320), dev)
    refined = 1000.0 / rate(lambda: refine_poses(model, renderer, img, pose, k, hist, refine), dev, seconds, warmup=1)
    return plain, refined


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0, help="timing window per measurement")
    p.add_argument("--refine", type=int, default=10, help="refinement steps for the localisation timing")
    p.add_argument("--write", action=argparse.BooleanOptionalAction, default=True, help="update docs/benchmarks.md")
    a = p.parse_args(argv)
    dev = pick_device()
    torch.backends.cudnn.benchmark = dev.type == "cuda"
    res = {
        "device": machine(),
        "nerf_mlp_fps_80x60": nerf_fps("mlp", dev, a.seconds),
        "nerf_grid_fps_80x60": nerf_fps("grid", dev, a.seconds),
        "dfnet_train_steps_per_s_240x320": dfnet_steps(dev, a.seconds, autocast=False),
    }
    if dev.type == "cuda":
        res["dfnet_train_steps_per_s_240x320_bf16"] = dfnet_steps(dev, a.seconds, autocast=True)
    res["localize_ms"], res[f"localize_refine{a.refine}_ms"] = localize_ms(dev, a.seconds, a.refine)
    for k, v in res.items():
        print(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}")
    if a.write:
        rows = "\n".join(f"| {k} | {v:.2f} |" for k, v in res.items() if isinstance(v, float))
        write_section(
            "gpu",
            f"## Paper-preset speed (`bash bench/gpu.sh`)\nDevice: {res['device']}.\n\n"
            f"| measurement | value |\n|---|---|\n{rows}\n",
            res,
        )
    return res


if __name__ == "__main__":
    main()
