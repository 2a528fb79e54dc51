"""Localize query images with a DFNet or DFNet_dm run, optionally refining each pose by direct matching.

:class:`RunLocalizer` loads a run once (the DFNet, its normalisation, its input size, and lazily the
NeRF-H it was trained with) and offers ``predict`` (poses in the APR frame, optionally refined) and
``refine`` (what ``dfnet eval --refine N`` calls). :func:`localize_images` is ``dfnet localize``: image
files in, :class:`Localization` results out, poses in the dataset's metric frame.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from dfnet.data.images import image_size, load_image, luma_histogram, scale_intrinsics
from dfnet.data.normalization import Normalization
from dfnet.device import pick_device
from dfnet.errors import ConfigError
from dfnet.geometry import quaternion_from_matrix
from dfnet.localization.refine import (
    RefineConfig,
    RefineResult,
    extractor_for_run,
    orthonormal_pose,
    refine_config_for_run,
    refine_poses,
)
from dfnet.runs import load_run

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Localization:
    """One localized image."""

    name: str
    world_from_cam: np.ndarray
    """(3, 4) camera-to-world in the dataset's metric (raw) frame, OpenCV camera axes, rotation orthonormal."""
    loss: float | None
    """Matching loss at the returned pose (lower: better match; None without a NeRF-H)."""
    initial_loss: float | None
    """Matching loss at the network's prediction."""
    ms: float
    """Milliseconds spent on this image (prediction and refinement; loading excluded)."""
    refine_steps: int

    def tum(self) -> tuple[list[float], list[float]]:
        """(translation tx ty tz, quaternion qx qy qz qw), TUM order (scalar last)."""
        q = quaternion_from_matrix(torch.as_tensor(self.world_from_cam[:, :3], dtype=torch.float64)).tolist()
        return self.world_from_cam[:, 3].tolist(), [q[1], q[2], q[3], q[0]]

    def to_dict(self) -> dict:
        t, q = self.tum()
        return {
            "name": self.name,
            "world_from_cam": self.world_from_cam.reshape(-1).tolist(),
            "translation": t,
            "quaternion_xyzw": q,
            "loss": self.loss,
            "initial_loss": self.initial_loss,
            "ms": round(self.ms, 2),
            "refine_steps": self.refine_steps,
        }


class RunLocalizer:
    """A DFNet / DFNet_dm run loaded for inference (see the module docstring)."""

    def __init__(
        self,
        run: str | Path,
        device: str | torch.device | None = None,
        nerf_run: str | Path | None = None,
        refine_config: RefineConfig | None = None,
    ):
        from dfnet.models.dfnet import load_dfnet

        self.run = Path(run)
        self.info = load_run(self.run, "dfnet", "finetune")
        """The run's record (:class:`dfnet.runs.DfnetRun` or :class:`dfnet.runs.FinetuneRun`)."""
        self.device = pick_device(str(device) if device is not None else None)
        self.hw = self.info.input_hw
        self.normalization = Normalization.load(self.run / "normalization.json")
        self.model = load_dfnet(self.run, self.device)
        self.model.requires_grad_(False)
        self.extractor = extractor_for_run(self.info, self.model, self.device)
        """G of feature refinement (:func:`dfnet.localization.refine.extractor_for_run`)."""
        self._nerf_run = nerf_run
        self._renderer = None
        self.refine_config = refine_config or refine_config_for_run(self.info)

    @property
    def nerf_run(self) -> Path | None:
        found = self._nerf_run or self.info.nerf
        return Path(found) if found else None

    @property
    def renderer(self):
        if self._renderer is None:
            from dfnet.models.nerfh import load_nerf

            if self.nerf_run is None:
                raise ConfigError(f"{self.run}: no NeRF-H run recorded in config.json; pass --nerf NERF_RUN")
            self._renderer = load_nerf(self.nerf_run, self.device)
            for m in [self._renderer, *vars(self._renderer).values()]:
                if isinstance(m, torch.nn.Module):
                    m.requires_grad_(False).eval()
        return self._renderer

    def default_intrinsics(self) -> np.ndarray:
        """(fx, fy, cx, cy) at the run's input size, from the first frame of the run's dataset."""
        from dfnet.data.loading import load_scene

        data = self.info.data
        if data is None or not Path(data).exists():
            raise ConfigError(f"{self.run}: its dataset {data!r} is not available; pass --intrinsics fx fy cx cy")
        scene = load_scene(data, normalization=self.normalization)
        return scale_intrinsics(scene.intrinsics[0], tuple(scene.image_hw[0]), self.hw)

    @torch.no_grad()
    def predict_apr(self, images: Tensor) -> Tensor:
        """The network's poses, rotations projected onto SO(3). (B, 3, H, W) -> (B, 3, 4), APR frame."""
        return orthonormal_pose(self.model.predict_pose(images).reshape(-1, 3, 4))

    def refine(
        self, images: Tensor, init_world_from_cam_apr: Tensor, intrinsics: Tensor, hist: Tensor, steps: int
    ) -> RefineResult:
        """Test-time refinement of APR-frame poses (``steps = 0``: only the loss at the start)."""
        extractor = self.extractor if self.refine_config.matching.matching == "feature" else None
        return refine_poses(
            extractor, self.renderer, images, init_world_from_cam_apr, intrinsics, hist, steps, self.refine_config
        )


def localize_images(
    run: str | Path,
    images: list[str | Path],
    *,
    refine: int = 0,
    intrinsics: tuple[float, float, float, float] | None = None,
    nerf_run: str | Path | None = None,
    device: str | torch.device | None = None,
    with_loss: bool = True,
    refine_matching: str | None = None,
    refine_render_scale: float | None = None,
) -> list[Localization]:
    """Localize image files, one at a time. Each is resized to the run's input size.

    ``intrinsics`` (fx, fy, cx, cy) are in pixels of the given images (all the same size), else the
    run's dataset's are used. ``with_loss`` renders at the pose to report the matching loss (needs the
    run's NeRF-H; always on when ``refine > 0``). ``refine_matching`` ('feature' or 'photometric') and
    ``refine_render_scale`` (a fraction of the input size per side) replace the run's own matching loss and
    render size.
    """
    loc = RunLocalizer(run, device, nerf_run)
    if refine_matching is not None or refine_render_scale is not None:
        loc.refine_config = refine_config_for_run(loc.info, refine_matching, refine_render_scale)
    hw = loc.hw
    base_k = None if intrinsics is not None else loc.default_intrinsics()
    want_loss = with_loss or refine > 0
    if want_loss and loc.nerf_run is None and refine == 0:
        log.info("%s: no NeRF-H recorded; the matching loss is not reported", run)
        want_loss = False
    out = []
    for path in images:
        path = Path(path)
        k = (
            scale_intrinsics(np.asarray(intrinsics, dtype=np.float64), image_size(path), hw)
            if base_k is None
            else base_k
        )
        img = torch.from_numpy(load_image(path, hw)).permute(2, 0, 1)[None].to(loc.device)
        k_t = torch.as_tensor(np.asarray(k), dtype=torch.float32, device=loc.device)[None]
        if want_loss:
            _ = loc.renderer  # load outside the timed region
        t0 = time.perf_counter()
        pose = loc.predict_apr(img)
        loss = initial = None
        if want_loss:
            res = loc.refine(img, pose, k_t, luma_histogram(img), refine)
            pose, loss, initial = res.world_from_cam_apr, float(res.loss[0]), float(res.initial_loss[0])
        if loc.device.type == "cuda":
            torch.cuda.synchronize(loc.device)
        ms = (time.perf_counter() - t0) * 1000
        raw = loc.normalization.raw_from_apr(pose.detach().double().cpu())[0].numpy()
        out.append(Localization(path.name, raw, loss, initial, ms, refine))
    return out
