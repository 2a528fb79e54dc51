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
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor

from dfnet.checkpoint import load_checkpoint, save_checkpoint
from dfnet.data.frames import Frames, load_frames
from dfnet.data.loading import load_scene
from dfnet.data.splits import apply_split_rule
from dfnet.errors import ConfigError, TrainingDiverged
from dfnet.geometry import camera_rays, pixel_grid
from dfnet.models.nerfh.renderer import build_field
from dfnet.runs import NerfRun, load_run, write_run
from dfnet.schedules import set_lr
from dfnet.training.distributed import DistContext, all_reduce_sum, average_gradients, barrier, init_distributed
from dfnet.training.loop import Budget, Loop, rng_state, set_rng_state, start_run
from dfnet.training.nerf_bounds import scene_box
from dfnet.training.nerf_config import PRESETS, NerfTrainConfig

__all__ = ["PRESETS", "NerfTrainConfig", "train_nerf", "training_hw"]

log = logging.getLogger(__name__)


def training_hw(scene, config: NerfTrainConfig) -> tuple[int, int]:
    """The (H, W) the field is trained at."""
    if config.size_hw is not None:
        return tuple(int(v) for v in config.size_hw)
    h, w = (int(v) for v in scene.image_hw[scene.split(config.split)[0]])
    return max(1, round(h / config.downscale)), max(1, round(w / config.downscale))


def _rays(frames: Frames, normalization, device) -> dict[str, Tensor]:
    h, w = frames.hw
    poses = normalization.nerf_from_apr(frames.world_from_cam_apr.double())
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
        epoch = (
            step // max(1, n_images)
            if config.ray_sampling == "image"
            else step * config.rays_per_step // (max(1, n_images) * 1536)
        )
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


def _rays_loss(field, rays, idx, norm, step, g):
    """NeRF-H's loss and its terms on the rays ``idx``, rendered with jitter drawn from ``g``."""
    img = rays["image"][idx]
    out = field.render(
        rays["origins"][idx],
        rays["dirs"][idx],
        rays["hist"][img],
        img,
        near=norm.near,
        far=norm.far,
        perturb=True,
        generator=g,
    )
    return field.loss(out, rays["rgb"][idx], step)


def _render_loss(field, rays, idx, norm, step, config, g, ctx: DistContext):
    """This rank's loss for the global ray batch ``idx`` (mean over its jitter shards) and its terms."""
    shards = config.jitter_shards
    if shards == 1:
        return _rays_loss(field, rays, idx, norm, step, g)
    per_rank = shards // ctx.world_size
    losses, terms = [], {}
    for k in range(ctx.rank * per_rank, (ctx.rank + 1) * per_rank):
        part = idx.chunk(shards)[k]
        gk = torch.Generator(device=idx.device).manual_seed(_shard_seed(config.seed, step, k))
        loss_k, terms_k = _rays_loss(field, rays, part, norm, step, gk)
        losses.append(loss_k)
        for name, v in terms_k.items():
            terms[name] = terms.get(name, 0) + v / per_rank
    return sum(losses) / per_rank, terms


@dataclass
class NerfState:
    """What an exact resume needs besides the model, optimiser and RNGs."""

    step: int = 0
    elapsed: float = 0.0
    """Training time so far (the budget's clock, across resumes), seconds."""


@dataclass
class NerfTraining:
    """The objects of one NeRF-H run (built by :func:`_setup`)."""

    run: Path
    config: NerfTrainConfig
    ctx: DistContext
    field: torch.nn.Module
    opt: torch.optim.Optimizer
    gen: torch.Generator
    spec: dict
    rays: dict[str, Tensor]
    norm: object
    n_images: int
    n_pixels: int
    state: NerfState


def _save(t: NerfTraining) -> None:
    save_checkpoint(
        t.run / "checkpoint.pt",
        {
            "stage": "nerf",
            "field_spec": t.spec,
            "model": t.field.state_dict(),
            "optimizer": t.opt.state_dict(),
            "step": t.state.step,
            "elapsed": t.state.elapsed,
            "rng": rng_state(),
            "generator": t.gen.get_state(),
            "config": t.config.to_dict(),
        },
    )
    save_checkpoint(
        t.run / "model.pt", {"stage": "nerf", "field_spec": t.spec, "model": t.field.state_dict(), "step": t.state.step}
    )


def budget(config: NerfTrainConfig) -> Budget:
    """The stage's budget: ``steps`` when given (it wins over ``minutes``), else ``minutes``."""
    if config.steps is None and config.minutes is None:
        raise ConfigError("NeRF training needs --steps or --minutes")
    return Budget(steps=config.steps) if config.steps is not None else Budget(minutes=config.minutes)


def _resolve(
    run: Path, config: NerfTrainConfig, resuming: bool, ctx: DistContext
) -> tuple[NerfTrainConfig, dict | None]:
    """The config to train with (the saved one when resuming, with the new budget) and the checkpoint."""
    ckpt = None
    if resuming:
        ckpt = load_checkpoint(run / "checkpoint.pt")
        saved = NerfTrainConfig.from_dict(load_run(run, "nerf").config)
        config = dataclasses.replace(saved, steps=config.steps, minutes=config.minutes)
    budget(config)
    if config.jitter_shards == 1 and ctx.enabled:
        config = dataclasses.replace(config, jitter_shards=ctx.world_size)
    if config.jitter_shards % ctx.world_size or config.rays_per_step % config.jitter_shards:
        raise ConfigError(
            f"jitter_shards {config.jitter_shards} must be a multiple of the {ctx.world_size} "
            f"processes and divide rays_per_step {config.rays_per_step}"
        )
    return config, ckpt


def _setup(data, run: Path, config: NerfTrainConfig, ckpt: dict | None, ctx: DistContext) -> NerfTraining:
    """Frames, run folder, field, optimiser and generator, restored from ``ckpt`` when resuming."""
    scene = load_scene(data, dfnet_setup=config.dfnet_setup, intrinsics=config.intrinsics)
    scene = apply_split_rule(scene, config.split_rule)
    hw = training_hw(scene, config)
    frames = load_frames(scene, config.split, hw)
    norm = scene.normalization
    if ctx.is_main:
        run.mkdir(parents=True, exist_ok=True)
        norm.save(run / "normalization.json")
        write_run(NerfRun(path=run, config=config.to_dict(), data=Path(data).resolve(), hw=hw))
    torch.manual_seed(config.seed)
    spec = (
        ckpt["field_spec"]
        if ckpt
        else {
            "field": config.field,
            "appearance": config.appearance,
            "mapping": config.resolved_mapping(),
            "n_bins": int(frames.histograms.shape[1]),
            "n_frames": len(frames),
            "aabb": scene_box(scene, frames, norm).tolist(),
            "grid": dataclasses.asdict(config.grid),
            "hw": list(hw),
            "transient_at_test": config.transient_at_test,
        }
    )
    field = build_field(spec).to(ctx.device)
    opt = torch.optim.Adam(
        field.parameters(), lr=config.lr, betas=(0.9, 0.999), eps=1e-15 if config.field == "grid" else 1e-8
    )
    g = torch.Generator(device=ctx.device).manual_seed(config.seed)
    state = NerfState()
    if ckpt:
        field.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        set_rng_state(ckpt["rng"])
        g.set_state(ckpt["generator"])
        state = NerfState(int(ckpt["step"]), float(ckpt["elapsed"]))
        log.info("%s: resuming at step %d (%.0f s trained)", run, state.step, state.elapsed)
    return NerfTraining(
        run, config, ctx, field, opt, g, spec, _rays(frames, norm, ctx.device), norm, len(frames), hw[0] * hw[1], state
    )


def _step(t: NerfTraining, progress: float) -> dict[str, Tensor]:
    """One Adam step on a fresh ray batch; raises :class:`TrainingDiverged` (on every rank) for a non-finite loss."""
    c, st, ctx = t.config, t.state, t.ctx
    set_lr(t.opt, _lr(c, st.step, progress, t.n_images))
    idx = _draw(t.rays, c, t.n_pixels, t.gen)
    loss, terms = _render_loss(t.field, t.rays, idx, t.norm, st.step, c, t.gen, ctx)
    loss_all = all_reduce_sum(loss.detach(), ctx) / ctx.world_size  # every rank sees the same mean loss
    if not torch.isfinite(loss_all):
        raise TrainingDiverged(
            f"{t.run}: non-finite NeRF loss at step {st.step} "
            f"({ {k: float(v.detach()) for k, v in terms.items()} }); last good checkpoint kept"
        )
    t.opt.zero_grad(set_to_none=True)
    loss.backward()
    average_gradients(t.field.parameters(), ctx)
    t.opt.step()
    st.step += 1
    return terms


def train_nerf(
    data: str | Path,
    out: str | Path,
    config: NerfTrainConfig = PRESETS["synthetic"],
    resume: bool = False,
    *,
    force: bool = False,
    device: str | torch.device | None = None,
    progress: bool = True,
) -> Path:
    """Train NeRF-H on the ``config.split`` frames of the dataset at ``data``; returns the run folder.

    With ``resume`` the run's saved config and state are used (only ``steps``/``minutes`` are taken from
    ``config``, so a run can be extended) and training continues exactly where it stopped. A folder that
    already holds a run is refused unless ``resume`` or ``force`` (start afresh) is given.
    """
    run = Path(out)
    ctx = init_distributed(str(device) if device is not None else None)
    config, ckpt = _resolve(run, config, start_run(run, resume, force, "nerf"), ctx)
    t = _setup(data, run, config, ckpt, ctx)
    b, mse_avg = budget(config), None
    t.field.train()
    with Loop(
        b, ctx, elapsed=t.state.elapsed, checkpoint_seconds=config.checkpoint_seconds, progress=progress, desc="nerf"
    ) as loop:
        while not loop.done(steps=t.state.step):
            frac = b.fractions(t.state.step, 0, t.state.elapsed)["steps" if b.steps is not None else "time"]
            terms = _step(t, frac)
            t.state.elapsed = loop.tick(t.state.step)
            mse = float(terms["mse"].detach())
            mse_avg = mse if mse_avg is None else 0.95 * mse_avg + 0.05 * mse
            if t.state.step % 10 == 0:
                loop.bar.set_postfix(psnr=f"{-10 * math.log10(max(mse_avg, 1e-10)):.2f}")
            if loop.checkpoint_due():
                _save(t)
    if ctx.is_main:
        _save(t)
    barrier(ctx)
    log.info(
        "%s: NeRF-H %s trained %d steps in %.0f s%s",
        run,
        config.field,
        t.state.step,
        t.state.elapsed,
        " (stopped by signal)" if loop.stopped else "",
    )
    return run
