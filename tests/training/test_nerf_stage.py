"""Seconds-long NeRF-H stage smoke test on a tiny synthetic scene: train, checkpoint, resume exactly, eval."""

import dataclasses
import json

import pytest
import torch

from dfnet.checkpoint import load_checkpoint
from dfnet.cli.main import main
from dfnet.config import preset
from dfnet.data.synthetic import make_scene
from dfnet.evaluation.nerf import evaluate_nerf, ssim
from dfnet.models.nerfh import load_nerf
from dfnet.training.nerf import PRESETS, train_nerf


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return make_scene(
        tmp_path_factory.mktemp("nerfscene") / "room", height=12, width=16, n_train=5, n_test=3, n_unlabeled=0
    )


def _cfg(**kw):
    cfg = preset(
        PRESETS, "synthetic", size_hw=(6, 8), rays_per_step=64, checkpoint_seconds=1e9, lr=1e-2, lr_final=1e-2, **kw
    )  # a constant rate: the schedule of a 3-step run differs from a 6-step one
    return dataclasses.replace(
        cfg, grid=dataclasses.replace(cfg.grid, resolutions=(8, 16), proposal_resolution=8, n_proposal=12, n_samples=6)
    )


def test_train_resume_is_exact_and_eval_runs(scene, tmp_path):
    straight = train_nerf(scene, tmp_path / "a", dataclasses.replace(_cfg(), steps=6, minutes=None), progress=False)
    half = train_nerf(scene, tmp_path / "b", dataclasses.replace(_cfg(), steps=3, minutes=None), progress=False)
    assert load_checkpoint(half / "checkpoint.pt")["step"] == 3
    train_nerf(scene, half, dataclasses.replace(_cfg(), steps=6, minutes=None), resume=True, progress=False)
    a, b = load_checkpoint(straight / "model.pt"), load_checkpoint(half / "model.pt")
    assert a["step"] == b["step"] == 6
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    cfg = json.loads((straight / "config.json").read_text())
    assert cfg["stage"] == "nerf" and cfg["config"]["field"] == "grid" and (straight / "normalization.json").is_file()
    res = evaluate_nerf(straight, "test")
    assert res["n"] == 3 and 0 < res["psnr"] < 60 and -1 <= res["ssim"] <= 1 and res["fps_80x60"] > 0
    r = load_nerf(straight)
    img = r.render(torch.eye(3, 4).unsqueeze(0), torch.tensor([[8.0, 8.0, 4.0, 3.0]]), (6, 8), torch.full((1, 10), 0.1))
    assert img.shape == (1, 3, 6, 8) and torch.all((img >= 0) & (img <= 1))


def test_cli_train_eval_render(scene, tmp_path, capsys):
    run = tmp_path / "grid"
    assert (
        main(
            [
                "nerf",
                "train",
                str(scene),
                "--out",
                str(run),
                "--appearance",
                "frame",
                "--steps",
                "2",
                "--size",
                "6",
                "8",
            ]
        )
        == 0
    )
    assert load_checkpoint(run / "model.pt")["field_spec"]["appearance"] == "frame"
    capsys.readouterr()
    assert main(["nerf", "eval", str(run), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(res) == {"psnr", "ssim", "fps_80x60", "n"} and res["n"] == 3
    assert main(["nerf", "render", str(run), "--out", str(tmp_path / "strips"), "--limit", "2"]) == 0
    assert len(list((tmp_path / "strips").glob("*.png"))) == 2


def test_mlp_field_trains_and_renders(scene, tmp_path):
    cfg = dataclasses.replace(_cfg(), field="mlp", mapping="auto", steps=2, minutes=None, rays_per_step=32)
    run = train_nerf(scene, tmp_path / "mlp", cfg, progress=False)
    spec = load_checkpoint(run / "model.pt")["field_spec"]
    assert spec["field"] == "mlp" and spec["mapping"] == "lookup"
    img = load_nerf(run).render(
        torch.eye(3, 4).unsqueeze(0), torch.tensor([[4.0, 4.0, 2.0, 1.5]]), (3, 4), torch.full((1, 10), 0.1)
    )
    assert img.shape == (1, 3, 3, 4) and torch.isfinite(img).all()


def test_ssim_identical_is_one_and_noise_lowers_it():
    x = torch.rand(2, 3, 16, 16, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(ssim(x, x), torch.ones(2), atol=1e-6)
    assert torch.all(ssim(x, (x + 0.3 * torch.rand_like(x)).clamp(0, 1)) < 0.95)


def test_grid_box_from_depth_is_inside_frustum_box_and_holds_cameras(scene):
    from dfnet.data.frames import load_frames
    from dfnet.data.loading import load_scene
    from dfnet.training.nerf_bounds import frustum_box, scene_box

    s = load_scene(scene)
    f = load_frames(s, "train", (6, 8))
    box, fr = scene_box(s, f, s.normalization).double(), frustum_box(f, s.normalization)
    centres = s.normalization.nerf_from_apr(f.world_from_cam_apr.double())[:, :, 3]
    assert torch.all(box[0] >= fr[0] - 1e-5) and torch.all(box[1] <= fr[1] + 1e-5)
    assert torch.all(centres >= box[0]) and torch.all(centres <= box[1])
    assert (box[1] - box[0]).prod() < (fr[1] - fr[0]).prod()  # the depth maps tighten it


def test_camera_override_is_kept_for_the_stages_built_on_the_run(scene, tmp_path):
    from dfnet.data.loading import load_scene
    from dfnet.data.normalization import Normalization

    k = (13.0, 13.5, 8.0, 6.0)
    run = train_nerf(scene, tmp_path / "k", dataclasses.replace(_cfg(intrinsics=k), steps=1), progress=False)
    norm = Normalization.load(run / "normalization.json")
    assert norm.intrinsics == k
    again = load_scene(scene, normalization=norm)  # what DFNet, DFNet_dm and localization read
    assert again.intrinsics.tolist() == [list(k)] * len(again)
    assert again.normalization.intrinsics == k
    assert load_scene(scene, normalization=norm, intrinsics=(9, 9, 8, 6)).intrinsics[0].tolist() == [9, 9, 8, 6]
    assert load_scene(scene).intrinsics[0].tolist() != list(k)


def test_sparsity_prior_lowers_density_where_no_ray_looks():
    from dfnet.models.nerfh.appearance import Appearance
    from dfnet.models.nerfh.grid import GridField, GridFieldConfig

    cfg = GridFieldConfig(resolutions=(8,), proposal_resolution=4, sparsity_weight=1.0, sparsity_points=256)
    field = GridField(Appearance("none", "lookup"), torch.tensor([[-1.0, -1, -1], [1, 1, 1]]), cfg)
    assert torch.equal(field.random_point_density(3), field.random_point_density(3))  # drawn from the step
    before = field.random_point_density(99).mean()
    opt = torch.optim.Adam(field.parameters(), lr=0.05)
    for step in range(20):
        opt.zero_grad()
        field.random_point_density(step).mean().backward()
        opt.step()
    assert field.random_point_density(99).mean() < 0.5 * before
