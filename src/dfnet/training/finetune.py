"""DFNet_dm: semi-supervised fine-tuning of the pose regressor F by direct feature matching (paper 3.1).

For each unlabeled image ``I``: predict ``P = F(I)`` (rotation projected onto SO(3) by SVD), render NeRF-H
at ``P`` in the APR frame with ``I``'s own histogram at 1/4 of the input size per side, upsample
bicubically, and minimise L_dm between the features ``G(I)`` and ``G(render)``. Only F trains (Adam 1e-5,
batch 1 as the paper; BatchNorm frozen: its affine weights do not train and its modules stay in eval
mode); NeRF-H and G (a frozen copy of the DFNet run's model, or of another DFNet run's: ``extractor``)
stay fixed. Gradients reach F through G,
the renderer and the SVD. ``label_weight`` > 0 (not in the paper) adds that multiple of DFNet's pose loss on
one labelled frame of the DFNet run's own training set per unlabeled image, which keeps F on what it learnt.

Protocols (recorded in config.json and every output):

- ``paper``: the unlabeled images are every 5th (7-Scenes) / 2nd (Cambridge) frame of the test split,
  as in the paper and the official code (transductive).
- ``clean``: the unlabeled images come from sequences that are not evaluated: the scene's ``unlabeled``
  split (the synthetic scene's third sequence) or the split named in ``DATA:SPLIT``.

Checkpoint selection never looks at labels: every ``holdout_every``-th unlabeled frame is held out and
``model.pt`` is the model with the lowest mean matching loss on those frames (the DFNet run's own model
counts as step 0, so selection can only keep or improve the unsupervised criterion). With ``holdout_every``
0 nothing is held out and selection scores some of the frames it trains on.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from dfnet.atomic import atomic_write_json
from dfnet.checkpoint import load_checkpoint, save_checkpoint
from dfnet.data.frames import Frames
from dfnet.data.normalization import Normalization
from dfnet.errors import ConfigError, TrainingDiverged
from dfnet.localization.matching import MatchingConfig, check_photometric_weight, check_render_scale
from dfnet.runs import DfnetRun, FinetuneRun, load_run, write_run
from dfnet.schedules import half_cosine, set_lr
from dfnet.training.distributed import DistContext, barrier, init_distributed
from dfnet.training.finetune_config import PRESETS, FinetuneConfig, matching_config, resume_changes
from dfnet.training.finetune_step import LabelledBatch, finetune_step, freeze, freeze_batchnorm, holdout_loss
from dfnet.training.loop import Budget, Loop, start_run
from dfnet.training.unlabeled import UnlabeledSet, labelled_frames, resolve_unlabeled

log = logging.getLogger(__name__)

MAX_SKIPPED = 20
"""Non-finite steps tolerated before the stage stops with :class:`TrainingDiverged`."""


def _check_resume(saved: dict, config: FinetuneConfig, out: Path) -> None:
    before = FinetuneConfig.from_dict(saved)
    diff = resume_changes(before, config)
    if diff:
        raise ConfigError(
            f"{out}: cannot resume with changed options {diff} (saved {[getattr(before, k) for k in diff]})"
        )


@dataclass
class FinetuneState:
    """Everything besides model, optimiser and generator that an exact resume needs (saved flat in checkpoint.pt)."""

    step: int = 0
    epoch: int = 0
    pos: int = 0
    """Next position in ``order``."""
    elapsed: float = 0.0
    """Training time so far (the budget's clock, across resumes), seconds."""
    best: float = math.inf
    best_step: int = -1
    stale: int = 0
    """Selections since the last improvement."""
    history: list = field(default_factory=list)
    order: list[int] | None = None
    """This epoch's frame order (None: not drawn yet)."""
    skipped: int = 0
    """Steps skipped for a non-finite loss or gradient."""

    @staticmethod
    def from_checkpoint(ck: dict) -> FinetuneState:
        return FinetuneState(**{f.name: ck[f.name] for f in dataclasses.fields(FinetuneState) if f.name in ck})


@dataclass
class Finetuning:
    """The objects of one fine-tuning run (built by :func:`_setup`)."""

    out: Path
    config: FinetuneConfig
    ctx: DistContext
    model: nn.Module
    extractor: nn.Module | None
    renderer: Any
    opt: torch.optim.Optimizer
    params: list[Tensor]
    gen: torch.Generator
    mc: MatchingConfig
    frames: Frames
    holdout: Frames
    unlabeled: UnlabeledSet
    labelled: Frames | None = None
    """The DFNet run's labelled training frames (``label_weight`` > 0 only)."""
    state: FinetuneState = field(default_factory=FinetuneState)


def _source_run(dfnet_run: Path, config: FinetuneConfig) -> tuple[DfnetRun | FinetuneRun, FinetuneConfig]:
    """The run to fine-tune, and ``config`` with ``render_scale`` resolved from it when left None."""
    src = load_run(dfnet_run, "dfnet", "finetune")
    if config.render_scale is None:
        scale = (
            float(src.option("render_scale")) if isinstance(src, FinetuneRun) else (src.render_hw[0] / src.input_hw[0])
        )
        config = dataclasses.replace(config, render_scale=scale)
    if config.split_rule is None:
        config = dataclasses.replace(config, split_rule=src.split_rule)
    return src, config


def trainable_models(
    dfnet_run: str | Path, config: FinetuneConfig, device, extractor_run: str | Path | None = None
) -> tuple[nn.Module | None, nn.Module, list[Tensor]]:
    """What fine-tuning a DFNet run trains: the frozen feature extractor G (None for photometric matching;
    ``extractor_run``'s model, by default ``dfnet_run``'s own), the model F (BatchNorm frozen, in train mode)
    and F's trainable parameters."""
    from dfnet.models.dfnet import load_dfnet

    extractor = load_dfnet(extractor_run or dfnet_run, device) if config.matching == "feature" else None
    if extractor is not None:
        freeze(extractor)
    model = load_dfnet(dfnet_run, device)
    model.train()
    freeze_batchnorm(model)
    return extractor, model, [p for p in model.parameters() if p.requires_grad]


def _extractor_run(path: Path | None, src: DfnetRun | FinetuneRun, config: FinetuneConfig) -> Path | None:
    """``--extractor``: a DFNet run taking images of ``src``'s input size, for feature matching only."""
    if path is None:
        return None
    if config.matching != "feature":
        raise ConfigError(f"extractor {path}: a feature extractor needs feature matching, not {config.matching!r}")
    ext = load_run(path, "dfnet", "finetune")
    if ext.input_hw != src.input_hw:
        raise ConfigError(
            f"{ext.file}: the extractor takes {ext.input_hw[0]}x{ext.input_hw[1]} images; "
            f"{src.path} takes {src.input_hw[0]}x{src.input_hw[1]}"
        )
    return ext.path


def _setup(
    src: DfnetRun | FinetuneRun,
    nerf_run: Path,
    unlabeled,
    out: Path,
    config: FinetuneConfig,
    ctx: DistContext,
    extractor_run: Path | None,
) -> Finetuning:
    """The unlabeled frames, the models, optimiser and generator of a fresh run."""
    norm = Normalization.load(src.path / "normalization.json")
    data = resolve_unlabeled(
        unlabeled,
        norm,
        src.input_hw,
        config.protocol,
        config.split_rule,
        config.paper_skip,
        config.holdout_every,
        config.max_holdout,
    )
    from dfnet.models.nerfh import load_nerf

    renderer = load_nerf(nerf_run, ctx.device)
    freeze(renderer)
    labelled = None
    if config.label_weight:
        root = src
        while isinstance(root, FinetuneRun):
            root = root.source
        labelled = labelled_frames(root.path, root.data, norm, src.input_hw).to(ctx.device)
    extractor, model, params = trainable_models(src.path, config, ctx.device, extractor_run)
    opt = torch.optim.Adam(params, lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    return Finetuning(
        out,
        config,
        ctx,
        model,
        extractor,
        renderer,
        opt,
        params,
        gen,
        matching_config(config),
        data.train.to(ctx.device),
        data.holdout.to(ctx.device),
        data,
        labelled,
    )


def _restore(t: Finetuning) -> None:
    ck = load_checkpoint(t.out / "checkpoint.pt", map_location=t.ctx.device)
    _check_resume(ck["config"], t.config, t.out)
    t.model.load_state_dict(ck["model"])
    freeze_batchnorm(t.model)
    t.opt.load_state_dict(ck["optimizer"])
    t.gen.set_state(ck["generator"])
    t.state = FinetuneState.from_checkpoint(ck)
    log.info("%s: resuming at step %d (epoch %d)", t.out, t.state.step, t.state.epoch)


def _write_folder(t: Finetuning, src: DfnetRun | FinetuneRun, nerf_run: Path, extractor_run: Path | None) -> None:
    write_run(
        FinetuneRun(
            path=t.out,
            config=t.config.to_dict(),
            data=src.data,
            nerf=nerf_run.resolve(),
            dfnet_run=src.path.resolve(),
            source=src,
            protocol=t.config.protocol,
            unlabeled=t.unlabeled.describe(),
            input_hw=tuple(t.frames.hw),
            extractor_run=extractor_run.resolve() if extractor_run else None,
        )
    )
    shutil.copyfile(src.path / "normalization.json", t.out / "normalization.json")


def _select(t: Finetuning, step: int) -> None:
    """Score the held-out frames; ``model.pt`` is the best model so far (every rank scores identically)."""
    from dfnet.models.dfnet import model_payload

    st = t.state
    t.model.eval()
    val = holdout_loss(t.model, t.extractor, t.renderer, t.holdout, t.mc)
    t.model.train()
    freeze_batchnorm(t.model)
    st.history.append({"step": step, "epoch": st.epoch, "holdout_loss": val})
    if val < st.best:
        st.best, st.best_step, st.stale = val, step, 0
        if t.ctx.is_main:
            save_checkpoint(
                t.out / "model.pt",
                model_payload(t.model, stage="finetune", step=step, holdout_loss=val, protocol=t.config.protocol),
            )
    else:
        st.stale += 1
    which = "trained-frame" if t.unlabeled.holdout_trained else "held-out"
    log.info("step %d: %s matching loss %.5f (best %.5f at step %d)", step, which, val, st.best, st.best_step)


def _save_state(t: Finetuning) -> None:
    from dfnet.models.dfnet import model_payload

    if t.ctx.is_main:
        save_checkpoint(
            t.out / "checkpoint.pt",
            {
                "model": model_payload(t.model)["model"],
                "optimizer": t.opt.state_dict(),
                "generator": t.gen.get_state(),
                "config": t.config.to_dict(),
                **asdict(t.state),
            },
        )


def _patience_spent(t: Finetuning) -> bool:
    return t.config.patience is not None and t.state.stale >= t.config.patience


def _next_batch(t: Finetuning, loop: Loop) -> Tensor | None:
    """The next frames to train on (a new epoch's order when one ends); None when training ends at an epoch end."""
    st, n = t.state, len(t.frames)
    if st.order is None or st.pos >= n:
        if st.order is not None:
            st.epoch, st.pos = st.epoch + 1, 0
            if t.config.select_every == 0:
                _select(t, st.step)
            if _patience_spent(t) or loop.done(steps=st.step, epochs=st.epoch):
                return None
        st.order = torch.randperm(n, generator=t.gen).tolist()
    idx = torch.tensor(st.order[st.pos : st.pos + t.config.batch_size], device=t.ctx.device)
    st.pos += t.config.batch_size
    return idx


def _train_step(t: Finetuning, loop: Loop, idx: Tensor) -> bool:
    """One step on frames ``idx`` (skipped when non-finite), selection and checkpoint; True when training ends."""
    st = t.state
    if t.config.lr_schedule == "cosine":
        done = st.epoch + (st.pos - t.config.batch_size) / len(t.frames)  # where this batch starts
        set_lr(t.opt, t.config.lr * half_cosine(loop.spent(st.step, done)))
    labelled = None
    if t.labelled is not None:  # drawn from the saved generator, so a resumed run draws the same frames
        draw = torch.randint(len(t.labelled), (len(idx),), generator=t.gen).to(t.ctx.device)
        labelled = LabelledBatch(t.labelled, draw, t.config.label_weight)
    loss = finetune_step(t.model, t.extractor, t.renderer, t.frames, idx, t.mc, t.opt, t.params, t.ctx, labelled)
    st.elapsed = loop.tick(st.step, st.epoch + st.pos / len(t.frames))
    if loss is None:
        log.warning("step %d: non-finite loss or gradient, step skipped", st.step)
        st.skipped += 1
        if st.skipped > MAX_SKIPPED:
            _save_state(t)
            raise TrainingDiverged(f"{t.out}: more than {MAX_SKIPPED} non-finite steps; last good state kept")
        return False
    st.step += 1
    loop.bar.set_postfix(loss=f"{loss:.4f}", best=f"{st.best:.4f}", epoch=st.epoch)
    if t.config.select_every and st.step % t.config.select_every == 0:
        _select(t, st.step)
        if _patience_spent(t):
            return True
    if loop.checkpoint_due():
        _save_state(t)
    return False


def finetune(
    dfnet_run: str | Path,
    nerf_run: str | Path,
    unlabeled: str | Path,
    out: str | Path,
    config: FinetuneConfig | None = None,
    resume: bool = False,
    *,
    force: bool = False,
    device: str | torch.device | None = None,
    progress: bool = False,
    extractor: str | Path | None = None,
) -> Path:
    """Fine-tune a DFNet run into a DFNet_dm run at ``out`` (loadable by ``load_dfnet``). Returns ``out``.

    ``unlabeled`` is ``DATA`` or ``DATA:SPLIT`` (see the protocols in the module docstring). A folder that
    already holds a run is refused unless ``resume`` (continue it exactly) or ``force`` (start afresh).
    ``extractor`` is a DFNet run whose model is G instead of ``dfnet_run``'s (feature matching only; the
    official code's ``pretrain_featurenet_path``), recorded in ``run.json`` as ``extractor_run``.
    """
    nerf_run, out, config = Path(nerf_run), Path(out), config or FinetuneConfig()
    if config.batch_size < 1 or (config.holdout_every != 0 and config.holdout_every < 2):
        raise ConfigError("batch_size must be >= 1 and holdout_every 0 (nothing held out) or >= 2")
    check_render_scale(config.render_scale)
    check_photometric_weight(config.photometric_weight, config.matching)
    if config.label_weight < 0:
        raise ConfigError(f"label_weight weighs the pose loss of labelled frames, >= 0: {config.label_weight}")
    budget = Budget(epochs=config.epochs, minutes=config.minutes, clock=config.budget_clock)
    ctx = init_distributed(str(device) if device is not None else None)
    src, config = _source_run(Path(dfnet_run), config)
    extractor_run = _extractor_run(None if extractor is None else Path(extractor), src, config)
    resuming = start_run(out, resume, force, "finetune")
    t = _setup(src, nerf_run, unlabeled, out, config, ctx, extractor_run)
    if resuming:
        _restore(t)
    if ctx.is_main:
        _write_folder(t, src, nerf_run, extractor_run)
    if not resuming:
        _select(t, 0)
    with Loop(
        budget,
        ctx,
        elapsed=t.state.elapsed,
        checkpoint_seconds=config.checkpoint_seconds,
        progress=progress,
        desc="finetune",
    ) as loop:
        while not loop.done(steps=t.state.step, epochs=t.state.epoch):
            idx = _next_batch(t, loop)
            if idx is None or _train_step(t, loop, idx):
                break
    if not t.state.history or t.state.history[-1]["step"] != t.state.step:
        _select(t, t.state.step)
    _save_state(t)
    if ctx.is_main:
        _write_metrics(t, stop_requested=loop.stopped)
    barrier(ctx)
    return out


def _write_metrics(t: Finetuning, stop_requested: bool) -> None:
    c, st = t.config, t.state
    atomic_write_json(
        t.out / "metrics.json",
        {
            "stage": "finetune",
            "protocol": c.protocol,
            "matching": c.matching,
            "cosine": c.cosine,
            "levels": list(c.levels),
            "steps": st.step,
            "epochs": st.epoch,
            "train_seconds": round(st.elapsed, 2),
            "best_step": st.best_step,
            "best_holdout_loss": st.best,
            "initial_holdout_loss": st.history[0]["holdout_loss"],
            "history": st.history,
            "unlabeled": t.unlabeled.describe(),
            "stopped_early": stop_requested,
        },
    )


__all__ = [
    "PRESETS",
    "FinetuneConfig",
    "FinetuneState",
    "finetune",
    "matching_config",
    "trainable_models",
]
