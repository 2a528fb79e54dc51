import json

import pytest

from dfnet.cli.main import main
from tests.data._fixtures import SHARED, write_7scenes

STAIRS = SHARED / "7scenes-stairs-sample"


def _info(capsys, *args):
    assert main(["data", "info", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.skipif(not STAIRS.exists(), reason="shared data absent")
def test_info_stairs(capsys):
    info = _info(capsys, STAIRS)
    assert info["format"] == "7scenes"
    assert info["splits"] == {"test": 6, "train": 6, "all": 12}
    assert info["image_size"] == [480, 640]
    assert info["problems"] == []
    assert 0 < info["test_to_train_median_m"] < 2


def test_info_fixture_values(tmp_path, capsys):
    write_7scenes(tmp_path, {1: 2, 2: 1}, {"Train": [1], "Test": [2]}, intrinsics=(20.0, 20.0, 8.0, 6.0))
    info = _info(capsys, tmp_path)
    assert info["intrinsics"] == [20.0, 20.0, 8.0, 6.0] and info["image_size"] == [12, 16]
    from dfnet.data.loading import load_scene

    s = load_scene(tmp_path)
    import numpy as np

    c = s.world_from_cam_raw[:, :, 3]
    test, train = c[s.split("test")], c[s.split("train")]
    want = np.linalg.norm(train - test[0], axis=1).min()
    assert info["test_to_train_median_m"] == pytest.approx(want)
    assert main(["data", "info", str(tmp_path)]) == 0
    assert "test -> nearest train camera" in capsys.readouterr().out


def test_info_error_exit_code(tmp_path, capsys):
    (tmp_path / "x.txt").write_text("hello")
    assert main(["data", "info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unrecognised dataset layout" in err and "7-Scenes" in err and "transforms.json" in err


def test_info_reports_problems(tmp_path):
    from dfnet.data.inspect import problems
    from dfnet.data.loading import load_scene

    write_7scenes(tmp_path, {1: 2, 2: 1}, {"Train": [1], "Test": [1, 2]}, intrinsics=(20.0, 20.0, 80.0, 6.0))
    found = problems(load_scene(tmp_path))
    assert "2 frames are in both train and test" in found
    assert "3 frames have the principal point outside the image (e.g. seq-01/frame-000000.color.png)" in found
