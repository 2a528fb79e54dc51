"""Image retrieval baseline: the pose of the nearest training image by a global descriptor.

The field's sanity check for absolute pose regression (Sattler et al., CVPR 2019): an APR that does no
better than retrieving the most similar training image has learnt an interpolation of training poses.
Descriptor: the last VGG16 block (pool5) of the network, global-average-pooled and L2-normalised, from
ImageNet weights (``descriptor='imagenet'``) or from a DFNet run's own backbone (``descriptor='run'``).

Run folder (``dfnet retrieval DATA --out RUN``): ``config.json`` (stage 'retrieval', written through
:func:`dfnet.runs.write_run`), ``bank.pt`` (training descriptors, names and raw camera-to-world poses),
then ``dfnet eval`` / ``dfnet export-poses`` / ``dfnet report`` read it like any other run.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from dfnet.checkpoint import load_checkpoint, save_checkpoint
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.data.splits import apply_split_rule
from dfnet.errors import ConfigError
from dfnet.models.dfnet import DFNet, DFNetArch, build_dfnet, load_dfnet
from dfnet.models.dfnet.backbones import imagenet_normalize

Descriptor = Literal["imagenet", "run"]


@dataclass(frozen=True)
class RetrievalConfig:
    """Options of ``dfnet retrieval``."""

    descriptor: Descriptor = "imagenet"
    """'imagenet': pooled ImageNet VGG16 features; 'run': the backbone of the DFNet run ``dfnet_run``."""
    weights: str = "imagenet"
    """ImageNet weights for 'imagenet': 'imagenet' (torchvision's cache) or a local file (``dfnet weights``)."""
    dfnet_run: str | None = None
    """The DFNet (or DFNet_dm) run whose backbone describes the images, for 'run'."""
    input_hw: tuple[int, int] = (120, 160)
    """Image size the descriptor is computed at (a 'run' descriptor uses the run's own)."""
    split_rule: str = "files"
    """How the dataset is split into train (the database) and test (:mod:`dfnet.data.splits`)."""
    batch: int = 16
    """Images per forward pass."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> RetrievalConfig:
        names = {f.name for f in dataclasses.fields(RetrievalConfig)}
        vals = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
        return RetrievalConfig(**vals)


@torch.no_grad()
def global_descriptors(model: DFNet, images: Tensor, batch: int = 16) -> Tensor:
    """Pooled last-block features, L2-normalised. Shape: (n, 3, H, W) in [0, 1] -> (n, C_last)."""
    model.eval()
    out = []
    for i in range(0, len(images), batch):
        _, last = model.backbone(imagenet_normalize(images[i : i + batch]), (), run_to_end=True)
        out.append(F.normalize(torch.flatten(F.adaptive_avg_pool2d(last, 1), 1), dim=1))
    return torch.cat(out)


def nearest(query: Tensor, database: Tensor) -> Tensor:
    """Index of the most similar (cosine) database descriptor for every query. Shape: (n, C), (m, C) -> (n,)."""
    return (query @ database.T).argmax(dim=1)


def _model(cfg: RetrievalConfig, device) -> tuple[DFNet, tuple[int, int]]:
    if cfg.descriptor == "run":
        if cfg.dfnet_run is None:
            raise ConfigError("descriptor 'run' needs a DFNet run (--dfnet-run)")
        from dfnet.runs import load_run

        return load_dfnet(cfg.dfnet_run, device), load_run(cfg.dfnet_run, "dfnet", "finetune").input_hw
    with torch.random.fork_rng(devices=[]):  # 'random' weights: the same network at build and at query time
        torch.manual_seed(0)
        model = build_dfnet(DFNetArch("vgg16", 1.0), cfg.weights)
    return model.to(device), tuple(cfg.input_hw)


def build_retrieval(
    data: str | Path, out: str | Path, cfg: RetrievalConfig = RetrievalConfig(), *, device: str | torch.device = "cpu"
) -> Path:
    """Describe the training images of ``data`` and save the database in run folder ``out``."""
    from dfnet.runs import RetrievalRun, write_run

    out = Path(out)
    model, hw = _model(cfg, device)
    scene = apply_split_rule(load_scene(data), cfg.split_rule)
    frames = load_frames(scene, "train", hw)
    t0 = time.process_time()
    desc = global_descriptors(model, frames.images.to(device), cfg.batch).cpu()
    write_run(RetrievalRun(path=out, config={**cfg.to_dict(), "input_hw": list(hw)}, data=Path(data).resolve()))
    save_checkpoint(
        out / "bank.pt",
        {
            "descriptors": desc,
            "names": list(frames.names),
            "world_from_cam_raw": torch.from_numpy(scene.world_from_cam_raw[frames.indices]),
            "cpu_s": time.process_time() - t0,
        },
    )
    return out


def predict_retrieval(
    run: str | Path, split: str = "test", *, device: str | torch.device = "cpu", split_rule: str | None = None
):
    """:class:`dfnet.evaluation.predictions.Predictions` of ``split``: each frame gets its nearest training pose."""
    from dfnet.evaluation.predictions import Predictions
    from dfnet.runs import load_run

    info = load_run(run, "retrieval")
    cfg = RetrievalConfig.from_dict(dict(info.config))
    bank = load_checkpoint(Path(run) / "bank.pt")
    model, hw = _model(cfg, device)
    scene = apply_split_rule(load_scene(info.data), split_rule or cfg.split_rule)
    frames = load_frames(scene, split, hw)
    t0 = time.perf_counter()
    idx = nearest(global_descriptors(model, frames.images.to(device), cfg.batch).cpu(), bank["descriptors"])
    seconds = time.perf_counter() - t0
    pred = bank["world_from_cam_raw"][idx].numpy().astype(np.float64)
    gt = np.asarray(scene.world_from_cam_raw[frames.indices], dtype=np.float64)
    return Predictions(
        names=frames.names,
        world_from_cam=pred,
        gt=gt,
        ms_per_image=1000.0 * seconds / len(frames),
        outdoor=scene.outdoor,
    )
