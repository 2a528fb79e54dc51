"""The embedded synthetic scene: determinism, file formats, exact geometry, exposure and transients."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from dfnet.data.synthetic import make_scene
from dfnet.data.synthetic.writer import format_7scenes_number

SMALL = dict(height=30, width=40, n_train=24, n_test=12, n_unlabeled=8, seed=3)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return make_scene(tmp_path_factory.mktemp("synthetic") / "room", **SMALL)


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "scene.json"
    }


def test_layout_and_split_files(scene: Path):
    assert (scene / "TrainSplit.txt").read_text() == "sequence1\n"
    assert (scene / "TestSplit.txt").read_text() == "sequence2\n"
    assert (scene / "UnlabeledSplit.txt").read_text() == "sequence3\n"
    for seq, n in (("seq-01", 24), ("seq-02", 12), ("seq-03", 8)):
        for kind in ("color.png", "depth.png", "pose.txt"):
            assert len(list((scene / seq).glob(f"frame-*.{kind}"))) == n
    assert not list(scene.parent.glob("room.tmp-*"))
    k = np.loadtxt(scene / "camera-intrinsics.txt")
    np.testing.assert_allclose(k, [[585 * 40 / 640, 0, 20], [0, 585 * 40 / 640, 15], [0, 0, 1]])
    with Image.open(scene / "seq-01/frame-000000.color.png") as im:
        assert (im.mode, im.size) == ("RGB", (40, 30))
    with Image.open(scene / "seq-01/frame-000000.depth.png") as im:
        assert im.size == (40, 30) and np.asarray(im).dtype == np.uint16


def test_deterministic_bytes(scene: Path, tmp_path: Path):
    again = make_scene(tmp_path / "again", **SMALL)
    assert _files(again) == _files(scene)
    other = make_scene(tmp_path / "other", **{**SMALL, "seed": 4})
    assert _files(other)["seq-01/frame-000000.color.png"] != _files(scene)["seq-01/frame-000000.color.png"]


def test_7scenes_number_format():
    assert format_7scenes_number(0.70352107) == "  7.0352107e-001"
    assert format_7scenes_number(-0.63492483) == " -6.3492483e-001"
    assert format_7scenes_number(1.0) == "  1.0000000e+000"
    assert format_7scenes_number(0.0) == "  0.0000000e+000"
