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

import logging
import time
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from dfnet.atomic import atomic_write_json
from dfnet.checkpoint import load_checkpoint, save_checkpoint
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.data.normalization import Normalization
from dfnet.data.splits import apply_split_rule
from dfnet.errors import ConfigError
from dfnet.geometry import perturb_poses
from dfnet.models.dfnet import build_dfnet, model_payload
from dfnet.training.dfnet_config import PRESETS, DfnetConfig, preset
from dfnet.training.dfnet_step import LoopState, TrainData, train_step, validate
from dfnet.training.dfnet_views import carve_validation, render_views
from dfnet.training.distributed import any_rank, barrier, init_distributed, sync_batchnorm
from dfnet.training.runstate import Every, StopRequest, read_run_config, rng_state, set_rng_state, write_run_config

log = logging.getLogger(__name__)

__all__ = ["PRESETS", "DfnetConfig", "preset", "train_dfnet"]


def _resolve_config(out: Path, config: DfnetConfig, resume: bool) -> DfnetConfig:
    if not resume:
        if (out / "checkpoint.pt").exists():
            raise ConfigError(f"{out}: already holds a DFNet run; pass resume=True (--resume) or another --out")
        return config
    if not (out / "checkpoint.pt").is_file():
        raise ConfigError(f"{out}: nothing to resume (no checkpoint.pt)")
    saved = DfnetConfig.from_dict(read_run_config(out, "dfnet")["config"])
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


def _pairs(out: Path, renderer, d: TrainData, names, cfg: DfnetConfig, bar) -> torch.Tensor:
    cache = out / "pairs.pt"
    if cache.is_file():
        c = load_checkpoint(cache)
        if c.get("names") == list(names) and tuple(c.get("render_hw", ())) == tuple(cfg.render_hw):
            return c["images"].to(d.images.device)
    bar.set_description("rendering pairs")
    imgs = render_views(renderer, d.poses, d.intrinsics, d.hist, cfg.input_hw, cfg.render_hw, cfg.render_batch)
    save_checkpoint(cache, {"images": imgs.cpu(), "names": list(names), "render_hw": list(cfg.render_hw)})
    return imgs


def _refresh_rvs(renderer, d: TrainData, cfg: DfnetConfig, g: torch.Generator) -> None:
    poses = perturb_poses(d.poses.double().cpu(), trans_max=cfg.rvs_trans, rot_max_deg=cfg.rvs_rot_deg,
                          d_max=cfg.rvs_d_max, generator=g).to(d.poses)
    d.rvs_poses = poses
    d.rvs_images = render_views(renderer, poses, d.intrinsics, d.hist, cfg.input_hw, cfg.render_hw, cfg.render_batch)


def _save(out: Path, model, opt, sched, st: LoopState, g: torch.Generator, d: TrainData, cfg) -> None:
    payload: dict[str, Any] = {
        "model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
        "loop": st.to_dict(), "generator": g.get_state(), "rng": rng_state(), "config": cfg.to_dict(),
    }
    if d.rvs_images is not None:
        payload["rvs_images"], payload["rvs_poses"] = d.rvs_images.cpu(), d.rvs_poses.cpu()
    save_checkpoint(out / "checkpoint.pt", payload)


def _end_epoch(out: Path, model, sched, st: LoopState, val, train_terms: dict, cfg, write: bool = True) -> bool:
    """Validation, LR schedule, selection and early stopping; True when training should stop.
    ``write``: save ``model.pt`` (rank 0 only under torchrun; every rank validates identically)."""
    rec = {"epoch": st.epoch, "steps": st.steps, "elapsed_s": round(st.elapsed_s, 2), **train_terms}
    if len(val[0]):
        v = validate(model, *val)
        rec.update(v)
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


def train_dfnet(data: str | Path, nerf_run: str | Path | None, out: str | Path,
                config: DfnetConfig = PRESETS["7scenes"], resume: bool = False, *,
                renderer=None, device: str | torch.device | None = None, progress: bool = True) -> Path:
    """Train DFNet (or the baseline) on ``data``'s training split; returns the run folder ``out``.

    ``renderer`` overrides ``load_nerf(nerf_run)`` (tests); ``nerf_run`` may be None when neither render
    pairs nor RVS are used. ``resume`` continues ``out`` exactly (the saved options, with ``epochs`` and
    ``minutes`` taken from ``config``).

    Under ``torchrun`` every rank draws the same global batch order and RVS poses, computes its shard of
    each batch (``batch_size`` must divide evenly), mines triplets on the gathered global batch, averages
    gradients and synchronises BatchNorm; rank 0 alone writes the run folder and shows the bar.
    """
    out = Path(out)
    cfg = _resolve_config(out, config, resume)
    cfg.validate()
    ctx = init_distributed(None if device is None else str(device))
    device, main = ctx.device, ctx.is_main
    renderer, norm = _renderer_and_normalization(nerf_run, renderer, device, cfg.render_pairs or cfg.rvs)
    scene = apply_split_rule(load_scene(data, normalization=norm), cfg.split_rule)
    frames = load_frames(scene, "train", cfg.input_hw)
    tr, va = carve_validation(len(frames), cfg.val_fraction)
    f = frames.to(device)
    d = TrainData(f.images[tr], f.world_from_cam[tr], f.intrinsics[tr], f.histograms[tr])
    val = (f.images[va], f.world_from_cam[va])
    if min(cfg.batch_size, len(tr)) % ctx.world_size:
        raise ConfigError(f"batch size {min(cfg.batch_size, len(tr))} does not split over {ctx.world_size} processes")
    if main:
        out.mkdir(parents=True, exist_ok=True)
        write_run_config(out, "dfnet", cfg.to_dict(), data=str(Path(data).resolve()),
                         nerf=None if nerf_run is None else str(Path(nerf_run).resolve()))
        scene.normalization.save(out / "normalization.json")
        atomic_write_json(out / "split.json", {"rule": cfg.split_rule, "train": [frames.names[i] for i in tr],
                                               "val": [frames.names[i] for i in va]})

    torch.manual_seed(cfg.seed)
    model = sync_batchnorm(build_dfnet(cfg.arch(), cfg.weights).to(device), ctx)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=cfg.plateau_factor, patience=cfg.plateau_patience)
    g = torch.Generator().manual_seed(cfg.seed)
    st = LoopState()
    if resume:
        ck = load_checkpoint(out / "checkpoint.pt", map_location=device)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        st = LoopState.from_dict(ck["loop"])
        g.set_state(ck["generator"])
        set_rng_state(ck["rng"])
        if "rvs_images" in ck:
            d.rvs_images, d.rvs_poses = ck["rvs_images"].to(device), ck["rvs_poses"].to(device)
    n_batches = len(tr) // min(cfg.batch_size, len(tr))
    bsz = min(cfg.batch_size, len(tr))
    budget = None if cfg.minutes is None else cfg.minutes * 60.0
    now = time.process_time if cfg.budget_clock == "process" else time.monotonic
    t0, base = now(), st.elapsed_s
    every = Every(cfg.checkpoint_every_s)
    bar = tqdm(total=cfg.epochs, initial=st.epoch, unit="epoch", disable=not (progress and main), dynamic_ncols=True)
    reason = "epochs"

    def clock() -> float:
        st.elapsed_s = base + now() - t0
        return st.elapsed_s

    with StopRequest() as stop:
        if cfg.render_pairs:
            r0 = now()
            if not main:  # rank 0 renders and caches the pairs, the others read the cache
                barrier(ctx)
            d.pairs = _pairs(out, renderer, d, [frames.names[i] for i in tr], cfg, bar)
            if main:
                barrier(ctx)
            st.render_s += now() - r0
        while st.epoch < cfg.epochs:
            if st.batch == 0:
                st.perm = torch.randperm(len(tr), generator=g)
                if cfg.rvs and st.epoch % cfg.rvs_every == 0 and st.rvs_epoch != st.epoch:
                    bar.set_description("rendering RVS")
                    r0 = now()
                    _refresh_rvs(renderer, d, cfg, g)
                    st.render_s += now() - r0
                    st.rvs_epoch = st.epoch
                bar.set_description("training")
            sums: dict[str, float] = {}
            out_of_time, first = False, st.batch
            for b in range(st.batch, n_batches):
                idx = st.perm[b * bsz:(b + 1) * bsz].to(device)
                for k, v in train_step(model, opt, d, idx, cfg, ctx, st.steps).items():
                    sums[k] = sums.get(k, 0.0) + v
                st.steps += 1
                st.batch = b + 1
                over = budget is not None and clock() >= budget
                if ctx.enabled:  # every rank takes the same branch
                    stop.requested, over = any_rank([stop.requested, over], ctx)
                if stop.requested:
                    break
                if over:
                    out_of_time = True
                    break
                if every.due() and main:
                    _save(out, model, opt, sched, st, g, d, cfg)
            if stop.requested:
                reason = "interrupted"
                break
            clock()
            n_done = max(1, st.batch - first)
            terms = {f"train_{k}": v / n_done for k, v in sums.items()}
            stopping = _end_epoch(out, model, sched, st, val, terms, cfg, write=main)
            if st.batch >= n_batches:
                st.epoch, st.batch = st.epoch + 1, 0
                bar.update(1)
            last = st.history[-1]
            bar.set_postfix(loss=f"{last.get('train_total', float('nan')):.4f}",
                            val=f"{last.get('val_loss', float('nan')):.4f}", refresh=False)
            if stopping:
                reason = "early stop"
                break
            if out_of_time:
                reason = "time budget"
                break
        clock()
        if main:
            _save(out, model, opt, sched, st, g, d, cfg)
    bar.close()
    if not main:
        barrier(ctx)
        return out
    metrics = {"stop_reason": reason, "epochs": st.epoch, "steps": st.steps, "elapsed_s": st.elapsed_s,
               "render_s": st.render_s, "best_val_loss": st.best_val, "best_epoch": st.best_epoch,
               "n_train": int(len(tr)), "n_val": int(len(va)), "device": str(device)}
    atomic_write_json(out / "metrics.json", metrics)
    atomic_write_json(out / "history.json", st.history)
    log.info("DFNet training stopped (%s) after %d epochs, %d steps, %.1f s (%.1f s rendering); best val %.5f",
             reason, st.epoch, st.steps, st.elapsed_s, st.render_s, st.best_val)
    barrier(ctx)
    return out
