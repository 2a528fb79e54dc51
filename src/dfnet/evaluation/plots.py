"""Report figures, drawn headless (matplotlib ``Figure`` + Agg, no pyplot state).

Every function takes numpy arrays (or tensors) and an output path, writes a PNG of exactly
``figsize * dpi`` pixels (an automatic size when ``figsize`` is None) and returns the path. Poses are
camera-to-world (n, 3, 4) in a metric frame; ``camera_up`` says which camera axis points up (OpenCV
raw frame: -y; OpenGL APR frame: +y). Images are (H, W, 3) floats in [0, 1].
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from dfnet.geometry import pose_errors

METHOD_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")
INDOOR_T_M, INDOOR_R_DEG = (0.02, 0.05, 0.10), (2.0, 5.0, 10.0)


def _np(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png")
    return path


def view_basis(world_from_cam, camera_up=(0.0, -1.0, 0.0)) -> np.ndarray:
    """(3, 3) rows ``h1, h2, up``: up = mean camera up in the world; h1 = main horizontal spread of the centres.

    Shape: (n, 3, 4) -> (3, 3). Falls back to the smallest-variance axis of the centres when the
    cameras' up vectors disagree (mean shorter than 0.3).
    """
    p = _np(world_from_cam)
    c = p[:, :, 3] - p[:, :, 3].mean(0)
    up = (p[:, :, :3] @ np.asarray(camera_up, dtype=np.float64)).mean(0)
    if np.linalg.norm(up) < 0.3:
        up = np.linalg.svd(c + 1e-12 * np.eye(len(c), 3), full_matrices=False)[2][-1]
    up = up / np.linalg.norm(up)
    flat = c - np.outer(c @ up, up)
    h1 = np.linalg.svd(flat + 1e-12 * np.eye(len(c), 3), full_matrices=False)[2][0]
    h1 = h1 - (h1 @ up) * up
    if np.linalg.norm(h1) < 1e-9:
        h1 = np.cross(up, [1.0, 0, 0]) if abs(up[0]) < 0.9 else np.cross(up, [0, 1.0, 0])
    h1 /= np.linalg.norm(h1)
    return np.stack([h1, np.cross(up, h1), up])


def plot_trajectories(
    path: str | Path,
    gt,
    preds: Mapping[str, object],
    *,
    camera_up=(0.0, -1.0, 0.0),
    figsize: tuple[float, float] | None = None,
    dpi: int = 100,
) -> Path:
    """Ground-truth trajectory against each method's predictions, coloured by rotation error.

    One row per method: top view (left) and side view (right), metres, equal aspect; a grey line
    from each true camera centre to its prediction. Shape: gt (n, 3, 4), each pred (n, 3, 4).
    """
    g = _np(gt)
    basis = view_basis(g, camera_up)
    origin = g[:, :, 3].mean(0)
    proj_g = (g[:, :, 3] - origin) @ basis.T
    errs = {}
    for name, p in preds.items():
        t, r = pose_errors(torch.from_numpy(_np(p)), torch.from_numpy(g))
        errs[name] = ((_np(p)[:, :, 3] - origin) @ basis.T, t.numpy(), r.numpy())
    vmax = max([float(np.percentile(e[2], 95)) for e in errs.values()] + [1e-3])
    norm = Normalize(0.0, vmax)
    rows = max(1, len(preds))
    fig = Figure(figsize=figsize or (11.0, 3.6 * rows + 0.4), layout="constrained")
    axes = fig.subplots(rows, 2, squeeze=False)
    sc = None
    for row, (name, (pp, t, r)) in enumerate(errs.items()):
        for col, (a, b, xl, yl) in enumerate(
            [(0, 1, "horizontal 1 (m)", "horizontal 2 (m)"), (0, 2, "horizontal 1 (m)", "height (m)")]
        ):
            ax = axes[row, col]
            segs = np.stack([proj_g[:, [a, b]], pp[:, [a, b]]], axis=1)
            ax.add_collection(LineCollection(segs, colors="0.6", linewidths=0.6, label="error"))
            ax.plot(proj_g[:, a], proj_g[:, b], "-", color="k", lw=1.0, marker=".", ms=3, label="ground truth")
            sc = ax.scatter(
                pp[:, a],
                pp[:, b],
                c=r,
                cmap="viridis",
                norm=norm,
                s=14,
                edgecolors="none",
                label="prediction",
                zorder=3,
            )
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.grid(alpha=0.3)
            view = "top view" if col == 0 else "side view"
            ax.set_title(f"{name}: {view}\n(median {np.median(t):.3f} m, {np.median(r):.2f}°)", fontsize=10)
            if row == 0 and col == 0:
                ax.legend(loc="best", fontsize=8)
    if sc is not None:
        fig.colorbar(sc, ax=axes, label="rotation error (deg)", extend="max", shrink=0.6)
    return _save(fig, path, dpi)


def _cdf(ax, values: np.ndarray, label: str, colour: str, ls: str = "-") -> None:
    v = np.sort(values)
    y = np.arange(1, len(v) + 1) / len(v) * 100
    ax.step(np.concatenate([[0.0], v]), np.concatenate([[0.0], y]), where="post", color=colour, ls=ls, label=label)


def plot_error_cdfs(
    path: str | Path,
    errors: Mapping[str, tuple[object, object]],
    *,
    t_thresholds=INDOOR_T_M,
    r_thresholds=INDOOR_R_DEG,
    figsize: tuple[float, float] | None = None,
    dpi: int = 100,
) -> Path:
    """Cumulative share of frames within an error, per method: translation (m) left, rotation (deg) right.

    ``errors``: method -> (t_err_m (n,), r_err_deg (n,)). Dotted lines mark the accuracy thresholds;
    a method named ``"X + ..."`` (e.g. with refinement) is dashed in X's colour. One legend below.
    """
    fig = Figure(figsize=figsize or (11.0, 4.4 + 0.2 * len(errors)), layout="constrained")
    ax_t, ax_r = fig.subplots(1, 2)
    t_hi, r_hi = 1e-3, 1e-2
    bases: dict[str, str] = {}
    for name, (t, r) in errors.items():
        t, r = _np(t).reshape(-1), _np(r).reshape(-1)
        base, variant = name.split(" + ")[0], " + " in name  # "X + refinement" shares X's colour, dashed
        colour = bases.setdefault(base, METHOD_COLOURS[len(bases) % len(METHOD_COLOURS)])
        label = f"{name} (median {np.median(t):.3f} m, {np.median(r):.2f}°)"
        _cdf(ax_t, t, label, colour, "--" if variant else "-")
        _cdf(ax_r, r, label, colour, "--" if variant else "-")
        t_hi, r_hi = max(t_hi, np.percentile(t, 98)), max(r_hi, np.percentile(r, 98))
    for ax, thr, hi, unit, label in [
        (ax_t, t_thresholds, t_hi, "m", "translation error (m)"),
        (ax_r, r_thresholds, r_hi, "°", "rotation error (deg)"),
    ]:
        last = -np.inf
        for v in thr:
            if v <= hi * 1.1:
                ax.axvline(v, color="0.5", ls=":", lw=0.8)
                if v - last > 0.05 * hi:  # label only where labels do not overlap
                    ax.text(v, 2, f" {v:g}{unit}", color="0.4", fontsize=7, rotation=90, va="bottom")
                    last = v
        ax.set_xlim(0, hi * 1.1)
        ax.set_ylim(0, 100)
        ax.set_xlabel(label)
        ax.set_ylabel("frames within error (%)")
        ax.grid(alpha=0.3)
    if errors:
        fig.legend(*ax_t.get_legend_handles_labels(), loc="outside lower center", ncols=1, fontsize=8)
    ax_t.set_title("translation error CDF")
    ax_r.set_title("rotation error CDF")
    return _save(fig, path, dpi)


def plot_loss_vs_offset(
    path: str | Path,
    trans: Mapping[str, tuple[object, object]] | None = None,
    rot: Mapping[str, tuple[object, object]] | None = None,
    *,
    normalise: bool = True,
    figsize: tuple[float, float] | None = None,
    dpi: int = 100,
) -> Path:
    """Loss against a pose offset from the ground truth: translation offsets (m) and/or rotation offsets (deg).

    ``trans``/``rot``: curve label -> (offsets (K,), loss (K,)), signed offsets with 0 the true pose.
    With ``normalise`` each curve is rescaled to [0, 1] (min to max) so losses of different scales compare.
    """
    panels = [(m, unit) for m, unit in ((trans, "translation offset (m)"), (rot, "rotation offset (deg)")) if m]
    if not panels:
        raise ValueError("plot_loss_vs_offset needs at least one of trans, rot")
    fig = Figure(figsize=figsize or (5.5 * len(panels), 4.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    for ax, (curves, xlabel) in zip(axes, panels, strict=True):
        for i, (label, (x, y)) in enumerate(curves.items()):
            x, y = _np(x).reshape(-1), _np(y).reshape(-1)
            order = np.argsort(x)
            if normalise:
                y = (y - y.min()) / max(float(y.max() - y.min()), 1e-12)
            ax.plot(x[order], y[order], "-o", ms=3, color=METHOD_COLOURS[i % len(METHOD_COLOURS)], label=label)
        ax.axvline(0.0, color="k", lw=0.8, ls="--")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("loss, rescaled (0 = min, 1 = max)" if normalise else "loss")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("loss around the true pose (dashed)")
    return _save(fig, path, dpi)


def plot_rvs_poses(
    path: str | Path,
    train,
    virtual,
    *,
    camera_up=(0.0, -1.0, 0.0),
    figsize: tuple[float, float] | None = None,
    dpi: int = 100,
) -> Path:
    """Top view of training cameras and the RVS virtual cameras drawn from them (arrows: viewing direction).

    Shape: train (n, 3, 4), virtual (m, 3, 4); ``virtual[i]`` is linked to ``train[i % n]``.
    """
    tr, vi = _np(train), _np(virtual)
    basis = view_basis(tr, camera_up)
    origin = tr[:, :, 3].mean(0)
    fwd = np.array([0.0, 0.0, 1.0]) if camera_up[1] < 0 else np.array([0.0, 0.0, -1.0])
    fig = Figure(figsize=figsize or (6.5, 5.5), layout="constrained")
    ax = fig.subplots()
    span = np.ptp((tr[:, :, 3] - origin) @ basis.T, axis=0)[:2].max() + 1e-6
    for poses, colour, label in [(tr, "k", "training camera"), (vi, "tab:orange", "RVS virtual camera")]:
        c = (poses[:, :, 3] - origin) @ basis.T
        d = (poses[:, :, :3] @ fwd) @ basis.T * span * 0.06
        ax.quiver(
            c[:, 0],
            c[:, 1],
            d[:, 0],
            d[:, 1],
            color=colour,
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.004,
            label=label,
        )
    link = np.stack(
        [
            ((tr[np.arange(len(vi)) % len(tr), :, 3] - origin) @ basis.T)[:, :2],
            ((vi[:, :, 3] - origin) @ basis.T)[:, :2],
        ],
        axis=1,
    )
    ax.add_collection(LineCollection(link, colors="tab:orange", linewidths=0.5, alpha=0.5))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("horizontal 1 (m)")
    ax.set_ylabel("horizontal 2 (m)")
    ax.set_title("random view synthesis: virtual cameras (top view)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path, dpi)
