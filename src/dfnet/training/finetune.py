"""DFNet_dm: semi-supervised fine-tuning of the pose regressor F by direct feature matching (paper 3.1).

For each unlabeled image ``I``: predict ``P = F(I)`` (rotation projected onto SO(3) by SVD), render NeRF-H
at ``P`` in the APR frame with ``I``'s own histogram at 1/4 of the input size per side, upsample
bicubically, and minimise L_dm between the features ``G(I)`` and ``G(render)``. Only F trains (Adam 1e-5,
batch 1 as the paper; BatchNorm frozen: its affine weights do not train and its modules stay in eval
mode); NeRF-H and G (a frozen copy of the DFNet run's model) stay fixed. Gradients reach F through G,
the renderer and the SVD.

Protocols (recorded in config.json and every output):

- ``paper``: the unlabeled images are every 5th (7-Scenes) / 2nd (Cambridge) frame of the test split,
  as in the paper and the official code (transductive).
- ``clean``: the unlabeled images come from sequences that are not evaluated: the scene's ``unlabeled``
  split (the synthetic scene's third sequence) or the split named in ``DATA:SPLIT``.

Checkpoint selection never looks at labels: every ``holdout_every``-th unlabeled frame is held out and
``model.pt`` is the model with the lowest mean matching loss on those frames (the DFNet run's own model
counts as step 0, so selection can only keep or improve the unsupervised criterion).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
import time
from dataclasses import asdict
from pathlib import Path

import torch
from torch import Tensor, nn

from dfnet.checkpoint import load_checkpoint, save_checkpoint
from dfnet.data.frames import Frames
from dfnet.data.normalization import Normalization
from dfnet.errors import ConfigError, TrainingDiverged
from dfnet.geometry import matrix_from_pose12
from dfnet.localization.matching import MatchingConfig, matching_loss, render_for_matching
from dfnet.localization.refine import orthonormal_pose
from dfnet.training.distributed import DistContext, all_reduce_sum, any_rank, barrier, init_distributed
from dfnet.training.finetune_config import PRESETS, FinetuneConfig, matching_config
from dfnet.training.runstate import Every, StopRequest, read_run_config, write_run_config
from dfnet.training.unlabeled import UnlabeledSet, resolve_unlabeled

log = logging.getLogger(__name__)

def freeze_batchnorm(model: nn.Module) -> list[nn.Module]:
    """Freeze every BatchNorm of ``model``: affine weights stop training, modules go to eval mode.

    Call again after any ``model.train()`` (it resets the modules' mode). Returns the BN modules.
    """
    bns = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    for m in bns:
        m.eval()
        for p in m.parameters(recurse=False):
            p.requires_grad_(False)
    return bns


def freeze(obj) -> None:
    """No gradients and eval mode for a module, or for every module attribute of a wrapper object."""
    modules = [obj] if isinstance(obj, nn.Module) else [v for v in vars(obj).values() if isinstance(v, nn.Module)]
    for m in modules:
        m.eval()
        m.requires_grad_(False)


def predicted_pose(model, images: Tensor) -> Tensor:
    """F's pose with the rotation projected onto SO(3). (B, 3, H, W) -> (B, 3, 4), APR frame."""
    pred = model.predict_pose(images) if hasattr(model, "predict_pose") else model(images, ()).pose
    return orthonormal_pose(matrix_from_pose12(pred))


def batch_loss(model, extractor, renderer, frames: Frames, idx: Tensor, mc: MatchingConfig) -> Tensor:
    """Per-image matching loss of F's predictions on frames ``idx``. -> (b,)."""
    images = frames.images[idx]
    pose = predicted_pose(model, images)
    rendered = render_for_matching(renderer.render, pose, frames.intrinsics[idx], frames.hw,
                                   frames.histograms[idx], mc.render_scale, mc.clamp)
    return matching_loss(extractor, images, rendered, mc)


def _distributed_loss_and_grads(model, extractor, renderer, frames: Frames, idx: Tensor, mc: MatchingConfig,
                                 params: list[Tensor], ctx: DistContext) -> tuple[Tensor, list[Tensor | None]]:
    """The global batch's mean loss and its gradients, this rank computing its (possibly uneven or empty)
    part of ``idx``: per-rank sums over the global count, summed over ranks."""
    part = torch.tensor_split(idx, ctx.world_size)[ctx.rank]
    raw: list[Tensor | None] = [None] * len(params)
    loss = torch.zeros((), device=idx.device)
    if len(part):
        loss = batch_loss(model, extractor, renderer, frames, part, mc).sum() / len(idx)
        raw = list(torch.autograd.grad(loss, params, allow_unused=True))
    used = torch.tensor([float(g is not None) for g in raw], device=idx.device)
    grads = [torch.zeros_like(p) if g is None else g for p, g in zip(params, raw, strict=True)]
    flat = all_reduce_sum(torch.cat([loss.detach().reshape(1), used, *(g.reshape(-1) for g in grads)]), ctx)
    out, offset = [], 1 + len(params)
    for i, p in enumerate(params):  # a parameter no rank used keeps None (Adam skips it, as in one process)
        out.append(flat[offset:offset + p.numel()].view_as(p) if flat[1 + i] > 0 else None)
        offset += p.numel()
    return flat[0], out


def finetune_step(model, extractor, renderer, frames: Frames, idx: Tensor, mc: MatchingConfig,
                  opt: torch.optim.Optimizer, params: list[Tensor], ctx: DistContext | None = None) -> float | None:
    """One Adam step of F on the mean matching loss of frames ``idx``; None (no step) when non-finite.

    Gradients are taken for ``params`` only, so neither the renderer nor the extractor accumulates any.
    Distributed (``ctx``): ``idx`` is the global batch; each rank renders its part and the gradient sums
    are reduced, so every rank takes the same step (or skips it).
    """
    if ctx is not None and ctx.enabled:
        loss, grads = _distributed_loss_and_grads(model, extractor, renderer, frames, idx, mc, params, ctx)
    else:
        loss = batch_loss(model, extractor, renderer, frames, idx, mc).mean()
        grads = torch.autograd.grad(loss, params, allow_unused=True)
    if not torch.isfinite(loss) or any(g is not None and not torch.isfinite(g).all() for g in grads):
        return None
    for p, g in zip(params, grads, strict=True):
        p.grad = g
    opt.step()
    return float(loss.detach())


@torch.no_grad()
def holdout_loss(model, extractor, renderer, frames: Frames, mc: MatchingConfig, batch: int = 4) -> float:
    """Mean matching loss of F's predictions over ``frames`` (the selection criterion; no labels)."""
    losses = []
    for start in range(0, len(frames), batch):
        idx = torch.arange(start, min(start + batch, len(frames)), device=frames.images.device)
        losses.append(batch_loss(model, extractor, renderer, frames, idx, mc))
    return float(torch.cat(losses).mean())


def dfnet_input_hw(run: Path, cfg: dict) -> tuple[int, int]:
    """(H, W) of the images a DFNet (or DFNet_dm) run was trained on, from its config.json."""
    for d in (cfg, cfg.get("config", {})):
        for key in ("input_hw", "image_hw", "size_hw", "hw"):
            if isinstance(d.get(key), list | tuple) and len(d[key]) == 2:
                return int(d[key][0]), int(d[key][1])
    raise ConfigError(f"{run}/config.json: no input image size (expected 'input_hw': [H, W])")


def _budget_done(config: FinetuneConfig, epoch: int, elapsed: float) -> bool:
    if config.epochs is not None and epoch >= config.epochs:
        return True
    return config.minutes is not None and elapsed >= config.minutes * 60.0


def _check_resume(saved: dict, config: FinetuneConfig, out: Path) -> None:
    fixed = ("matching", "cosine", "levels", "render_scale", "protocol", "paper_skip", "lr", "batch_size",
             "holdout_every", "max_holdout", "seed")
    now = asdict(config)
    diff = [k for k in fixed if k in saved and json_norm(saved[k]) != json_norm(now[k])]
    if diff:
        raise ConfigError(f"{out}: cannot resume with changed options {diff} (saved {[saved[k] for k in diff]})")


def json_norm(v):
    return list(v) if isinstance(v, tuple | list) else v


def finetune(
    dfnet_run: str | Path,
    nerf_run: str | Path,
    unlabeled: str | Path,
    out: str | Path,
    config: FinetuneConfig | None = None,
    resume: bool = False,
    *,
    device: str | torch.device | None = None,
    progress: bool = False,
) -> Path:
    """Fine-tune a DFNet run into a DFNet_dm run at ``out`` (loadable by ``load_dfnet``). Returns ``out``.

    ``unlabeled`` is ``DATA`` or ``DATA:SPLIT`` (see the protocols in the module docstring).
    """
    from dfnet.models.dfnet import load_dfnet, model_payload
    from dfnet.models.nerfh import load_nerf

    dfnet_run, nerf_run, out = Path(dfnet_run), Path(nerf_run), Path(out)
    config = config or FinetuneConfig()
    if config.batch_size < 1 or config.holdout_every < 2:
        raise ConfigError("batch_size must be >= 1 and holdout_every >= 2")
    if config.epochs is None and config.minutes is None:
        raise ConfigError("give a budget: epochs or minutes")
    ctx = init_distributed(str(device) if device is not None else None)
    dev, main = ctx.device, ctx.is_main
    dfnet_cfg = read_run_config(dfnet_run)
    if dfnet_cfg.get("stage") not in ("dfnet", "finetune"):
        raise ConfigError(f"{dfnet_run}: expected a DFNet run, found a {dfnet_cfg.get('stage')!r} run")
    if resume and not (out / "checkpoint.pt").is_file():
        raise ConfigError(f"{out}: nothing to resume (no checkpoint.pt)")
    if not resume and (out / "model.pt").exists():
        raise ConfigError(f"{out}: already holds a run; pass resume=True (--resume) or choose another folder")

    hw = dfnet_input_hw(dfnet_run, dfnet_cfg)
    if config.render_scale is None:
        render_hw = dfnet_cfg.get("config", {}).get("render_hw")
        config = dataclasses.replace(config, render_scale=float(render_hw[0]) / hw[0] if render_hw else 0.25)
    norm = Normalization.load(dfnet_run / "normalization.json")
    data: UnlabeledSet = resolve_unlabeled(unlabeled, norm, hw, config.protocol, config.paper_skip,
                                           config.holdout_every, config.max_holdout)
    train_f, hold_f = data.train.to(dev), data.holdout.to(dev)
    mc = matching_config(config)

    renderer = load_nerf(nerf_run, dev)
    freeze(renderer)
    extractor = load_dfnet(dfnet_run, dev) if config.matching == "feature" else None
    if extractor is not None:
        freeze(extractor)
    model = load_dfnet(dfnet_run, dev)
    model.train()
    freeze_batchnorm(model)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)

    state = {"step": 0, "epoch": 0, "pos": 0, "elapsed": 0.0, "best": math.inf, "best_step": -1, "stale": 0,
             "history": [], "order": None, "skipped": 0}
    if resume:
        ck = load_checkpoint(out / "checkpoint.pt", map_location=dev)
        _check_resume(ck["config"], config, out)
        model.load_state_dict(ck["model"])
        freeze_batchnorm(model)
        opt.load_state_dict(ck["optimizer"])
        gen.set_state(ck["generator"])
        state.update({k: ck[k] for k in state if k in ck})
        log.info("%s: resuming at step %d (epoch %d)", out, state["step"], state["epoch"])
    extra = {"data": dfnet_cfg.get("data"), "protocol": config.protocol, "dfnet_run": str(dfnet_run.resolve()),
             "nerf_run": str(nerf_run.resolve()), "nerf": str(nerf_run.resolve()), "unlabeled": data.describe(),
             "dfnet": dfnet_cfg, "input_hw": list(train_f.hw)}
    if main:
        out.mkdir(parents=True, exist_ok=True)
        write_run_config(out, "finetune", asdict(config), **extra)
        shutil.copyfile(dfnet_run / "normalization.json", out / "normalization.json")

    def select(step: int) -> None:
        model.eval()
        val = holdout_loss(model, extractor, renderer, hold_f, mc)
        model.train()
        freeze_batchnorm(model)
        state["history"].append({"step": step, "epoch": state["epoch"], "holdout_loss": val})
        if val < state["best"]:
            state.update(best=val, best_step=step, stale=0)
            if main:  # every rank scores the held-out frames identically; rank 0 writes
                save_checkpoint(out / "model.pt", model_payload(model, stage="finetune", step=step,
                                                            holdout_loss=val, protocol=config.protocol))
        else:
            state["stale"] += 1
        log.info("step %d: held-out matching loss %.5f (best %.5f at step %d)", step, val, state["best"],
                 state["best_step"])

    def save_state() -> None:
        if not main:
            return
        save_checkpoint(out / "checkpoint.pt", {
            "model": model_payload(model)["model"], "optimizer": opt.state_dict(), "generator": gen.get_state(),
            "config": asdict(config), **{k: state[k] for k in state},
        })

    if not resume:
        select(0)
    n = len(train_f)
    ckpt_timer = Every(config.checkpoint_seconds)
    bar = _progress_bar(progress and main, config, state)
    now = time.process_time if config.budget_clock == "process" else time.monotonic
    t_start, elapsed0 = now(), state["elapsed"]
    with StopRequest() as stop:
        while not _budget_done(config, state["epoch"], state["elapsed"]) and not stop.requested:
            if state["order"] is None or state["pos"] >= n:
                if state["order"] is not None:
                    state["epoch"] += 1
                    state["pos"] = 0
                    if config.select_every == 0:
                        select(state["step"])
                    if (config.patience is not None and state["stale"] >= config.patience) or _budget_done(
                            config, state["epoch"], state["elapsed"]):
                        break
                state["order"] = torch.randperm(n, generator=gen).tolist()
            idx = torch.tensor(state["order"][state["pos"]:state["pos"] + config.batch_size], device=dev)
            state["pos"] += config.batch_size
            loss = finetune_step(model, extractor, renderer, train_f, idx, mc, opt, params, ctx)
            state["elapsed"] = elapsed0 + now() - t_start
            if ctx.enabled:  # one clock and one stop decision for every rank
                state["elapsed"] = float(all_reduce_sum(torch.tensor([state["elapsed"]], device=dev), ctx)[0]) / (
                    ctx.world_size)
                stop.requested = any_rank([stop.requested], ctx)[0]
            if loss is None:
                log.warning("step %d: non-finite loss or gradient, step skipped", state["step"])
                state["skipped"] += 1
                if state["skipped"] > 20:
                    save_state()
                    raise TrainingDiverged(f"{out}: more than 20 non-finite steps; last good state kept")
                continue
            state["step"] += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{loss:.4f}", best=f"{state['best']:.4f}", epoch=state["epoch"])
            if config.select_every and state["step"] % config.select_every == 0:
                select(state["step"])
                if config.patience is not None and state["stale"] >= config.patience:
                    break
            if ckpt_timer.due():
                save_state()
    if bar is not None:
        bar.close()
    if not state["history"] or state["history"][-1]["step"] != state["step"]:
        select(state["step"])
    save_state()
    if main:
        _write_metrics(out, config, state, data, stop_requested=stop.requested)
    barrier(ctx)
    return out


def _progress_bar(progress: bool, config: FinetuneConfig, state: dict):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(desc="finetune", unit="step", initial=state["step"], dynamic_ncols=True)


def _write_metrics(out: Path, config: FinetuneConfig, state: dict, data: UnlabeledSet, stop_requested: bool):
    from dfnet.atomic import atomic_write_json

    atomic_write_json(out / "metrics.json", {
        "stage": "finetune", "protocol": config.protocol, "matching": config.matching, "cosine": config.cosine,
        "levels": list(config.levels), "steps": state["step"], "epochs": state["epoch"],
        "train_seconds": round(state["elapsed"], 2), "best_step": state["best_step"],
        "best_holdout_loss": state["best"], "initial_holdout_loss": state["history"][0]["holdout_loss"],
        "history": state["history"], "unlabeled": data.describe(), "stopped_early": stop_requested,
    })


__all__ = ["PRESETS", "FinetuneConfig", "finetune", "freeze_batchnorm", "matching_config"]
