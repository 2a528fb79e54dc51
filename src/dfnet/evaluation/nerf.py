"""NeRF-H evaluation: PSNR / SSIM of renders against a split's images, render speed, render strips."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from dfnet.data.frames import Frames, load_frames
from dfnet.data.images import scale_intrinsics
from dfnet.data.loading import load_scene
from dfnet.data.splits import apply_split_rule
from dfnet.errors import ConfigError
from dfnet.models.nerfh import NerfRenderer, load_nerf
from dfnet.runs import load_run


def psnr(a: Tensor, b: Tensor) -> Tensor:
    """Peak signal-to-noise ratio (dB) per image of values in [0, 1]. Shape: (B, 3, H, W) x2 -> (B,)."""
    mse = (a - b).square().flatten(1).mean(-1)
    return -10 * torch.log10(mse.clamp(min=1e-10))


def ssim(a: Tensor, b: Tensor, window: int = 11, sigma: float = 1.5) -> Tensor:
    """Structural similarity per image (Gaussian window 11, sigma 1.5, as Wang et al. 2004), channel mean.

    Shape: (B, C, H, W) x2 in [0, 1] -> (B,). Windows are 'valid' (no padding); images smaller than the
    window use a window of their size.
    """
    window = min(window, a.shape[-1], a.shape[-2])
    x = torch.arange(window, dtype=a.dtype, device=a.device) - (window - 1) / 2
    g1 = torch.exp(-(x**2) / (2 * sigma**2))
    g1 = g1 / g1.sum()
    k = (g1[:, None] * g1[None, :]).expand(a.shape[1], 1, window, window).contiguous()
    conv = lambda t: F.conv2d(t, k, groups=a.shape[1])  # noqa: E731
    mu_a, mu_b = conv(a), conv(b)
    var_a = conv(a * a) - mu_a**2
    var_b = conv(b * b) - mu_b**2
    cov = conv(a * b) - mu_a * mu_b
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2))
    return s.flatten(1).mean(-1)


def _run_frames(run: Path, split: str, renderer: NerfRenderer, data: str | Path | None = None) -> Frames:
    info = load_run(run, "nerf")
    if data is None and info.data is None:
        raise ConfigError(f"{info.file}: no 'data' entry (the dataset the run was trained on); pass the dataset")
    scene = apply_split_rule(load_scene(data or info.data, normalization=renderer.normalization), info.split_rule)
    return load_frames(scene, split, info.input_hw)


@torch.no_grad()
def render_frames(renderer: NerfRenderer, frames: Frames, hist: Tensor | None = None, batch: int = 4) -> Tensor:
    """Render every frame at its pose with its own histogram (or ``hist`` (n, K)). -> (n, 3, H, W) on CPU."""
    dev = renderer.device
    hist = frames.histograms if hist is None else hist
    outs = []
    for s in range(0, len(frames), batch):
        sl = slice(s, s + batch)
        outs.append(
            renderer.render(
                frames.world_from_cam_apr[sl].to(dev), frames.intrinsics[sl].to(dev), frames.hw, hist[sl].to(dev)
            )
            .clamp(0, 1)
            .cpu()
        )
    return torch.cat(outs)


@torch.no_grad()
def render_fps(renderer: NerfRenderer, frames: Frames, hw: tuple[int, int] = (60, 80), n: int = 5) -> float:
    """Frames per second rendering single ``hw`` images (after one warm-up render)."""
    dev = renderer.device
    k = scale_intrinsics(frames.intrinsics[:1], frames.hw, hw).to(dev)
    pose, hist = frames.world_from_cam_apr[:1].to(dev), frames.histograms[:1].to(dev)
    renderer.render(pose, k, hw, hist)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(n):
        renderer.render(pose, k, hw, hist)
    if dev.type == "cuda":
        torch.cuda.synchronize()
    return n / (time.perf_counter() - t0)


def evaluate_nerf(
    run: str | Path,
    split: str = "test",
    *,
    device: str | torch.device = "cpu",
    data: str | Path | None = None,
    frames: Frames | None = None,
    fps_renders: int = 5,
) -> dict:
    """PSNR and SSIM (means over the split's frames, each rendered with its own histogram at the
    training resolution) and single-image render speed at 80x60. Keys: psnr, ssim, fps_80x60, n,
    psnr_per_frame."""
    run = Path(run)
    renderer = load_nerf(run, device)
    frames = frames if frames is not None else _run_frames(run, split, renderer, data)
    pred = render_frames(renderer, frames)
    p = psnr(pred, frames.images)
    s = ssim(pred, frames.images)
    return {
        "psnr": float(p.mean()),
        "ssim": float(s.mean()),
        "fps_80x60": render_fps(renderer, frames, n=fps_renders),
        "n": len(frames),
        "psnr_per_frame": [round(float(v), 3) for v in p],
    }


def write_render_strips(
    run: str | Path, split: str, out: str | Path, *, device: str | torch.device = "cpu", limit: int | None = None
) -> Path:
    """PNG strips ``real | render | render with another frame's histogram`` (the frame half the split
    away) for each frame of ``split``; returns ``out``."""
    from PIL import Image

    run, out = Path(run), Path(out)
    renderer = load_nerf(run, device)
    frames = _run_frames(run, split, renderer)
    n = len(frames) if limit is None else min(limit, len(frames))
    other = frames.histograms.roll(max(1, len(frames) // 2), dims=0)
    sub = Frames(
        frames.names[:n],
        frames.indices[:n],
        frames.images[:n],
        frames.world_from_cam_apr[:n],
        frames.intrinsics[:n],
        frames.histograms[:n],
        frames.hw,
        frames.split,
    )
    own = render_frames(renderer, sub)
    swapped = render_frames(renderer, sub, other[:n])
    out.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        strip = torch.cat([sub.images[i], own[i], swapped[i]], dim=-1)
        arr = (strip.permute(1, 2, 0).numpy() * 255 + 0.5).clip(0, 255).astype(np.uint8)
        name = Path(sub.names[i]).name.split(".")[0]
        Image.fromarray(arr).save(out / f"{i:04d}-{name}.png")
    return out


def mean_psnr_db(values: list[float]) -> float:
    """Mean of per-frame PSNRs (dB), NaN for an empty list."""
    return float(np.mean(values)) if values else math.nan
