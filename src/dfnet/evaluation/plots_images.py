"""Image figures for reports: render strips, feature-map PCA, RVS sample grids (headless, like :mod:`.plots`).

Images are (H, W, 3) floats in [0, 1] (a (3, H, W) tensor is accepted and transposed); ``None``
marks a missing cell, drawn grey with "n/a". Every function returns the PNG path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from dfnet.evaluation.plots import _np, _save

RENDER_COLUMNS = ("real image", "NeRF-H (own histogram)", "NeRF-H (another frame's histogram)", "NeRF-W (frame code)")


def as_hwc(img) -> np.ndarray:
    """(H, W, 3) float image in [0, 1] from (H, W, 3), (3, H, W), (H, W) arrays or tensors."""
    a = _np(img)
    if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = a.transpose(1, 2, 0)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.shape[-1] == 1:
        a = np.repeat(a, 3, axis=-1)
    return np.clip(a, 0.0, 1.0)


def pca_rgb(features: Sequence[object], *, max_pixels: int = 20000, seed: int = 0) -> list[np.ndarray]:
    """Project feature maps onto their first three principal components, shown as RGB.

    One PCA is fitted on the pixels of all maps together (so equal colours mean equal features
    across maps); each component is scaled by its joint 1st-99th percentile into [0, 1], and the sign
    of each component is fixed so its mean over the first map is positive. Shape: each (C, H, W) ->
    each (H, W, 3).
    """
    maps = [_np(f) for f in features]
    c = maps[0].shape[0]
    if any(m.ndim != 3 or m.shape[0] != c for m in maps):
        raise ValueError(f"feature maps must all be (C, H, W) with the same C, got {[m.shape for m in maps]}")
    pix = np.concatenate([m.reshape(c, -1).T for m in maps])  # (P, C)
    rng = np.random.default_rng(seed)
    fit = pix[rng.choice(len(pix), max_pixels, replace=False)] if len(pix) > max_pixels else pix
    mean = fit.mean(0)
    _, _, vt = np.linalg.svd(fit - mean, full_matrices=False)
    comps = np.zeros((3, c))
    comps[: min(3, len(vt))] = vt[:3]
    proj = (pix - mean) @ comps.T  # (P, 3)
    first = maps[0].shape[1] * maps[0].shape[2]
    sign = np.where(proj[:first].mean(0) < 0, -1.0, 1.0)
    proj *= sign
    lo, hi = np.percentile(proj, 1, axis=0), np.percentile(proj, 99, axis=0)
    rgb = np.clip((proj - lo) / np.maximum(hi - lo, 1e-12), 0, 1)
    out, start = [], 0
    for m in maps:
        n = m.shape[1] * m.shape[2]
        out.append(rgb[start : start + n].reshape(m.shape[1], m.shape[2], 3))
        start += n
    return out


def plot_image_grid(
    path: str | Path,
    rows: Sequence[Sequence[object | None]],
    *,
    col_titles: Sequence[str] | None = None,
    row_titles: Sequence[str] | None = None,
    title: str | None = None,
    notes: Mapping[tuple[int, int], str] | None = None,
    cell_inches: float = 2.6,
    figsize: tuple[float, float] | None = None,
    dpi: int = 100,
) -> Path:
    """A grid of images (rows x columns); missing cells (None) are drawn grey with "n/a".

    ``notes`` puts a small caption under cell (row, column).
    """
    nr, nc = len(rows), max(len(r) for r in rows)
    first = next((as_hwc(x) for r in rows for x in r if x is not None), np.zeros((3, 4, 3)))
    aspect = first.shape[0] / first.shape[1]
    size = figsize or (cell_inches * nc + 0.3, cell_inches * aspect * nr + 0.5 * (title is not None) + 0.35 * nr)
    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(nr, nc, squeeze=False)
    for i in range(nr):
        for j in range(nc):
            ax = axes[i, j]
            img = rows[i][j] if j < len(rows[i]) else None
            if img is None:
                ax.imshow(np.full(first.shape, 0.85))
                ax.text(0.5, 0.5, "n/a", transform=ax.transAxes, ha="center", va="center", color="0.4")
            else:
                ax.imshow(as_hwc(img), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0 and col_titles is not None and j < len(col_titles):
                ax.set_title(col_titles[j], fontsize=9)
            if j == 0 and row_titles is not None:
                ax.set_ylabel(row_titles[i], fontsize=9)
            if notes and (i, j) in notes:
                ax.set_xlabel(notes[(i, j)], fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def plot_render_strip(path: str | Path, rows: Sequence[Sequence[object | None]], row_titles=None, **kw) -> Path:
    """Per test frame: real | NeRF-H | NeRF-H with another frame's histogram | frame-code NeRF-W.

    Pass ``notes={(row, 2): "histogram of ..."}`` to say whose histogram the third column used.
    """
    return plot_image_grid(
        path, rows, col_titles=RENDER_COLUMNS, row_titles=row_titles, title="NeRF-H renders at the true pose", **kw
    )


def plot_feature_maps(
    path: str | Path,
    images: Mapping[str, object],
    features: Mapping[str, Sequence[object]],
    *,
    level_names: Sequence[str] | None = None,
    **kw,
) -> Path:
    """DFNet feature maps as RGB (joint PCA of the C channels per level) next to their images.

    ``images``: label -> image; ``features``: same labels -> list over levels of (C, h, w).
    One row per label: the image, then one PCA map per level.
    """
    labels = list(images)
    n_levels = len(features[labels[0]])
    per_level = [pca_rgb([features[lb][lv] for lb in labels]) for lv in range(n_levels)]
    rows = [[images[lb], *(per_level[lv][i] for lv in range(n_levels))] for i, lb in enumerate(labels)]
    names = level_names or [f"features, level {lv} (PCA -> RGB)" for lv in range(n_levels)]
    return plot_image_grid(
        path,
        rows,
        col_titles=["image", *names],
        row_titles=labels,
        title="DFNet feature maps: equal colours mean similar features",
        **kw,
    )


def plot_rvs_samples(
    path: str | Path, images: Sequence[object], titles: Sequence[str] | None = None, *, ncols: int = 4, **kw
) -> Path:
    """RVS virtual views (NeRF renders at perturbed poses) in a grid of ``ncols`` columns, optional per-image titles."""
    rows = [list(images[s : s + ncols]) for s in range(0, len(images), ncols)]
    rows[-1] += [None] * (ncols - len(rows[-1]))
    names = [list(titles[s : s + ncols]) for s in range(0, len(titles), ncols)] if titles is not None else None
    return _titled_grid(Path(path), rows, names, **kw)


def _titled_grid(path: Path, rows, titles, *, cell_inches: float = 2.6, figsize=None, dpi: int = 100) -> Path:
    nr, nc = len(rows), len(rows[0])
    first = as_hwc(rows[0][0])
    aspect = first.shape[0] / first.shape[1]
    fig = Figure(
        figsize=figsize or (cell_inches * nc + 0.3, (cell_inches * aspect + 0.35) * nr + 0.5), layout="constrained"
    )
    axes = fig.subplots(nr, nc, squeeze=False)
    for i in range(nr):
        for j in range(nc):
            ax = axes[i, j]
            img = rows[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if img is None:
                ax.set_axis_off()
                continue
            ax.imshow(as_hwc(img), interpolation="nearest")
            if titles is not None and j < len(titles[i]):
                ax.set_title(titles[i][j], fontsize=8)
    fig.suptitle("random view synthesis samples")
    return _save(fig, path, dpi)
