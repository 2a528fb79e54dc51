import numpy as np
import pytest
from PIL import Image

from dfnet.evaluation.plots import plot_error_cdfs, plot_loss_vs_offset, plot_rvs_poses, plot_trajectories, view_basis
from dfnet.evaluation.plots_images import as_hwc, pca_rgb, plot_feature_maps, plot_render_strip, plot_rvs_samples
from tests.evaluation.test_posefiles import random_poses


def circle_poses(n: int = 20) -> np.ndarray:
    """Cameras on a horizontal circle at height 1.5 m (world z up), OpenCV axes, looking outwards, level."""
    out = []
    for s in np.linspace(0, 2 * np.pi, n, endpoint=False):
        z = np.array([np.cos(s), np.sin(s), 0.0])  # forward
        y = np.array([0.0, 0.0, -1.0])  # OpenCV y points down
        x = np.cross(y, z)
        out.append(np.concatenate([np.stack([x, y, z], 1), [[2 * np.cos(s)], [np.sin(s)], [1.5]]], 1))
    return np.stack(out)


def assert_png(path, size):
    img = Image.open(path)
    assert img.format == "PNG" and img.size == size
    a = np.asarray(img.convert("L"), dtype=np.float64)
    assert a.std() > 5  # something was drawn


def test_view_basis_finds_up_and_main_spread():
    b = view_basis(circle_poses())
    np.testing.assert_allclose(b[2], [0, 0, 1], atol=1e-9)  # the cameras' up
    np.testing.assert_allclose(abs(b[0] @ [1, 0, 0]), 1, atol=1e-6)  # the circle is widest along x
    np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-9)


def test_trajectories_and_cdfs(tmp_path):
    gt = circle_poses()
    rng = np.random.default_rng(0)
    preds = {"A": gt + rng.normal(scale=0.05, size=gt.shape), "B": gt + rng.normal(scale=0.01, size=gt.shape)}
    assert_png(plot_trajectories(tmp_path / "t.png", gt, preds, figsize=(8, 6), dpi=50), (400, 300))
    errs = {
        "A": (rng.uniform(0, 0.5, 30), rng.uniform(0, 9, 30)),
        "B": (rng.uniform(0, 0.1, 30), rng.uniform(0, 3, 30)),
    }
    assert_png(plot_error_cdfs(tmp_path / "c.png", errs, figsize=(6, 3), dpi=100), (600, 300))


def test_loss_curve_and_rvs(tmp_path):
    x = np.linspace(-0.3, 0.3, 13)
    p = plot_loss_vs_offset(tmp_path / "l.png", {"L_dm": (x, x**2)}, {"L_dm": (x * 30, np.abs(x))}, figsize=(8, 3))
    assert_png(p, (800, 300))
    assert_png(plot_loss_vs_offset(tmp_path / "l1.png", rot={"L_dm": (x, x**2)}, dpi=40), (220, 160))
    with pytest.raises(ValueError):
        plot_loss_vs_offset(tmp_path / "none.png")
    train = random_poses(6)
    assert_png(plot_rvs_poses(tmp_path / "r.png", train, train + 0.1, figsize=(5, 5), dpi=60), (300, 300))


def test_pca_rgb_shared_basis():
    h, w = 6, 8
    xx = np.tile(np.linspace(-1, 1, w), (h, 1))
    f = np.stack([xx * (k + 1) for k in range(16)])  # rank one: a single direction in channel space
    a, b = pca_rgb([f, f[:, :, ::-1]])
    assert a.shape == (h, w, 3) and a.min() >= 0 and a.max() <= 1
    d = np.diff(a[0, :, 0])
    assert np.all(d >= -1e-12) or np.all(d <= 1e-12)  # the ramp survives as a monotone first component
    assert abs(a[0, -1, 0] - a[0, 0, 0]) == pytest.approx(1.0)  # spread over the full colour range
    np.testing.assert_allclose(b[:, ::-1], a, atol=1e-9)  # the same PCA colours both maps
    with pytest.raises(ValueError):
        pca_rgb([f, f[:3]])


def test_image_figures(tmp_path):
    img = np.random.default_rng(1).uniform(size=(3, 30, 40))  # (3, H, W) is accepted
    assert as_hwc(img).shape == (30, 40, 3)
    strip = plot_render_strip(tmp_path / "s.png", [[img, img, img, None]], ["frame 0"], figsize=(8, 2), dpi=50)
    assert_png(strip, (400, 100))
    feats = {"real": [np.random.default_rng(2).normal(size=(128, 15, 20))], "render": [np.ones((128, 15, 20))]}
    p = plot_feature_maps(tmp_path / "f.png", {"real": img, "render": img}, feats, figsize=(6, 4), dpi=50)
    assert_png(p, (300, 200))
    assert_png(
        plot_rvs_samples(tmp_path / "v.png", [img] * 5, [f"{i}" for i in range(5)], ncols=3, figsize=(6, 4), dpi=50),
        (300, 200),
    )
