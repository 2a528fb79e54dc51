"""Each bad-input case raises a DataError naming the file (and line or frame) and what was expected."""

import json
import re
import shutil

import numpy as np
import pytest

from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.errors import DataError
from tests.data._fixtures import SHARED, write_7scenes, write_dsac, write_pose4x4, write_transforms

FOX = SHARED / "instant-ngp-fox"


@pytest.fixture
def seven(tmp_path):
    write_7scenes(tmp_path, {1: 3, 2: 2}, {"Train": [1], "Test": [2]})
    return tmp_path


def _raises(match, fn, *args, **kw):
    with pytest.raises(DataError, match=match) as e:
        fn(*args, **kw)
    return e.value


def test_missing_split(seven):
    (seven / "TestSplit.txt").unlink()
    s = load_scene(seven)
    err = _raises(r"no split 'test' \(expected .*TestSplit.txt\)", load_frames, s, "test")
    assert "['all', 'train']" in str(err)


def test_empty_split_file(seven):
    (seven / "TestSplit.txt").write_text("\r\n# only a comment\r\n\r\n")
    err = _raises(r"TestSplit.txt: split file is empty", load_scene, seven)
    assert err.path.name == "TestSplit.txt"


def test_split_tolerates_comments_blank_lines_crlf(seven):
    (seven / "TrainSplit.txt").write_text("# train\r\n\r\nsequence1\r\n\r\n", newline="")
    assert len(load_scene(seven).split("train")) == 3


def test_malformed_split_line(seven):
    (seven / "TrainSplit.txt").write_text("sequence1\nseq two\n")
    _raises(r"TrainSplit.txt:2: expected a line 'sequenceN', found 'seq two'", load_scene, seven)


def test_split_names_missing_sequence(seven):
    (seven / "TestSplit.txt").write_text("sequence2\nsequence7\n")
    _raises(r"TestSplit.txt:2: names sequence7 but there is no folder .*seq-07", load_scene, seven)


def test_image_without_pose(seven):
    (seven / "seq-01" / "frame-000001.pose.txt").unlink()
    _raises(r"frame-000001.color.png: image without a pose: expected .*frame-000001.pose.txt", load_scene, seven)


def test_pose_without_image(seven):
    (seven / "seq-02" / "frame-000001.color.png").unlink()
    _raises(r"seq-02/frame-000001.pose.txt: pose without an image", load_scene, seven)


def test_dsac_pose_without_image(tmp_path):
    write_dsac(tmp_path)
    next((tmp_path / "test" / "rgb").iterdir()).unlink()
    _raises(r"poses/.*\.txt: pose without an image", load_scene, tmp_path)


@pytest.mark.parametrize("kind", ["truncated", "garbage"])
def test_corrupt_image_on_decode(seven, kind):
    p = seven / "seq-01" / "frame-000002.color.png"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2] if kind == "truncated" else data[:16] + b"\x00garbage" * 10)
    s = load_scene(seven)
    err = _raises(r"frame-000002.color.png: frame \d+ of split 'train': cannot decode image", load_frames, s, "train")
    assert err.path == p


@pytest.mark.parametrize(
    "text,match",
    [
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0\n", r"expected 12 or 16 numbers, found 15"),
        ("1 0 0 0\n0 1 0 0\n0 0 1 nan\n0 0 0 1\n", r":3: expected a finite value"),
        ("1 0 0 0\n0 1 0 0\n0 0 1 inf\n0 0 0 1\n", r":3: expected a finite value"),
        ("1 0 0 0\n0 1 0 0\n0 0 x 0\n0 0 0 1\n", r":3: expected a number, found 'x'"),
        ("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", r"rotation is not one|not a rotation"),
        ("-1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", r"not a rotation .*det = -1"),
    ],
)
def test_bad_pose_file(seven, text, match):
    p = seven / "seq-01" / "frame-000001.pose.txt"
    p.write_text(text)
    err = _raises(match, load_scene, seven)
    assert err.path == p


def test_rotation_tolerance(seven):
    p = seven / "seq-01" / "frame-000000.pose.txt"
    pose = np.eye(3, 4)
    pose[0, 0] = 1.004  # |R^T R - I| = 0.008 <= 1e-2: accepted as a (noisy) rotation
    write_pose4x4(p, pose)
    load_scene(seven)
    pose[0, 0] = 1.006  # 0.012 > 1e-2
    write_pose4x4(p, pose)
    _raises(r"max \|R\^T R - I\| = 0.012", load_scene, seven)


def test_cambridge_field_count(tmp_path):
    lines = [
        "Visual Landmark Dataset V1",
        "ImageFile, Camera Position [X Y Z W P Q R]",
        "",
        "seq1/frame00001.png 1 2 3 1 0 0 0",
        "seq1/frame00002.png 1 2 3 1 0 0",
    ]
    (tmp_path / "dataset_train.txt").write_text("\n".join(lines) + "\n")
    _raises(r"dataset_train.txt:5: expected 8 fields 'ImageFile X Y Z W P Q R', found 7", load_scene, tmp_path)
    lines[-1] = "seq1/frame00002.png 1 2 3 0 0 0 0"
    (tmp_path / "dataset_train.txt").write_text("\n".join(lines) + "\n")
    _raises(r"dataset_train.txt:5: expected a unit quaternion", load_scene, tmp_path)


def test_transforms_missing_images(tmp_path):
    write_transforms(tmp_path, n=5, missing=(1, 3))
    err = _raises(
        r"transforms.json: 2 of 5 frames name missing images: images/f1.png, images/f3.png", load_scene, tmp_path
    )
    assert err.path.name == "transforms.json"
    s = load_scene(tmp_path, skip_missing=True)
    assert s.names == ("images/f0.png", "images/f2.png", "images/f4.png")


@pytest.mark.skipif(not FOX.exists(), reason="shared data absent")
def test_fox_lists_missing_files(caplog):
    err = _raises(r"17 of 67 frames name missing images", load_scene, FOX)
    frames = json.loads((FOX / "transforms.json").read_text())["frames"]
    missing = [f["file_path"] for f in frames if not (FOX / f["file_path"]).exists()]
    assert len(missing) == 17 and all(m in str(err) for m in missing)
    with caplog.at_level("WARNING"):
        assert len(load_scene(FOX, skip_missing=True)) == 50
    assert "17 of 67 frames name missing images; skipping them" in caplog.text


def test_unknown_layout_lists_what_was_looked_for(tmp_path):
    err = _raises(r"unrecognised dataset layout; looked for: ", load_scene, tmp_path)
    for what in ("dataset_train.txt", "transforms.json", "cameras.{txt,bin}", "poses_bounds.npy", "Split.txt"):
        assert what in str(err)
    _raises(r"dataset folder not found", load_scene, tmp_path / "nope")


def test_unreadable_text(seven):
    (seven / "TrainSplit.txt").write_bytes(b"sequence1\n\xff\xfe\n")
    _raises(r"TrainSplit.txt: not a UTF-8 text file", load_scene, seven)
    shutil.rmtree(seven / "seq-02")
    assert re.search("seq-02", str(_raises(r"TestSplit", load_scene, seven)))


def test_pose_bottom_row(seven):
    p = seven / "seq-02" / "frame-000000.pose.txt"
    p.write_text("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0.5 1\n")
    _raises(r"frame-000000.pose.txt:4: expected the last row of a 4x4 pose to be 0 0 0 1", load_scene, seven)


def test_dsac_image_without_pose(tmp_path):
    write_dsac(tmp_path)
    next((tmp_path / "train" / "poses").iterdir()).unlink()
    _raises(r"rgb/.*\.png: image without a pose: expected .*poses/", load_scene, tmp_path)
