"""``--preset cpu`` of the three training stages and its resolution by ``--preset auto``."""

import pytest

from dfnet.cli.args import chosen_preset
from dfnet.models.dfnet import DFNetArch
from dfnet.training.dfnet_config import PRESETS as DFNET_PRESETS
from dfnet.training.dfnet_config import DfnetConfig
from dfnet.training.finetune_config import PRESETS as FINETUNE_PRESETS
from dfnet.training.nerf_config import PRESETS as NERF_PRESETS
from tests.data._fixtures import write_7scenes

ALL = {"nerf": NERF_PRESETS, "dfnet": DFNET_PRESETS, "finetune": FINETUNE_PRESETS}


@pytest.fixture
def real_scene(tmp_path):
    root = tmp_path / "7scenes"
    write_7scenes(root, {1: 3, 2: 2}, {"Train": [1], "Test": [2]}, intrinsics=(20.0, 20.0, 8.0, 6.0))
    return root


@pytest.mark.parametrize("stage", sorted(ALL))
def test_auto_is_cpu_for_real_data_without_a_gpu(stage, real_scene):
    assert chosen_preset(ALL[stage], "auto", real_scene, "cpu") == "cpu"
    assert chosen_preset(ALL[stage], "cpu", real_scene, "cpu") == "cpu"


def test_cpu_budgets_do_not_depend_on_a_shared_machine():
    nerf = NERF_PRESETS["cpu"]
    assert nerf.steps is not None and nerf.minutes is None and nerf.field == "grid"
    assert DFNET_PRESETS["cpu"].budget_clock == "process" and DFNET_PRESETS["cpu"].minutes is not None
    assert FINETUNE_PRESETS["cpu"].budget_clock == "process" and FINETUNE_PRESETS["cpu"].minutes is not None


def test_cpu_schedules_follow_the_budget_and_the_paper_presets_keep_the_plateau_rule():
    # a few tens of epochs: the plateau rule would barely lower the rate (docs/benchmarks.md, redkitchen-cosine)
    assert DFNET_PRESETS["cpu"].lr_schedule == DFNET_PRESETS["synthetic"].lr_schedule == "cosine"
    assert DFNET_PRESETS["7scenes"].lr_schedule == DFNET_PRESETS["cambridge"].lr_schedule == "plateau"


def test_demo_keeps_its_own_finetune_settings():
    assert FINETUNE_PRESETS["demo"].budget_clock == "wall" and FINETUNE_PRESETS["demo"].minutes == 1.5


def test_cpu_finetune_matches_the_middle_level_too_and_the_paper_the_finest_alone():
    # sequence3 of redkitchen (docs/benchmarks.md, "Measurements behind the defaults"); paper table 6(a)
    assert FINETUNE_PRESETS["cpu"].levels == (0, 1)
    assert FINETUNE_PRESETS["paper"].levels == FINETUNE_PRESETS["demo"].levels == (0,)


def test_paper_presets_stay_exact():
    assert DFNET_PRESETS["7scenes"] == DfnetConfig()
    assert DFNET_PRESETS["7scenes"].arch == DFNetArch() and DFNET_PRESETS["7scenes"].frozen_layers == 0
    for name in ("7scenes", "cambridge"):
        n = NERF_PRESETS[name]
        assert (n.field, n.size_hw, n.downscale, n.rays_per_step, n.ray_sampling, n.lr) == (
            "mlp",
            None,
            4,
            1536,
            "image",
            5e-4,
        )
