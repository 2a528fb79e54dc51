"""The CLI's choices come from the config modules, read only when a command needs them."""

import subprocess
import sys
import typing

import pytest

from dfnet.cli.args import Choices
from dfnet.cli.main import build_parser, discover_commands, main
from dfnet.data.splits import SplitRule
from dfnet.training.dfnet_config import PRESETS as DFNET_PRESETS
from dfnet.training.finetune_config import PRESETS as FINETUNE_PRESETS
from dfnet.training.nerf_config import PRESETS as NERF_PRESETS


def _option(path: tuple[str, ...], dest: str):
    parser = build_parser(discover_commands())
    for word in path:
        sub = next(a for a in parser._actions if a.dest.startswith("cmd"))
        parser = sub.choices[word]
    return next(a for a in parser._actions if a.dest == dest)


@pytest.mark.parametrize(
    "path,presets", [(("nerf", "train"), NERF_PRESETS), (("train",), DFNET_PRESETS), (("finetune",), FINETUNE_PRESETS)]
)
def test_every_stage_has_preset_auto_from_its_presets(path, presets):
    opt = _option(path, "preset")
    assert opt.default == "auto" and list(opt.choices) == ["auto", *presets]


@pytest.mark.parametrize("path", [("nerf", "train"), ("train",), ("finetune",), ("eval",)])
def test_every_stage_has_the_split_rules(path):
    assert list(_option(path, "split_rule").choices) == list(typing.get_args(SplitRule))


def test_choices_from_a_config_field():
    c = Choices("dfnet.training.nerf_config:NerfTrainConfig.field")
    assert list(c) == ["grid", "mlp"] and "mlp" in c and "x" not in c and len(c) == 2


def test_bad_choice_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        main(["nerf", "train", "data", "--out", "x", "--preset", "nope"])
    assert e.value.code == 2 and "invalid choice: 'nope'" in capsys.readouterr().err


def test_top_level_help_imports_no_library():
    code = (
        "import sys; from dfnet.cli.main import build_parser, discover_commands; "
        "build_parser(discover_commands()); assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_multi_number_options_need_one_value_per_name(tmp_path, capsys):
    out = str(tmp_path / "run")
    for argv, message in [
        (["nerf", "train", str(tmp_path), "--out", out, "--size", "6"], "--size takes 2 numbers (H W), got [6]"),
        (
            ["nerf", "train", str(tmp_path), "--out", out, "--intrinsics", "525", "525", "320"],
            "--intrinsics takes 4 numbers (fx fy cx cy), got [525.0, 525.0, 320.0]",
        ),
        (["retrieval", str(tmp_path), "--out", out, "--size", "6", "8", "10"], "--size takes 2 numbers (H W)"),
    ]:
        assert main(argv) != 0
        assert message in capsys.readouterr().err
