"""The one config dialect: from_dict / to_dict / override / preset for every stage, and ``--preset auto``."""

import json

import pytest

from dfnet.config import auto_preset, preset
from dfnet.data.scene import scene_kind
from dfnet.errors import ConfigError
from dfnet.models.dfnet import DFNetArch
from dfnet.pipeline.demo import DEMO_PRESETS, DemoConfig
from dfnet.training.dfnet_config import PRESETS as DFNET_PRESETS
from dfnet.training.dfnet_config import DfnetConfig
from dfnet.training.finetune_config import PRESETS as FINETUNE_PRESETS
from dfnet.training.finetune_config import FinetuneConfig
from dfnet.training.nerf_config import PRESETS as NERF_PRESETS
from dfnet.training.nerf_config import NerfTrainConfig

STAGES = [
    (NERF_PRESETS, NerfTrainConfig),
    (DFNET_PRESETS, DfnetConfig),
    (FINETUNE_PRESETS, FinetuneConfig),
    (DEMO_PRESETS, DemoConfig),
]


@pytest.mark.parametrize("presets,cls", STAGES)
def test_every_preset_round_trips_through_json(presets, cls):
    for name, cfg in presets.items():
        back = cls.from_dict(json.loads(json.dumps(cfg.to_dict())))
        assert back == cfg, name  # lists back to tuples, nested configs rebuilt
        assert preset(presets, name) == cfg


@pytest.mark.parametrize("presets,cls", STAGES)
def test_unknown_keys_and_presets_raise_the_same_error(presets, cls):
    with pytest.raises(ConfigError, match="'bogus_option'"):
        cls.from_dict({"bogus_option": 1})
    with pytest.raises(ConfigError, match="bogus_option"):
        next(iter(presets.values())).override(bogus_option=1)
    with pytest.raises(ConfigError) as e:
        preset(presets, "nope")
    assert "'nope'" in str(e.value) and all(name in str(e.value) for name in presets)


def test_missing_keys_take_defaults_and_nested_configs_are_rebuilt():
    cfg = NerfTrainConfig.from_dict({"size_hw": [6, 8], "grid": {"resolutions": [8, 16]}})
    assert cfg.size_hw == (6, 8) and cfg.grid.resolutions == (8, 16) and cfg.grid.channels == 8
    assert cfg.lr == NerfTrainConfig().lr


def test_finetune_drops_only_its_retired_option():
    cfg = FinetuneConfig.from_dict({"target_refine_steps": 5, "levels": [0, 1], "lr": 2e-5})
    assert cfg.levels == (0, 1) and cfg.lr == 2e-5
    with pytest.raises(ConfigError, match="target_refine"):
        NerfTrainConfig.from_dict({"target_refine_steps": 5})


def test_dfnet_config_holds_one_arch_and_reads_old_flat_folders():
    old = {
        "backbone": "efficientnet_b0",
        "width_mult": 0.5,
        "adapt_channels": 8,
        "feature_channels": 16,
        "input_hw": [60, 80],
        "levels": [0, 2],
    }  # a config.json 'config' as DFNet runs have always written it
    cfg = DfnetConfig.from_dict(old)
    assert cfg.arch == DFNetArch("efficientnet_b0", 0.5, 8, 16) and cfg.input_hw == (60, 80) and cfg.levels == (0, 2)
    d = cfg.to_dict()
    assert "arch" not in d and d["backbone"] == "efficientnet_b0" and d["width_mult"] == 0.5  # the same JSON keys
    assert DfnetConfig.from_dict({"arch": {"width_mult": 0.25}}).arch.width_mult == 0.25
    assert DfnetConfig.from_dict({"width_mult": 0.25}).arch == DFNetArch(width_mult=0.25)  # the rest default
    s = preset(DFNET_PRESETS, "synthetic", backbone="efficientnet_b0", lr=None)
    assert s.arch.backbone == "efficientnet_b0" and s.arch.width_mult == 0.25 and s.lr == DFNET_PRESETS["synthetic"].lr


def test_nerf_switch_to_mlp_takes_mlp_rates():
    mlp = preset(NERF_PRESETS, "synthetic", field="mlp")
    assert mlp.field == "mlp" and mlp.lr == 5e-4
    assert preset(NERF_PRESETS, "synthetic", field="mlp", lr=1e-3).lr == 1e-3
    assert preset(NERF_PRESETS, "synthetic", minutes=None).minutes == NERF_PRESETS["synthetic"].minutes


@pytest.mark.parametrize(
    "presets,kind,cuda,expected",
    [
        (NERF_PRESETS, "synthetic", False, "synthetic"),
        (NERF_PRESETS, "7scenes", True, "7scenes"),
        (NERF_PRESETS, "7scenes", False, "7scenes"),  # without a 'cpu' preset: today's choice
        (NERF_PRESETS, "cambridge", True, "cambridge"),
        (NERF_PRESETS, "other", True, "7scenes"),
        (DFNET_PRESETS, "synthetic", True, "synthetic"),
        (DFNET_PRESETS, "cambridge", False, "cambridge"),
        (DFNET_PRESETS, "7scenes", False, "7scenes"),
        (FINETUNE_PRESETS, "synthetic", True, "cpu"),
        (FINETUNE_PRESETS, "7scenes", False, "cpu"),
        (FINETUNE_PRESETS, "cambridge", True, "paper"),
    ],
)
def test_auto_preset(presets, kind, cuda, expected):
    if kind != "synthetic" and not cuda and "cpu" in presets:
        expected = "cpu"  # real data without a GPU: the stage's CPU preset, once it has one
    assert auto_preset(presets, kind, cuda) == expected


def test_auto_preset_takes_a_cpu_preset_for_real_data_without_a_gpu():
    presets = {**DFNET_PRESETS, "cpu": DFNET_PRESETS["synthetic"]}
    assert auto_preset(presets, "7scenes", False) == "cpu"
    assert auto_preset(presets, "cambridge", False) == "cpu"
    assert auto_preset(presets, "cambridge", True) == "cambridge"
    assert auto_preset(presets, "synthetic", False) == "synthetic"


def test_scene_kind(tmp_path):
    assert scene_kind("7scenes", tmp_path) == "7scenes"
    assert scene_kind("dsacstar", tmp_path) == scene_kind("cambridge", tmp_path) == "cambridge"
    assert scene_kind("colmap", tmp_path) == "other"
    (tmp_path / "scene.json").write_text("{}")
    assert scene_kind("7scenes", tmp_path) == "synthetic"
