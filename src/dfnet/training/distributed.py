"""torch.distributed for the training stages: one process per GPU (or CPU worker) under ``torchrun``.

Launch ``torchrun --nproc_per_node=N -m dfnet ...`` (or ``torchrun ... $(which dfnet) ...``); the backend is
NCCL on CUDA and gloo on CPU. Each stage draws its *global* batch from one generator seeded the same on every
rank and keeps its rank's contiguous slice, so an N-process run at global batch B follows the same
trajectory as a 1-process run at batch B up to floating-point noise:

- DDP averages gradients of each rank's *mean* loss; with equal slices that equals the global mean.
- Losses that couple samples across the batch (triplet mining) are computed on features gathered from
  every rank with :func:`all_gather_cat` (autograd-aware), identically on each rank; DDP's averaging then
  gives exactly the single-process gradient.
- BatchNorm statistics are synchronised (:func:`sync_batchnorm`), on CPU too.

- Models whose loss is not computed by ``forward`` (NeRF fields' ``render`` + ``loss``, DFNet's
  ``predict_pose``) average gradients with :func:`average_gradients` after ``backward()`` instead of DDP.
- Random per-sample noise (NeRF-H's sample jitter) is drawn per shard from (seed, step, shard), so the
  1-process run with the same number of shards is the reference (``NerfTrainConfig.jitter_shards``).
- Decisions that depend on a clock or a signal (time budgets, SIGTERM) are agreed on every step
  (:func:`any_rank`, :func:`all_reduce_sum`), so no rank leaves the loop alone.

Only rank 0 logs, shows progress bars and writes checkpoints (:attr:`DistContext.is_main`).
``tests/training/test_ddp_stages.py`` compares 2-process and 1-process runs of the stages (the measured
differences are in docs/benchmarks.md, "Measurements behind the defaults").
"""

from __future__ import annotations

import atexit
import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import Tensor, nn

from dfnet.device import pick_device


@dataclass(frozen=True)
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    def shard(self, n: int) -> slice:
        """This rank's contiguous slice of a global batch of ``n`` items (``n`` must divide evenly)."""
        if n % self.world_size:
            raise ValueError(f"global batch {n} does not split evenly over {self.world_size} processes")
        k = n // self.world_size
        return slice(self.rank * k, (self.rank + 1) * k)


def init_distributed(device: str | None = None) -> DistContext:
    """Join the process group when launched by torchrun (``WORLD_SIZE`` > 1), else a single-process context."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistContext(device=pick_device(device))
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    dev = pick_device(device)
    if dev.type == "cuda":
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
        atexit.register(_destroy)
    if rank != 0:  # rank-0-only logging for every stage: the other ranks report warnings and errors only
        logging.getLogger("dfnet").setLevel(logging.WARNING)
    return DistContext(rank=rank, world_size=world, local_rank=local, device=dev)


def wrap_model(model: nn.Module, ctx: DistContext) -> nn.Module:
    """DistributedDataParallel around ``model`` when running distributed, else ``model`` itself."""
    if not ctx.enabled:
        return model
    ids = [ctx.device.index] if ctx.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def all_gather_cat(x: Tensor, ctx: DistContext) -> Tensor:
    """Concatenate every rank's ``x`` along dim 0 (rank order), with gradients flowing back to each rank."""
    if not ctx.enabled:
        return x
    import warnings

    from torch.distributed.nn.functional import all_gather

    with warnings.catch_warnings():  # deprecated in favour of a functional-collectives API without gloo autograd
        warnings.simplefilter("ignore", FutureWarning)
        return torch.cat(all_gather(x), dim=0)


def average_gradients(params: Iterable[nn.Parameter], ctx: DistContext) -> None:
    """Replace each parameter's ``.grad`` by its mean over ranks (one all-reduce per dtype), in place.

    The exact DDP equivalent for models whose loss is computed through methods other than ``forward``
    (NeRF fields: ``render`` + ``loss``). Parameters without a gradient are skipped; the set of such
    parameters must be the same on every rank (it is when it follows from the model's structure).
    """
    if not ctx.enabled:
        return
    by_dtype: dict[torch.dtype, list[Tensor]] = {}
    for p in params:
        if p.grad is not None:
            by_dtype.setdefault(p.grad.dtype, []).append(p.grad)
    for grads in by_dtype.values():
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat /= ctx.world_size
        offset = 0
        for g in grads:
            g.copy_(flat[offset : offset + g.numel()].view_as(g))
            offset += g.numel()


def all_reduce_sum(x: Tensor, ctx: DistContext) -> Tensor:
    """Sum of ``x`` over ranks (no gradient); every rank receives the same values."""
    if not ctx.enabled:
        return x
    y = x.detach().clone()
    dist.all_reduce(y)
    return y


def any_rank(flags: list[bool], ctx: DistContext) -> list[bool]:
    """Each flag true on any rank (e.g. stop requests, time budgets), so every rank takes the same branch."""
    if not ctx.enabled:
        return list(flags)
    t = torch.tensor([float(f) for f in flags], device=ctx.device)
    dist.all_reduce(t)
    return [bool(v > 0) for v in t.tolist()]


def all_reduce_mean(x: Tensor, ctx: DistContext) -> Tensor:
    """Mean of ``x`` over ranks (no gradient), e.g. for logging or validation metrics."""
    if not ctx.enabled:
        return x
    y = x.detach().clone()
    dist.all_reduce(y)
    return y / ctx.world_size


class _SyncBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics are reduced over all ranks (works on gloo/CPU too)."""

    def forward(self, x: Tensor) -> Tensor:
        if not (self.training and dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce

        c = x.shape[1]
        count = torch.tensor([x.numel() / c], dtype=x.dtype, device=x.device)
        stats = all_reduce(torch.cat([x.sum((0, 2, 3)), count]))
        n = stats[-1]
        mean = stats[:c] / n
        centred = x - mean[None, :, None, None]  # two passes: E[x^2] - E[x]^2 loses digits in float32
        var = all_reduce((centred * centred).sum((0, 2, 3))) / n
        with torch.no_grad():
            if self.track_running_stats and self.running_mean is not None:
                m = self.momentum if self.momentum is not None else 0.1
                self.running_mean.mul_(1 - m).add_(m * mean.detach())
                self.running_var.mul_(1 - m).add_(m * var.detach() * n / (n - 1))
                self.num_batches_tracked += 1
        y = centred / torch.sqrt(var[None, :, None, None] + self.eps)
        if self.affine:
            y = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return y


def sync_batchnorm(model: nn.Module, ctx: DistContext) -> nn.Module:
    """Synchronise every BatchNorm2d's statistics across ranks (torch's SyncBatchNorm on CUDA)."""
    if not ctx.enabled:
        return model
    if ctx.device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(model)
    for name, child in model.named_children():
        if isinstance(child, nn.BatchNorm2d) and not isinstance(child, _SyncBatchNorm2d):
            new = _SyncBatchNorm2d(
                child.num_features, child.eps, child.momentum, child.affine, child.track_running_stats
            ).to(next(child.buffers()).device)
            new.load_state_dict(child.state_dict())
            setattr(model, name, new)
        else:
            sync_batchnorm(child, ctx)
    return model


def barrier(ctx: DistContext) -> None:
    if ctx.enabled:
        dist.barrier()


def cleanup(ctx: DistContext) -> None:
    if ctx.enabled:
        _destroy()


def _destroy() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
