"""The model-based report figures from tiny real run folders (random-weight NeRF-H and DFNet on a floor scene)."""

import torch

from dfnet.checkpoint import save_checkpoint
from dfnet.data.loading import load_scene
from dfnet.evaluation.report import write_report
from dfnet.evaluation.report_renders import RenderFigureConfig
from dfnet.models.dfnet import DFNetArch, build_dfnet, model_payload
from dfnet.models.nerfh import build_field, load_nerf
from dfnet.runs import DfnetRun, NerfRun, write_run
from dfnet.training.dfnet_config import DfnetConfig
from dfnet.training.nerf_config import NerfTrainConfig
from tests.training.dfnet_fakes import HW, make_floor_scene


def make_runs(tmp_path):
    data = make_floor_scene(tmp_path / "scene", n_train=6, n_test=4)
    norm = load_scene(data).normalization
    nerf = tmp_path / "nerf"
    nerf.mkdir()
    spec = {
        "field": "grid",
        "appearance": "histogram",
        "aabb": [[-2, -2, -2], [2, 2, 2]],
        "grid": {
            "resolutions": [8],
            "channels": 4,
            "hidden": 8,
            "proposal_resolution": 8,
            "n_proposal": 8,
            "n_samples": 8,
        },
    }
    torch.manual_seed(0)
    save_checkpoint(nerf / "model.pt", {"field_spec": spec, "model": build_field(spec).state_dict()})
    norm.save(nerf / "normalization.json")
    write_run(NerfRun(path=nerf, config=NerfTrainConfig(size_hw=HW).to_dict(), data=data, hw=HW))
    dfnet = tmp_path / "dfnet"
    dfnet.mkdir()
    arch = DFNetArch(width_mult=0.125, adapt_channels=4, feature_channels=8)
    save_checkpoint(dfnet / "model.pt", model_payload(build_dfnet(arch)))
    norm.save(dfnet / "normalization.json")
    cfg = DfnetConfig(input_hw=HW, rvs_trans=0.1, rvs_rot_deg=5.0, rvs_d_max=0.1)
    write_run(DfnetRun(path=dfnet, config=cfg.to_dict(), data=data, nerf=nerf))
    return nerf, dfnet


def test_render_figures_from_run_folders(tmp_path):
    nerf, dfnet = make_runs(tmp_path)
    assert load_nerf(nerf).render(
        torch.eye(3, 4)[None], torch.tensor([[40.0, 40, 24, 16]]), HW, torch.full((1, 10), 0.1)
    ).shape == (1, 3, *HW)
    cfg = RenderFigureConfig(strip_frames=1, curve_points=3, curve_frames=1, rvs_samples=2)
    md = write_report([dfnet], tmp_path / "rep", render_config=cfg)  # the NeRF-H is found through the DFNet run
    text = md.read_text()
    for fig in ("renders", "features", "loss_vs_offset", "rvs_samples", "rvs_poses"):
        assert (tmp_path / "rep" / "figures" / f"{fig}.png").stat().st_size > 1000, fig
        assert f"figures/{fig}.png" in text
    assert "NeRF-W (frame code) column" in text  # listed as missing: no frame-code NeRF given
    assert "cannot load" not in text and "Error" not in text
