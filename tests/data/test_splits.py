from pathlib import Path

import numpy as np
import pytest

from dfnet.data.loading import load_scene, require_split
from dfnet.data.normalization import Normalization
from dfnet.data.scene import Scene
from dfnet.data.splits import SPLIT_RULES, apply_split_rule, evenly_spread, hold_out_every
from dfnet.errors import ConfigError, DataError
from tests.data._fixtures import write_7scenes, write_colmap, write_llff


def _scene(names: tuple[str, ...]) -> Scene:
    n = len(names)
    return Scene(
        root=Path("/x"),
        format="llff",
        names=names,
        world_from_cam_raw=np.tile(np.eye(3, 4), (n, 1, 1)),
        intrinsics=np.ones((n, 4)),
        image_hw=np.full((n, 2), 4),
        splits={},
        normalization=Normalization.identity(),
    )


def test_llff_rule_on_a_capture_without_split_files(tmp_path):
    write_colmap(tmp_path, binary=False, n=5)  # only the split 'all'
    scene = load_scene(tmp_path)
    with pytest.raises(DataError, match="--split-rule llff"):
        require_split(scene, "train")
    s = apply_split_rule(scene, "llff")
    assert s.split("test").tolist() == [0] and s.split("train").tolist() == [1, 2, 3, 4]
    assert s.split("all").tolist() == list(range(5))


def test_llff_rule_is_the_llff_convention():
    """LLFF / NeRF: ``i_test = np.arange(n)[::llffhold]`` with llffhold = 8, the rest train (here in name order)."""
    n = 20
    names = tuple(f"img{i:03d}.png" for i in np.random.default_rng(0).permutation(n))
    s = apply_split_rule(_scene(names), "llff")
    order = np.argsort(np.asarray(names))
    assert s.split("test").tolist() == sorted(order[::8].tolist())
    assert s.split("train").tolist() == sorted(np.delete(order, np.arange(0, n, 8)).tolist())
    assert sorted(names[i] for i in s.split("test")) == ["img000.png", "img008.png", "img016.png"]
    s3 = hold_out_every(_scene(names), 3)
    assert sorted(names[i] for i in s3.split("test")) == [f"img{i:03d}.png" for i in range(0, n, 3)]
    with pytest.raises(ConfigError):
        hold_out_every(_scene(names), 1)


def test_even_odd_and_files_rules(tmp_path):
    write_7scenes(tmp_path, {1: 4}, splits={"train": [1], "test": [1]})
    scene = load_scene(tmp_path)
    assert apply_split_rule(scene, "files") is scene
    s = apply_split_rule(scene, "even-odd")
    assert s.split("train").tolist() == [0, 2] and s.split("test").tolist() == [1, 3]


def test_unknown_rule_lists_the_rules(tmp_path):
    write_llff(tmp_path)
    with pytest.raises(ConfigError, match="files, even-odd, llff"):
        apply_split_rule(load_scene(tmp_path), "every-3")
    assert SPLIT_RULES == ("files", "even-odd", "llff")


def test_evenly_spread_includes_both_ends_rounds_exactly_and_caps_at_n():
    assert evenly_spread(200, 20)[:3] == [0, 10, 21] and evenly_spread(200, 20)[-1] == 199
    # 9 / 4 = 2.25, 4.5 and 6.75: the exact half goes to the even 4, wherever float error would put it
    assert evenly_spread(10, 5) == [0, 2, 4, 7, 9]
    assert evenly_spread(3, 8) == [0, 1, 2]
    assert evenly_spread(7, 1) == [0] and evenly_spread(0, 4) == []
    for n, k in ((100, 20), (700, 20), (80, 8), (26, 23)):
        picks = evenly_spread(n, k)
        assert len(picks) == k and picks == sorted(set(picks))
        # within half a step of the ideal positions
        assert np.allclose(picks, np.linspace(0, n - 1, k), atol=0.5)
