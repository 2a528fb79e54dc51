"""The NeRF-H stage: ``train_nerf(data, out, config) -> RUN``.

Random rays across the training images (or one image per step, official), Adam, a progress bar with
PSNR and ETA, atomic checkpoints every ``checkpoint_seconds`` and on SIGINT/SIGTERM, ``resume``
continuing exactly (model, optimiser, step, elapsed time, every RNG). A non-finite loss stops with
:class:`dfnet.errors.TrainingDiverged` and leaves the last good checkpoint in place.

Run folder: ``config.json``, ``normalization.json``, ``checkpoint.pt`` (training state), ``model.pt``
(``field_spec`` + weights, what :func:`dfnet.models.nerfh.load_nerf` reads).

Under ``torchrun`` (see :mod:`dfnet.training.distributed`) every rank draws the same global ray batch,
renders its ``jitter_shards / world_size`` shards (each jittered by its own (seed, step, shard) generator),
and gradients are averaged over ranks; only rank 0 writes the run folder and shows the bar. A 1-process
run with ``jitter_shards=N`` follows the same trajectory as an N-process run up to float noise.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from pathlib import Path

import torch
from torch import Tensor

from dfnet.checkpoint import load_checkpoint, save_checkpoint
from dfnet.data.frames import Frames, load_frames
from dfnet.data.loading import load_scene
from dfnet.errors import ConfigError, TrainingDiverged
from dfnet.geometry import camera_rays, pixel_grid
from dfnet.models.nerfh.renderer import build_field
from dfnet.training.distributed import DistContext, all_reduce_sum, average_gradients, barrier, init_distributed
from dfnet.training.nerf_bounds import scene_box
from dfnet.training.nerf_config import PRESETS, NerfTrainConfig, preset
from dfnet.training.runstate import Every, StopRequest, read_run_config, rng_state, set_rng_state, write_run_config

__all__ = ["PRESETS", "NerfTrainConfig", "config_from_dict", "preset", "train_nerf", "training_hw"]

log = logging.getLogger(__name__)


def config_from_dict(d: dict) -> NerfTrainConfig:
    """Inverse of ``dataclasses.asdict`` for :class:`NerfTrainConfig` (lists back to tuples)."""
    from dfnet.models.nerfh.grid import GridFieldConfig

    d = dict(d)
    grid = d.pop("grid", {}) or {}
    grid = GridFieldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in grid.items()})
    if d.get("size_hw") is not None:
        d["size_hw"] = tuple(d["size_hw"])
    names = {f.name for f in dataclasses.fields(NerfTrainConfig)}
    return NerfTrainConfig(**{k: v for k, v in d.items() if k in names}, grid=grid)


def training_hw(scene, config: NerfTrainConfig) -> tuple[int, int]:
    """The (H, W) the field is trained at."""
    if config.size_hw is not None:
        return tuple(int(v) for v in config.size_hw)
    h, w = (int(v) for v in scene.image_hw[scene.split(config.split)[0]])
    return max(1, round(h / config.downscale)), max(1, round(w / config.downscale))


def _rays(frames: Frames, normalization, device) -> dict[str, Tensor]:
    h, w = frames.hw
    poses = normalization.nerf_from_apr(frames.world_from_cam.double())
    o, d = camera_rays(poses, frames.intrinsics.double(), pixel_grid(h, w, dtype=torch.float64), convention="opengl")
    n = len(frames)
    return {
        "origins": o.reshape(-1, 3).float().to(device),
        "dirs": d.reshape(-1, 3).float().to(device),
        "rgb": frames.images.permute(0, 2, 3, 1).reshape(-1, 3).to(device),
        "image": torch.arange(n, device=device).repeat_interleave(h * w),
        "hist": frames.histograms.to(device),
    }


def _lr(config: NerfTrainConfig, step: int, progress: float, n_images: int) -> float:
    if config.lr_schedule == "official":
        epoch = step // max(1, n_images) if config.ray_sampling == "image" else step * config.rays_per_step // (
            max(1, n_images) * 1536)
        return config.lr * 0.1 ** (epoch / (config.lrate_decay * 1000))
    return config.lr * (config.lr_final / config.lr) ** min(1.0, max(0.0, progress))


def _draw(rays: dict[str, Tensor], config: NerfTrainConfig, n_pixels: int, g: torch.Generator) -> Tensor:
    dev = rays["rgb"].device
    n_images = rays["hist"].shape[0]
    if config.ray_sampling == "image":
        img = torch.randint(n_images, (1,), generator=g, device=dev)
        perm = torch.randperm(n_pixels, generator=g, device=dev)[: config.rays_per_step]
        return img * n_pixels + perm
    return torch.randint(n_images * n_pixels, (config.rays_per_step,), generator=g, device=dev)


def _shard_seed(seed: int, step: int, shard: int) -> int:
    return ((seed * 1_000_003 + step) * 4099 + shard) % (2**63)


def _render_loss(field, rays, idx, norm, step, config, g, ctx: DistContext):
    """This rank's loss for the global ray batch ``idx`` (mean over its jitter shards) and its terms."""
    shards = config.jitter_shards
    if shards == 1:
        img = rays["image"][idx]
        out_r = field.render(rays["origins"][idx], rays["dirs"][idx], rays["hist"][img], img, near=norm.near,
                             far=norm.far, perturb=True, generator=g)
        return field.loss(out_r, rays["rgb"][idx], step)
    per_rank = shards // ctx.world_size
    losses, terms = [], {}
    for k in range(ctx.rank * per_rank, (ctx.rank + 1) * per_rank):
        part = idx.chunk(shards)[k]
        gk = torch.Generator(device=idx.device).manual_seed(_shard_seed(config.seed, step, k))
        img = rays["image"][part]
        out_r = field.render(rays["origins"][part], rays["dirs"][part], rays["hist"][img], img, near=norm.near,
                             far=norm.far, perturb=True, generator=gk)
        loss_k, terms_k = field.loss(out_r, rays["rgb"][part], step)
        losses.append(loss_k)
        for name, v in terms_k.items():
            terms[name] = terms.get(name, 0) + v / per_rank
    return sum(losses) / per_rank, terms


def _save(run: Path, field, opt, spec, config, step, elapsed, g) -> None:
    save_checkpoint(run / "checkpoint.pt", {
        "stage": "nerf", "field_spec": spec, "model": field.state_dict(), "optimizer": opt.state_dict(),
        "step": step, "elapsed": elapsed, "rng": rng_state(), "generator": g.get_state(),
        "config": dataclasses.asdict(config),
    })
    save_checkpoint(run / "model.pt", {"stage": "nerf", "field_spec": spec, "model": field.state_dict(), "step": step})


def _done(config: NerfTrainConfig, step: int, elapsed: float) -> bool:
    if config.steps is not None:
        return step >= config.steps
    if config.minutes is not None:
        return elapsed >= config.minutes * 60
    raise ConfigError("NeRF training needs steps or minutes")


def train_nerf(data: str | Path, out: str | Path, config: NerfTrainConfig = PRESETS["synthetic"], resume: bool = False,
               *, device: str | torch.device | None = None, progress: bool = True) -> Path:
    """Train NeRF-H on the ``config.split`` frames of the dataset at ``data``; returns the run folder.

    With ``resume`` the run's saved config and state are used (only ``steps``/``minutes`` are taken from
    ``config``, so a run can be extended) and training continues exactly where it stopped.
    """
    from tqdm import tqdm

    run = Path(out)
    ctx = init_distributed(str(device) if device is not None else None)
    dev = ctx.device
    ckpt = None
    if resume and (run / "checkpoint.pt").is_file():
        ckpt = load_checkpoint(run / "checkpoint.pt")
        saved = config_from_dict(read_run_config(run, "nerf")["config"])
        config = dataclasses.replace(saved, steps=config.steps, minutes=config.minutes)
    elif resume:
        log.warning("%s: nothing to resume (no checkpoint.pt); starting afresh", run)
    if config.steps is None and config.minutes is None:
        raise ConfigError("NeRF training needs --steps or --minutes")
    if config.jitter_shards == 1 and ctx.enabled:
        config = dataclasses.replace(config, jitter_shards=ctx.world_size)
    if config.jitter_shards % ctx.world_size or config.rays_per_step % config.jitter_shards:
        raise ConfigError(f"jitter_shards {config.jitter_shards} must be a multiple of the {ctx.world_size} "
                          f"processes and divide rays_per_step {config.rays_per_step}")
    scene = load_scene(data)
    hw = training_hw(scene, config)
    frames = load_frames(scene, config.split, hw)
    norm = scene.normalization
    if ctx.is_main:
        run.mkdir(parents=True, exist_ok=True)
        norm.save(run / "normalization.json")
        write_run_config(run, "nerf", dataclasses.asdict(config), data=str(Path(data).resolve()), hw=list(hw))

    torch.manual_seed(config.seed)
    spec = ckpt["field_spec"] if ckpt else {
        "field": config.field, "appearance": config.appearance, "mapping": config.resolved_mapping(),
        "n_bins": int(frames.histograms.shape[1]), "n_frames": len(frames),
        "aabb": scene_box(scene, frames, norm).tolist(), "grid": dataclasses.asdict(config.grid), "hw": list(hw),
        "transient_at_test": config.transient_at_test,
    }
    field = build_field(spec).to(dev)
    opt = torch.optim.Adam(field.parameters(), lr=config.lr, betas=(0.9, 0.999),
                           eps=1e-15 if config.field == "grid" else 1e-8)
    g = torch.Generator(device=dev).manual_seed(config.seed)
    step, elapsed = 0, 0.0
    if ckpt:
        field.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        set_rng_state(ckpt["rng"])
        g.set_state(ckpt["generator"])
        step, elapsed = int(ckpt["step"]), float(ckpt["elapsed"])
        log.info("%s: resuming at step %d (%.0f s trained)", run, step, elapsed)
    rays = _rays(frames, norm, dev)
    n_pixels = hw[0] * hw[1]
    by_time = config.steps is None
    bar = tqdm(total=round(config.minutes * 60) if by_time else config.steps, initial=round(elapsed) if by_time
               else step, unit="s" if by_time else "step", desc="nerf", disable=not (progress and ctx.is_main),
               dynamic_ncols=True)
    timer, mse_avg = Every(config.checkpoint_seconds), None
    field.train()
    with StopRequest() as stop:
        while not _done(config, step, elapsed) and not stop.requested:
            t0 = time.perf_counter()
            frac = elapsed / (config.minutes * 60) if by_time else step / config.steps
            for group in opt.param_groups:
                group["lr"] = _lr(config, step, frac, len(frames))
            idx = _draw(rays, config, n_pixels, g)
            loss, terms = _render_loss(field, rays, idx, norm, step, config, g, ctx)
            if ctx.enabled:  # every rank sees the same mean loss, stop flag and step time
                shared = all_reduce_sum(torch.stack([loss.detach(), torch.tensor(float(stop.requested), device=dev)]),
                                        ctx)
                loss_all, stop.requested = shared[0] / ctx.world_size, bool(shared[1] > 0)
            else:
                loss_all = loss
            if not torch.isfinite(loss_all):
                raise TrainingDiverged(f"{run}: non-finite NeRF loss at step {step} "
                                       f"({ {k: float(v.detach()) for k, v in terms.items()} }); "
                                       "last good checkpoint kept")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            average_gradients(field.parameters(), ctx)
            opt.step()
            step += 1
            dt = time.perf_counter() - t0
            if ctx.enabled:  # the same clock on every rank, so a time budget ends on the same step
                dt = float(all_reduce_sum(torch.tensor([dt], device=dev), ctx)[0]) / ctx.world_size
            elapsed += dt
            mse = float(terms["mse"].detach())
            mse_avg = mse if mse_avg is None else 0.95 * mse_avg + 0.05 * mse
            bar.update(int(elapsed) - bar.n if by_time else 1)
            if step % 10 == 0:
                bar.set_postfix(step=step, psnr=f"{-10 * math.log10(max(mse_avg, 1e-10)):.2f}")
            if timer.due() and ctx.is_main:
                _save(run, field, opt, spec, config, step, elapsed, g)
    bar.close()
    if ctx.is_main:
        _save(run, field, opt, spec, config, step, elapsed, g)
    barrier(ctx)
    log.info("%s: NeRF-H %s trained %d steps in %.0f s%s", run, config.field, step, elapsed,
             " (stopped by signal)" if stop.requested else "")
    return run
