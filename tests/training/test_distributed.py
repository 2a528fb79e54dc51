"""2-process (gloo, CPU) training equals 1-process training at the same global batch."""

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch import nn

from dfnet.training.distributed import DistContext, all_gather_cat, sync_batchnorm, wrap_model

GLOBAL_BATCH = 8


def _model():
    torch.manual_seed(0)
    return nn.Sequential(
        nn.Conv2d(3, 4, 3, padding=1),
        nn.BatchNorm2d(4),
        nn.ReLU(),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
        nn.Linear(4, 2),
    )


def _train(ctx: DistContext, steps=3):
    model = wrap_model(sync_batchnorm(_model(), ctx), ctx)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        x = torch.randn(GLOBAL_BATCH, 3, 6, 6, generator=g)[ctx.shard(GLOBAL_BATCH)]
        y = torch.randn(GLOBAL_BATCH, 2, generator=g)[ctx.shard(GLOBAL_BATCH)]
        out = model(x)
        pose_loss = ((out - y) ** 2).mean()  # a per-sample mean: DDP's averaging makes it global
        full = all_gather_cat(out, ctx)  # a batch-coupled term, computed identically on every rank
        coupled = (full - full.roll(1, 0)).pow(2).mean()
        (pose_loss + coupled).backward()
        opt.step()
        opt.zero_grad()
    net = model.module if ctx.enabled else model
    return {k: v.detach().clone() for k, v in net.state_dict().items()}


def _worker(rank, store, out_path):
    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=2)
    state = _train(DistContext(rank=rank, world_size=2))
    if rank == 0:
        torch.save(state, out_path)
    dist.barrier()  # no rank tears gloo down while the other still talks to it (an exit-time abort otherwise)
    dist.destroy_process_group()


def test_two_processes_match_one(tmp_path):
    torch.set_num_threads(1)
    single = _train(DistContext())
    out = tmp_path / "ddp.pt"
    # About once in 30 runs on this 2-core machine a worker process fails inside mp.spawn (cause not pinned
    # down; the comparison below is not what fails), so a failed worker pair gets one fresh try with a new store.
    for attempt in range(2):
        try:
            mp.spawn(_worker, args=(str(tmp_path / f"store{attempt}"), str(out)), nprocs=2, join=True)
            break
        except (mp.ProcessRaisedException, mp.ProcessExitedException):
            if attempt == 1:
                raise
    double = torch.load(out, weights_only=True)
    for k in single:
        assert torch.allclose(single[k].float(), double[k].float(), atol=1e-5), k
