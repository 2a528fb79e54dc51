"""The DFNet stage (paper section 3.1, eq. 2-5, and RVS of section 3.3), and the PoseNet-style baseline.

``train_dfnet(data, nerf_run, out, config)`` trains on the dataset's training split: each batch holds
real images and NeRF-H renders at their ground-truth poses with their own histograms (rendered once and
cached in ``RUN/pairs.pt``), plus RVS views at perturbed poses refreshed every ``rvs_every`` epochs.
Model selection, the LR schedule and early stopping use a validation split carved from the *training*
frames (``RUN/split.json`` lists both); test labels are never read. ``--triplet none --no-rvs
--no-render-pairs`` gives the PoseNet-style baseline, trained by the same loop.

Run folder: ``config.json`` (resolved options), ``normalization.json`` (from the NeRF run),
``checkpoint.pt`` (exact resume), ``model.pt`` (selected weights, for :func:`dfnet.models.dfnet.load_dfnet`),
``metrics.json`` and ``history.json``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from dfnet.atomic import atomic_write_json
from dfnet.checkpoint import load_checkpoint, save_checkpoint
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.data.normalization import Normalization
from dfnet.data.splits import apply_split_rule
from dfnet.errors import ConfigError
from dfnet.geometry import perturb_poses
from dfnet.models.dfnet import build_dfnet, model_payload
from dfnet.runs import DfnetRun, load_run, write_run
from dfnet.schedules import half_cosine, set_lr
from dfnet.training.dfnet_config import PRESETS, DfnetConfig
from dfnet.training.dfnet_step import LoopState, TrainData, train_step, validate
from dfnet.training.dfnet_views import carve_validation, render_views
from dfnet.training.distributed import DistContext, barrier, init_distributed, sync_batchnorm
from dfnet.training.loop import Budget, Loop, Progress, rng_state, set_rng_state, start_run

log = logging.getLogger(__name__)

__all__ = ["PRESETS", "DfnetConfig", "train_dfnet"]


def _resolve_config(out: Path, config: DfnetConfig, resuming: bool) -> DfnetConfig:
    """``config``, or when resuming the run's saved options with ``epochs`` and ``minutes`` from ``config``."""
    if not resuming:
        return config
    saved = DfnetConfig.from_dict(load_run(out, "dfnet").config)
    return DfnetConfig.from_dict({**saved.to_dict(), "epochs": config.epochs, "minutes": config.minutes})


def _renderer_and_normalization(nerf_run, renderer, device, needed: bool):
    if renderer is None and needed:
        if nerf_run is None:
            raise ConfigError("render pairs and RVS need a NeRF-H run (--nerf); or use --no-render-pairs --no-rvs")
        from dfnet.models.nerfh import load_nerf

        renderer = load_nerf(nerf_run, device)
    if renderer is not None and getattr(renderer, "normalization", None) is not None:
        return renderer, renderer.normalization
    if nerf_run is not None and (Path(nerf_run) / "normalization.json").is_file():
        return renderer, Normalization.load(Path(nerf_run) / "normalization.json")
    return renderer, None


def _end_epoch(out: Path, model, sched, st: LoopState, val, train_terms: dict, cfg, write: bool = True) -> bool:
    """Validation, LR schedule, selection and early stopping; True when training should stop.
    ``write``: save ``model.pt`` (rank 0 only under torchrun; every rank validates identically)."""
    rec = {"epoch": st.epoch, "steps": st.steps, "elapsed_s": round(st.elapsed_s, 2), **train_terms}
    if len(val[0]):
        v = validate(model, *val)
        rec.update(v)
        if cfg.lr_schedule == "plateau":
            sched.step(v["val_loss"])
        if v["val_loss"] < st.best_val:
            st.best_val, st.best_epoch, st.since_best = v["val_loss"], st.epoch, 0
            if write:
                save_checkpoint(out / "model.pt", model_payload(model, epoch=st.epoch, val_loss=v["val_loss"]))
        else:
            st.since_best += 1
    elif write:  # no validation frames: the last weights are the selected ones
        save_checkpoint(out / "model.pt", model_payload(model, epoch=st.epoch))
    st.history.append(rec)
    return st.since_best >= cfg.early_stop_patience


def _pairs(t: DfnetTraining, bar: Progress) -> torch.Tensor:
    cache, d, cfg = t.out / "pairs.pt", t.data, t.cfg
    if cache.is_file():
        c = load_checkpoint(cache)
        if c.get("names") == list(t.names) and tuple(c.get("render_hw", ())) == tuple(cfg.render_hw):
            return c["images"].to(d.images.device)
    bar.set_description("rendering pairs")
    imgs = render_views(t.renderer, d.poses, d.intrinsics, d.hist, cfg.input_hw, cfg.render_hw, cfg.render_batch)
    save_checkpoint(cache, {"images": imgs.cpu(), "names": list(t.names), "render_hw": list(cfg.render_hw)})
    return imgs


def _refresh_rvs(renderer, d: TrainData, cfg: DfnetConfig, g: torch.Generator) -> None:
    poses = perturb_poses(
        d.poses.double().cpu(), trans_max=cfg.rvs_trans, rot_max_deg=cfg.rvs_rot_deg, d_max=cfg.rvs_d_max, generator=g
    ).to(d.poses)
    d.rvs_poses = poses
    d.rvs_images = render_views(renderer, poses, d.intrinsics, d.hist, cfg.input_hw, cfg.render_hw, cfg.render_batch)


@dataclass
class DfnetTraining:
    """The objects of one DFNet run (built by :func:`_setup`); ``st`` is its resumable loop state."""

    out: Path
    cfg: DfnetConfig
    ctx: DistContext
    renderer: Any
    model: torch.nn.Module
    opt: torch.optim.Optimizer
    sched: Any
    gen: torch.Generator
    data: TrainData
    val: tuple[torch.Tensor, torch.Tensor]
    names: list[str]
    """Names of the training frames (the validation frames excluded)."""
    n_val: int
    st: LoopState

    @property
    def batch_size(self) -> int:
        return min(self.cfg.batch_size, len(self.names))

    @property
    def n_batches(self) -> int:
        return len(self.names) // self.batch_size


def _save(t: DfnetTraining) -> None:
    payload: dict[str, Any] = {
        "model": t.model.state_dict(),
        "optimizer": t.opt.state_dict(),
        "scheduler": t.sched.state_dict(),
        "loop": t.st.to_dict(),
        "generator": t.gen.get_state(),
        "rng": rng_state(),
        "config": t.cfg.to_dict(),
    }
    if t.data.rvs_images is not None:
        payload["rvs_images"], payload["rvs_poses"] = t.data.rvs_images.cpu(), t.data.rvs_poses.cpu()
    save_checkpoint(t.out / "checkpoint.pt", payload)


def _write_folder(out: Path, data, nerf_run, cfg: DfnetConfig, scene, frames, tr, va) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_run(
        DfnetRun(
            path=out,
            config=cfg.to_dict(),
            data=Path(data).resolve(),
            nerf=None if nerf_run is None else Path(nerf_run).resolve(),
        )
    )
    scene.normalization.save(out / "normalization.json")
    atomic_write_json(
        out / "split.json",
        {"rule": cfg.split_rule, "train": [frames.names[i] for i in tr], "val": [frames.names[i] for i in va]},
    )


def _restore(t: DfnetTraining) -> None:
    ck = load_checkpoint(t.out / "checkpoint.pt", map_location=t.ctx.device)
    t.model.load_state_dict(ck["model"])
    t.opt.load_state_dict(ck["optimizer"])
    t.sched.load_state_dict(ck["scheduler"])
    t.st = LoopState.from_dict(ck["loop"])
    t.gen.set_state(ck["generator"])
    set_rng_state(ck["rng"])
    if "rvs_images" in ck:
        t.data.rvs_images, t.data.rvs_poses = ck["rvs_images"].to(t.ctx.device), ck["rvs_poses"].to(t.ctx.device)


def _setup(data, nerf_run, out: Path, cfg: DfnetConfig, resuming: bool, renderer, ctx: DistContext) -> DfnetTraining:
    """Frames (training and validation), run folder, model, optimiser and scheduler, restored when resuming."""
    device = ctx.device
    renderer, norm = _renderer_and_normalization(nerf_run, renderer, device, cfg.render_pairs or cfg.rvs)
    scene = apply_split_rule(load_scene(data, normalization=norm), cfg.split_rule)
    frames = load_frames(scene, "train", cfg.input_hw)
    tr, va = carve_validation(len(frames), cfg.val_fraction)
    f = frames.to(device)
    d = TrainData(f.images[tr], f.world_from_cam_apr[tr], f.intrinsics[tr], f.histograms[tr])
    if min(cfg.batch_size, len(tr)) % ctx.world_size:
        raise ConfigError(f"batch size {min(cfg.batch_size, len(tr))} does not split over {ctx.world_size} processes")
    if ctx.is_main:
        _write_folder(out, data, nerf_run, cfg, scene, frames, tr, va)
    torch.manual_seed(cfg.seed)
    model = sync_batchnorm(build_dfnet(cfg.arch, cfg.weights).to(device), ctx)
    for p in model.backbone.features[: cfg.frozen_layers].parameters():  # CPU preset: early blocks stay ImageNet's
        p.requires_grad_(False)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=cfg.plateau_factor, patience=cfg.plateau_patience)
    t = DfnetTraining(
        out,
        cfg,
        ctx,
        renderer,
        model,
        opt,
        sched,
        torch.Generator().manual_seed(cfg.seed),
        d,
        (f.images[va], f.world_from_cam_apr[va]),
        [frames.names[i] for i in tr],
        len(va),
        LoopState(),
    )
    if resuming:
        _restore(t)
    return t


def _render_pairs(t: DfnetTraining, loop: Loop) -> None:
    """The NeRF-H renders at the training poses: rank 0 renders and caches them, the others read the cache."""
    r0 = loop.clock()
    if not t.ctx.is_main:
        barrier(t.ctx)
    t.data.pairs = _pairs(t, loop.bar)
    if t.ctx.is_main:
        barrier(t.ctx)
    t.st.render_s += loop.clock() - r0


def _start_epoch(t: DfnetTraining, loop: Loop) -> None:
    """A new batch order, and RVS views refreshed every ``rvs_every`` epochs."""
    st, cfg = t.st, t.cfg
    st.perm = torch.randperm(len(t.names), generator=t.gen)
    if cfg.rvs and st.epoch % cfg.rvs_every == 0 and st.rvs_epoch != st.epoch:
        loop.bar.set_description("rendering RVS")
        r0 = loop.clock()
        _refresh_rvs(t.renderer, t.data, cfg, t.gen)
        st.render_s += loop.clock() - r0
        st.rvs_epoch = st.epoch
    loop.bar.set_description("training")


def _batches(t: DfnetTraining, loop: Loop) -> tuple[dict[str, float], int, bool]:
    """The rest of the epoch's batches, until the epoch ends, a stop signal or the time budget.
    Returns the summed loss terms, the number of batches done and whether the time ran out."""
    st, bsz, sums, first, over = t.st, t.batch_size, {}, t.st.batch, False
    for b in range(st.batch, t.n_batches):
        idx = st.perm[b * bsz : (b + 1) * bsz].to(t.ctx.device)
        if t.cfg.lr_schedule == "cosine":
            set_lr(t.opt, t.cfg.lr * half_cosine(loop.spent(st.steps, st.epoch + b / t.n_batches), t.cfg.lr_final))
        for k, v in train_step(t.model, t.opt, t.data, idx, t.cfg, t.ctx, st.steps).items():
            sums[k] = sums.get(k, 0.0) + v
        st.steps += 1
        st.batch = b + 1
        st.elapsed_s = loop.tick(st.steps, st.epoch + st.batch / t.n_batches)
        over = loop.out_of_time()
        if loop.stopped or over:
            break
        if loop.checkpoint_due():
            _save(t)
    return sums, st.batch - first, over


def _epoch(t: DfnetTraining, loop: Loop) -> str | None:
    """One epoch (or the rest of one) and its validation; the stop reason when training ends here."""
    st = t.st
    if st.batch == 0:
        _start_epoch(t, loop)
    sums, n_done, out_of_time = _batches(t, loop)
    if loop.stopped:
        return "interrupted"
    st.elapsed_s = loop.clock()
    terms = {f"train_{k}": v / max(1, n_done) for k, v in sums.items()}
    stopping = _end_epoch(t.out, t.model, t.sched, st, t.val, terms, t.cfg, write=t.ctx.is_main)
    if st.batch >= t.n_batches:
        st.epoch, st.batch = st.epoch + 1, 0
    last = st.history[-1]
    loop.bar.set_postfix(
        loss=f"{last.get('train_total', float('nan')):.4f}", val=f"{last.get('val_loss', float('nan')):.4f}"
    )
    return "early stop" if stopping else "time budget" if out_of_time else None


def _finish(t: DfnetTraining, reason: str) -> None:
    st = t.st
    metrics = {
        "stop_reason": reason,
        "epochs": st.epoch,
        "steps": st.steps,
        "elapsed_s": st.elapsed_s,
        "render_s": st.render_s,
        "best_val_loss": st.best_val,
        "best_epoch": st.best_epoch,
        "n_train": len(t.names),
        "n_val": t.n_val,
        "device": str(t.ctx.device),
    }
    atomic_write_json(t.out / "metrics.json", metrics)
    atomic_write_json(t.out / "history.json", st.history)
    log.info(
        "DFNet training stopped (%s) after %d epochs, %d steps, %.1f s (%.1f s rendering); best val %.5f",
        reason,
        st.epoch,
        st.steps,
        st.elapsed_s,
        st.render_s,
        st.best_val,
    )


def train_dfnet(
    data: str | Path,
    nerf_run: str | Path | None,
    out: str | Path,
    config: DfnetConfig = PRESETS["7scenes"],
    resume: bool = False,
    *,
    force: bool = False,
    renderer=None,
    device: str | torch.device | None = None,
    progress: bool = True,
) -> Path:
    """Train DFNet (or the baseline) on ``data``'s training split; returns the run folder ``out``.

    ``renderer`` overrides ``load_nerf(nerf_run)`` (tests); ``nerf_run`` may be None when neither render
    pairs nor RVS are used. ``resume`` continues ``out`` exactly (the saved options, with ``epochs`` and
    ``minutes`` taken from ``config``); a folder that already holds a run is refused unless ``resume`` or
    ``force`` (start afresh) is given.

    Under ``torchrun`` every rank draws the same global batch order and RVS poses, computes its shard of
    each batch (``batch_size`` must divide evenly), mines triplets on the gathered global batch, averages
    gradients and synchronises BatchNorm; rank 0 alone writes the run folder and shows the bar.
    """
    out = Path(out)
    resuming = start_run(out, resume, force, "dfnet")
    cfg = _resolve_config(out, config, resuming)
    cfg.validate()
    ctx = init_distributed(None if device is None else str(device))
    t = _setup(data, nerf_run, out, cfg, resuming, renderer, ctx)
    budget = Budget(epochs=cfg.epochs, minutes=cfg.minutes, clock=cfg.budget_clock)
    reason = "epochs"
    with Loop(
        budget, ctx, elapsed=t.st.elapsed_s, checkpoint_seconds=cfg.checkpoint_every_s, progress=progress, desc="dfnet"
    ) as loop:
        loop.bar.update(t.st.steps, t.st.epoch, t.st.elapsed_s)
        if cfg.render_pairs:
            _render_pairs(t, loop)
        while t.st.epoch < cfg.epochs:
            stop = _epoch(t, loop)
            if stop is not None:
                reason = stop
                break
        t.st.elapsed_s = loop.clock()
        if ctx.is_main:
            _save(t)
    if ctx.is_main:
        _finish(t, reason)
    barrier(ctx)
    return out


def dfnet_run_finished(out: str | Path) -> bool:
    """Whether the DFNet run ``out`` has ended: its ``metrics.json`` is written, by a stop other than an interrupt."""
    metrics = Path(out) / "metrics.json"
    return metrics.is_file() and json.loads(metrics.read_text())["stop_reason"] != "interrupted"


def pose_run_path(out: str | Path) -> Path:
    """Where :func:`train_dfnet_after_pose_run` keeps the pose-only run of the DFNet run ``out``: ``OUT-pose``."""
    out = Path(out)
    return out.with_name(f"{out.name}-pose")


def train_dfnet_after_pose_run(
    data: str | Path,
    nerf_run: str | Path | None,
    out: str | Path,
    config: DfnetConfig,
    pose_minutes: float,
    resume: bool = False,
    *,
    force: bool = False,
    renderer=None,
    **options: Any,
) -> Path:
    """DFNet whose time budget (``config.minutes``) starts with a pose-only run: the PoseNet-style baseline's
    settings (no render pairs, feature loss or RVS) for ``pose_minutes`` in :func:`pose_run_path`, then
    :func:`train_dfnet` from its selected weights for the rest. On real frames with the ``cpu`` preset this
    converges further at the same budget (docs/benchmarks.md, section ``redkitchen-warmup``). A finished pose
    run is reused (unless ``force``); ``resume``, ``force``, ``renderer`` and ``options`` (``device``,
    ``progress``) apply to both runs. Both read the dataset with the NeRF-H run's normalisation: the pose run's
    weights regress poses in DFNet's APR frame. Returns the DFNet run, or the pose run when that was interrupted
    (DFNet then has not started)."""
    if config.minutes is None or not 0 < pose_minutes < config.minutes:
        raise ConfigError(
            f"--pose-warmup {pose_minutes} needs a time budget (--minutes) above it, got minutes={config.minutes}"
        )
    pose = pose_run_path(out)
    if force or not dfnet_run_finished(pose):
        pose_cfg = replace(config.pose_only(), minutes=pose_minutes)
        # the NeRF-H run's normalisation fixes the APR frame, so both runs regress poses in the same frame
        again = resume and (pose / "checkpoint.pt").is_file()
        train_dfnet(data, nerf_run, pose, pose_cfg, again, force=force, renderer=renderer, **options)
        if not dfnet_run_finished(pose):  # interrupted: DFNet must not start from an unfinished pose run
            log.warning("%s: the pose-only run was interrupted; rerun with --resume to continue it", pose)
            return pose
    cfg = replace(config, weights=str(pose / "model.pt"), minutes=config.minutes - pose_minutes)
    return train_dfnet(data, nerf_run, out, cfg, resume, force=force, renderer=renderer, **options)
