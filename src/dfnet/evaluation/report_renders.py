"""Report figures that need the trained models: NeRF-H renders, DFNet feature maps, L_dm around the true
pose, RVS samples. Models are loaded lazily (``dfnet.models.nerfh.load_nerf``,
``dfnet.models.dfnet.load_dfnet``); any figure that cannot be made is listed as missing with its reason.

Poses here are in the APR frame (OpenGL camera axes), as the renderer takes them.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from dfnet.data.splits import apply_split_rule, evenly_spread
from dfnet.evaluation.plots import plot_loss_vs_offset, plot_rvs_poses
from dfnet.evaluation.plots_images import plot_feature_maps, plot_render_strip, plot_rvs_samples

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RenderFigureConfig:
    """How much the model-based report figures render (kept small: they run on a CPU)."""

    strip_frames: int = 2
    """Test frames shown in the render strip."""
    short_side: int = 60
    """Render size (short side, pixels) when the runs do not say which size they were trained at."""
    curve_points: int = 9
    """Offsets per side of the L_dm curve (odd, so 0 is included)."""
    curve_frames: int = 1
    """Test frames the L_dm curve is averaged over."""
    rvs_samples: int = 8
    """Virtual views in the RVS grid."""
    seed: int = 0
    """Seed of the RVS draw."""


class RenderRuns(NamedTuple):
    """The runs the model-based figures draw from, each a :class:`dfnet.evaluation.report.RunInfo` or None."""

    nerf: Any
    """The NeRF-H that renders (None: no model-based figure can be made)."""
    nerf_w: Any
    """A NeRF with per-frame appearance codes (the render strip's NeRF-W column)."""
    dfnet: Any
    """The DFNet whose features are shown and whose RVS settings are drawn."""
    finetune: Any
    """A DFNet_dm run whose matching settings (cosine, levels, render scale) the L_dm curve uses."""


def _frames(run, split: str, hw, short_side: int):
    from dfnet.data.frames import load_frames
    from dfnet.data.loading import load_scene
    from dfnet.data.normalization import Normalization

    data = run.run.data
    if not data:
        raise ValueError(f"{run.run.file} names no dataset ('data')")
    norm_file = run.path / "normalization.json"
    norm = Normalization.load(norm_file) if norm_file.is_file() else None
    scene = load_scene(data, normalization=norm, skip_missing=True)
    rule = run.run.split_rule
    if rule and rule != "files":
        scene = apply_split_rule(scene, rule)
    return load_frames(scene, split, hw or short_side)


def render_figures(rep, runs: RenderRuns, split: str, figs: Path, config: RenderFigureConfig = RenderFigureConfig()):
    """Add every model-based figure the runs allow to ``rep`` (a :class:`dfnet.evaluation.report.Report`)."""
    nerf, nerf_w, dfnet, finetune = runs
    if nerf is None:
        rep.missing.append("render, feature, L_dm and RVS figures: no NeRF-H run given or referenced")
        return
    try:
        from dfnet.device import pick_device
        from dfnet.models.nerfh import load_nerf

        device = pick_device()
        renderer = load_nerf(nerf.path, device)
    except Exception as e:  # noqa: BLE001 - a report lists what it cannot draw
        rep.missing.append(f"render, feature, L_dm and RVS figures: cannot load the NeRF-H run {nerf.path}: {e}")
        return
    steps = [
        ("render strip", lambda: _strip(rep, nerf, nerf_w, renderer, split, figs, config, device)),
        ("RVS samples", lambda: _rvs(rep, nerf, dfnet, renderer, figs, config, device)),
    ]
    if dfnet is None:
        rep.missing.append("feature maps and the L_dm curve: no DFNet run given")
    else:
        steps += [
            (
                "feature maps and L_dm curve",
                lambda: _features(rep, nerf, dfnet, finetune, renderer, split, figs, config, device),
            )
        ]
    for name, fn in steps:
        try:
            with torch.no_grad():
                fn()
        except Exception as e:  # noqa: BLE001
            log.debug("report figure %s failed", name, exc_info=True)
            rep.missing.append(f"{name}: {type(e).__name__}: {e}")


def _render(renderer, poses, k, hw, hist, device) -> torch.Tensor:
    out = renderer.render(poses.to(device), k.to(device), tuple(hw), hist.to(device))
    return out.detach().float().cpu()


def _short(name: str) -> str:
    """``seq-02/frame-000010.color.png`` -> ``seq-02/frame-000010``."""
    p = Path(name)
    return str(p.parent / p.name.split(".")[0]) if str(p.parent) != "." else p.name.split(".")[0]


def _strip(rep, nerf, nerf_w, renderer, split, figs, config, device) -> None:
    f = _frames(nerf, split, nerf.run.input_hw, config.short_side)
    idx = evenly_spread(len(f), config.strip_frames)
    hist = f.histograms
    # "another frame's histogram": the frame of the split whose histogram differs most (L1)
    other = [int(torch.argmax((hist - hist[i]).abs().sum(1))) for i in idx]
    own = _render(renderer, f.world_from_cam_apr[idx], f.intrinsics[idx], f.hw, hist[idx], device)
    swapped = _render(renderer, f.world_from_cam_apr[idx], f.intrinsics[idx], f.hw, hist[other], device)
    w = None
    if nerf_w is not None:
        from dfnet.models.nerfh import load_nerf

        w = _render(
            load_nerf(nerf_w.path, device), f.world_from_cam_apr[idx], f.intrinsics[idx], f.hw, hist[idx], device
        )
    else:
        rep.missing.append("NeRF-W (frame code) column of the render strip: no NeRF run with frame codes given")
    rows = [[f.images[i], own[j], swapped[j], None if w is None else w[j]] for j, i in enumerate(idx)]
    titles = [_short(f.names[i]) for i in idx]
    notes = {(j, 2): f"histogram of {_short(f.names[o])}" for j, o in enumerate(other)}
    p = plot_render_strip(figs / "renders.png", rows, titles, notes=notes)
    rep.add(
        "figure",
        (
            p,
            "Real test image | NeRF-H render at the true pose with the frame's own histogram | with "
            "the most different histogram of the split | NeRF-W with frame codes (mean training "
            "code, since test frames have none).",
        ),
    )


def _rvs_settings(dfnet) -> tuple[float, float, float]:
    opts = dfnet.run.config if dfnet is not None else {}
    return float(opts.get("rvs_trans", 0.2)), float(opts.get("rvs_rot_deg", 10.0)), float(opts.get("rvs_d_max", 0.2))


def _rvs(rep, nerf, dfnet, renderer, figs, config, device) -> None:
    from dfnet.geometry import perturb_poses, pose_errors

    f = _frames(nerf, "train", nerf.run.input_hw, config.short_side)
    trans, rot, d_max = _rvs_settings(dfnet)
    gen = torch.Generator().manual_seed(config.seed)
    virtual = perturb_poses(
        f.world_from_cam_apr.double(), trans_max=trans, rot_max_deg=rot, d_max=d_max, generator=gen
    ).to(f.world_from_cam_apr.dtype)
    idx = evenly_spread(len(f), config.rvs_samples)
    imgs = _render(renderer, virtual[idx], f.intrinsics[idx], f.hw, f.histograms[idx], device)
    t, r = pose_errors(virtual[idx], f.world_from_cam_apr[idx])
    titles = [f"{_short(f.names[i])}: +{float(a):.2f} m, {float(b):.1f}°" for i, a, b in zip(idx, t, r, strict=True)]
    p = plot_rvs_samples(figs / "rvs_samples.png", list(imgs), titles)
    rep.add(
        "figure",
        (
            p,
            f"Random view synthesis: NeRF-H renders at training poses perturbed by up to {trans:g} m "
            f"per axis and {rot:g}° per world axis (title: offset from the source pose).",
        ),
    )
    p = plot_rvs_poses(figs / "rvs_poses.png", f.world_from_cam_apr, virtual, camera_up=(0.0, 1.0, 0.0))
    rep.add("figure", (p, "Training cameras (black) and one RVS virtual camera drawn from each (orange), top view."))


def _features(rep, nerf, dfnet, finetune, renderer, split, figs, config, device) -> None:
    from dfnet.localization.matching import MatchingConfig, extract_features
    from dfnet.models.dfnet import LEVELS, load_dfnet

    model = load_dfnet(dfnet.path, device).eval()
    f = _frames(dfnet, split, dfnet.run.input_hw, config.short_side)
    i = evenly_spread(len(f), 1)[0]
    real = f.images[i : i + 1]
    rendered = _render(
        renderer, f.world_from_cam_apr[i : i + 1], f.intrinsics[i : i + 1], f.hw, f.histograms[i : i + 1], device
    )
    levels = tuple(LEVELS)
    fr = [x[0].cpu() for x in extract_features(model, real.to(device), levels)]
    fn = [x[0].cpu() for x in extract_features(model, rendered.to(device), levels)]
    p = plot_feature_maps(
        figs / "features.png",
        {"real image": real[0], "NeRF-H render": rendered[0]},
        {"real image": fr, "NeRF-H render": fn},
        level_names=[f"level {lv} (PCA of {fr[lv].shape[0]} ch.)" for lv in levels],
    )
    rep.add(
        "figure",
        (
            p,
            f"DFNet features of a real test image ({f.names[i]}) and of the NeRF-H render at its pose: "
            "the first three principal components (fitted on both maps together) as RGB, "
            "so matching colours mean matching features (paper fig. 3).",
        ),
    )
    opts = finetune.run.config if finetune is not None else {}
    mc = MatchingConfig(
        cosine=opts.get("cosine", "per_channel"),
        levels=tuple(opts.get("levels", (0,))),
        render_scale=float(opts.get("render_scale", 0.25)),
    )
    _loss_curve(rep, model, renderer, f, mc, figs, config, device, _rvs_settings(dfnet))


def _offset_poses(pose: torch.Tensor, kind: str, offsets: np.ndarray) -> torch.Tensor:
    from dfnet.geometry import so3_exp

    out = pose.expand(len(offsets), 3, 4).clone()
    o = torch.as_tensor(offsets, dtype=pose.dtype)
    if kind == "t":  # along the camera's right axis
        out[:, :, 3] = out[:, :, 3] + o[:, None] * pose[:, 0][None]
    else:  # pan about the camera's up axis (OpenGL y)
        omega = torch.zeros(len(offsets), 3, dtype=pose.dtype)
        omega[:, 1] = torch.deg2rad(o)
        out[:, :, :3] = pose[:, :3] @ so3_exp(omega)
    return out


def _loss_curve(rep, model, renderer, f, mc, figs, config, device, rvs) -> None:
    from dfnet.localization.matching import MatchingConfig, matching_loss, render_for_matching

    k = config.curve_points | 1
    t_max, r_max = 2 * rvs[0], 2 * rvs[1]
    offsets = {"t": np.linspace(-t_max, t_max, k), "r": np.linspace(-r_max, r_max, k)}
    photo = MatchingConfig(matching="photometric", render_scale=mc.render_scale)
    curves = {kind: {"feature loss L_dm": np.zeros(k), "photometric (RGB MSE)": np.zeros(k)} for kind in offsets}
    frames = evenly_spread(len(f), config.curve_frames)
    for i in frames:
        for kind, off in offsets.items():
            poses = _offset_poses(f.world_from_cam_apr[i], kind, off)
            imgs = render_for_matching(
                lambda p, kk, hw, h: renderer.render(p, kk, hw, h),
                poses.to(device),
                f.intrinsics[i].expand(k, 4).to(device),
                f.hw,
                f.histograms[i].expand(k, -1).to(device),
                mc.render_scale,
            )
            real = f.images[i : i + 1].expand(k, -1, -1, -1).to(device)
            curves[kind]["feature loss L_dm"] += matching_loss(model, real, imgs, mc).cpu().numpy() / len(frames)
            curves[kind]["photometric (RGB MSE)"] += matching_loss(None, real, imgs, photo).cpu().numpy() / len(frames)
    p = plot_loss_vs_offset(
        figs / "loss_vs_offset.png",
        {n: (offsets["t"], v) for n, v in curves["t"].items()},
        {n: (offsets["r"], v) for n, v in curves["r"].items()},
    )
    rep.add(
        "figure",
        (
            p,
            f"Matching loss against a pose offset from the true pose, averaged over {len(frames)} test "
            f"frame(s): translation along the camera's right axis (left), pan about its up axis "
            f"(right). Each curve is rescaled to [0, 1] (its minimum to its maximum) to compare "
            f"shapes. Feature loss: {mc.cosine} cosine, levels {list(mc.levels)}, renders at "
            f"{mc.render_scale:g} of the input size.",
        ),
    )
    if not math.isfinite(float(curves["t"]["feature loss L_dm"].sum())):
        rep.missing.append("L_dm curve: non-finite losses")
