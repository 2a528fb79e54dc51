"""L_dm against pose offset (paper fig. 5), under exposure changes of the query.

For test frames, render NeRF-H at the ground-truth pose shifted by growing translations (along random
camera-frame directions) and rotations (about random axes through the camera centre), each with the
query's own histogram, and compare with the query by the feature loss (both cosine forms) and by the
photometric loss. Exposure conditions alter the stored query image by ``clip(gain * I, 0, 1) ** (1 / gamma)``
before comparing (the render then uses the altered image's histogram, as DFNet_dm would).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from dfnet.data.images import luma_histogram
from dfnet.data.splits import evenly_spread
from dfnet.geometry import compose, se3_exp
from dfnet.localization.matching import (
    extract_features,
    feature_loss,
    photometric_loss,
    render_for_matching,
)

TRANS_M = (0.0, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5)
ROT_DEG = (0.0, 1.0, 2.5, 5.0, 10.0, 15.0, 25.0)
EXPOSURES = {"as captured": (1.0, 1.0), "darker (x0.7)": (0.7, 1.0), "brighter (x1.4, gamma 1.1)": (1.4, 1.1)}
LOSSES = ("feature per_channel", "feature per_pixel", "photometric")


def alter_exposure(images: torch.Tensor, gain: float, gamma: float) -> torch.Tensor:
    return (images * gain).clamp(0, 1) ** (1.0 / gamma)


def _directions(n: int, g: torch.Generator) -> torch.Tensor:
    d = torch.randn(n, 3, generator=g, dtype=torch.float64)
    return d / d.norm(dim=-1, keepdim=True)


@torch.no_grad()
def offset_losses(model, renderer, frames, n_frames: int, n_dirs: int, render_scale: float, seed: int = 0) -> dict:
    """Mean (over frames and directions) of each loss at each offset, per exposure condition."""
    g = torch.Generator().manual_seed(seed)
    idx = evenly_spread(len(frames), n_frames)
    images, gt = frames.images[idx], frames.world_from_cam_apr[idx]
    k, hw = frames.intrinsics[idx], frames.hw
    out: dict = {"trans_m": list(TRANS_M), "rot_deg": list(ROT_DEG), "n_frames": len(idx), "n_dirs": n_dirs}
    for ename, (gain, gamma) in EXPOSURES.items():
        query = alter_exposure(images, gain, gamma)
        hist = luma_histogram(query)
        qf = extract_features(model, query, (0,))
        res = {name: {"trans": [], "rot": []} for name in LOSSES}
        for kind, mags in (("trans", TRANS_M), ("rot", ROT_DEG)):
            dirs = _directions(n_dirs, g)
            for m in mags:
                per = {name: [] for name in LOSSES}
                for d in dirs:
                    xi = torch.zeros(len(idx), 6, dtype=torch.float64)
                    if kind == "trans":
                        xi[:, 3:] = d * m
                    else:
                        xi[:, :3] = d * math.radians(m)
                    pose = compose(gt.double(), se3_exp(xi)).to(images.dtype)
                    rend = render_for_matching(renderer.render, pose, k, hw, hist, render_scale)
                    rf = extract_features(model, rend, (0,))
                    per["feature per_channel"].append(feature_loss(qf, rf, "per_channel"))
                    per["feature per_pixel"].append(feature_loss(qf, rf, "per_pixel"))
                    per["photometric"].append(photometric_loss(query, rend))
                for name in LOSSES:
                    res[name][kind].append(float(torch.stack(per[name]).mean()))
        out[ename] = res
    return out


def monotone_prefix(values: list[float], upto: int) -> bool:
    """Whether ``values[:upto + 1]`` strictly increases."""
    v = np.asarray(values[: upto + 1])
    return bool(np.all(np.diff(v) > 0))


def plot_curves(curves: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5))
    for col, name in enumerate(LOSSES):
        for row, (kind, key, unit) in enumerate((("trans", "trans_m", "m"), ("rot", "rot_deg", "deg"))):
            ax = axes[row, col]
            for ename in EXPOSURES:
                ax.plot(curves[key], curves[ename][name][kind], marker="o", ms=3, label=ename)
            ax.set_xlabel(f"{'camera position' if kind == 'trans' else 'orientation'} offset ({unit})")
            ax.set_ylabel("L_dm" if name.startswith("feature") else "RGB MSE")
            ax.set_title(name)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(
        f"Matching loss against pose offset (synthetic test frames, {curves['n_frames']} frames x "
        f"{curves['n_dirs']} directions)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
