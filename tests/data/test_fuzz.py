"""Property-based fuzzing of every parser: garbled files may only raise DataError, naming a file of the dataset.

Each test writes one valid dataset, then hypothesis mutates one of its files (bytes: replace, insert,
delete, truncate; or text tokens swapped for nasty values; or JSON values swapped for random JSON)
and loads it again. Success is fine; any exception other than DataError fails the test.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dfnet.data.dfnet_setup import load_dfnet_setup
from dfnet.data.frames import load_frames
from dfnet.data.loading import load_scene
from dfnet.errors import DataError
from tests.data._fixtures import write_7scenes, write_colmap, write_dsac, write_llff, write_transforms

FUZZ = settings(
    max_examples=int(os.environ.get("DFNET_FUZZ_EXAMPLES", "25")),
    deadline=None,
    derandomize=os.environ.get("DFNET_FUZZ_RANDOM") is None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
NASTY = [
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1e400",
    "",
    "x",
    "0",
    "-1",
    "1e-320",
    "99999999999999999999999",
    "\x00",
    "sequence",
    "sequence99",
    "#",
    "\r\n",
    " ",
    "1 2",
    "-0",
    "1e5",
    "[]",
    "{}",
    "null",
    '"a"',
    "true",
]

op = st.tuples(
    st.sampled_from(["replace", "insert", "delete", "truncate", "token"]),
    st.floats(0, 1),
    st.binary(min_size=1, max_size=8),
    st.sampled_from(NASTY),
)


def mutate(data: bytes, ops) -> bytes:
    for kind, where, payload, token in ops:
        i = int(where * len(data))
        if kind == "replace":
            data = data[:i] + payload + data[i + len(payload) :]
        elif kind == "insert":
            data = data[:i] + payload + data[i:]
        elif kind == "delete":
            data = data[:i] + data[i + len(payload) :]
        elif kind == "truncate":
            data = data[:i]
        else:
            toks = data.split(b" ")
            if toks:
                toks[int(where * (len(toks) - 1))] = token.encode()
            data = b" ".join(toks)
    return data


json_value = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**20), 10**20) | st.floats(allow_nan=True) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=8,
)


def mutate_json(obj, path_choices: list[float], value):
    """Replace one value somewhere in ``obj`` (walking by the given choices) with ``value``."""
    if not isinstance(obj, dict | list) or not path_choices or not obj:
        return value
    keys = list(obj) if isinstance(obj, dict) else list(range(len(obj)))
    k = keys[int(path_choices[0] * (len(keys) - 1))]
    obj = dict(obj) if isinstance(obj, dict) else list(obj)
    obj[k] = mutate_json(obj[k], path_choices[1:], value)
    return obj


def check(root: Path, fn, *args, **kw) -> None:
    try:
        out = fn(*args, **kw)
        if hasattr(out, "splits") and "train" in out.splits and len(out.split("train")):
            load_frames(out, "train", 4)
    except DataError as e:
        p = e.path.resolve()
        assert p == root.resolve() or root.resolve() in p.parents, f"error names {p}, outside {root}"
        assert str(e.path) in str(e)


def fuzz_file(root: Path, rel: str, ops, fn, *args, **kw) -> None:
    path = root / rel
    original = path.read_bytes()
    try:
        path.write_bytes(mutate(original, ops))
        check(root, fn, *args, **kw)
    finally:
        path.write_bytes(original)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    write_7scenes(
        root / "7s", {1: 2, 2: 1}, {"Train": [1], "Test": [2]}, intrinsics=(20.0, 20.0, 8.0, 6.0), depth=True, hw=(8, 8)
    )
    write_dsac(root / "dsac", counts=(2, 1), hw=(8, 8))
    write_transforms(root / "ns", n=3, hw=(8, 8))
    write_colmap(root / "ct", binary=False, n=4)
    write_colmap(root / "cb", binary=True, n=4)
    write_llff(root / "llff", n=3, hw=(8, 8))
    cam = root / "camb"
    cam.mkdir()
    (cam / "dataset_train.txt").write_text(
        "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"
        "seq1/frame00001.png 1.0 2.0 3.0 0.7071 0.7071 0.0 0.0\n"
        "seq1/frame00002.png 1.5 2.0 3.0 1.0 0.0 0.0 0.0\n"
    )
    (cam / "reconstruction.nvm").write_text(
        "NVM_V3\n\n2\nseq1/frame00001.jpg 1600 1 0 0 0 1 2 3 0 0\n"
        "seq1/frame00002.jpg 1610 1 0 0 0 1.5 2 3 0 0\n1\n0 0 9 1 2 3 1 0 0 1 1\n"
    )
    setup = root / "setup"
    setup.mkdir()
    (setup / "pose_avg_stats.txt").write_text("1 0 0 0.5\n0 1 0 0.2\n0 0 1 0.1\n")
    (setup / "world_setup.json").write_text(
        json.dumps({"near": 0, "far": 2, "pose_scale": 0.5, "pose_scale2": 1, "move_all_cam_vec": [0, 0, 0.5]})
    )
    return root


SEVEN = [
    "TrainSplit.txt",
    "seq-01/frame-000001.pose.txt",
    "camera-intrinsics.txt",
    "seq-01/frame-000000.color.png",
    "seq-01/frame-000000.depth.png",
]


@FUZZ
@given(rel=st.sampled_from(SEVEN), ops=st.lists(op, min_size=1, max_size=3))
def test_fuzz_7scenes(base, rel, ops):
    fuzz_file(base / "7s", rel, ops, load_scene, base / "7s")


@FUZZ
@given(rel=st.sampled_from(["dataset_train.txt", "reconstruction.nvm"]), ops=st.lists(op, min_size=1, max_size=3))
def test_fuzz_cambridge(base, rel, ops):
    fuzz_file(base / "camb", rel, ops, load_scene, base / "camb")


@FUZZ
@given(
    rel=st.sampled_from(
        ["train/poses/seq1_frame00000.txt", "train/calibration/seq2_frame00001.txt", "test/rgb/seq1_frame00000.png"]
    ),
    ops=st.lists(op, min_size=1, max_size=3),
)
def test_fuzz_dsac(base, rel, ops):
    fuzz_file(base / "dsac", rel, ops, load_scene, base / "dsac")


@FUZZ
@given(ops=st.lists(op, min_size=1, max_size=3))
def test_fuzz_transforms_bytes(base, ops):
    fuzz_file(base / "ns", "transforms.json", ops, load_scene, base / "ns")


@FUZZ
@given(choices=st.lists(st.floats(0, 1), max_size=4), value=json_value)
def test_fuzz_transforms_values(base, choices, value):
    path = base / "ns" / "transforms.json"
    original = path.read_text()
    try:
        path.write_text(json.dumps(mutate_json(json.loads(original), choices, value)))
        check(base / "ns", load_scene, base / "ns")
    finally:
        path.write_text(original)


@FUZZ
@given(rel=st.sampled_from(["cameras.txt", "images.txt", "points3D.txt"]), ops=st.lists(op, min_size=1, max_size=3))
def test_fuzz_colmap_text(base, rel, ops):
    fuzz_file(base / "ct", f"sparse/0/{rel}", ops, load_scene, base / "ct")


@FUZZ
@given(rel=st.sampled_from(["cameras.bin", "images.bin", "points3D.bin"]), ops=st.lists(op, min_size=1, max_size=3))
def test_fuzz_colmap_binary(base, rel, ops):
    fuzz_file(base / "cb", f"sparse/0/{rel}", ops, load_scene, base / "cb")


@FUZZ
@given(ops=st.lists(op, min_size=1, max_size=3))
def test_fuzz_llff_bytes(base, ops):
    fuzz_file(base / "llff", "poses_bounds.npy", ops, load_scene, base / "llff")


@FUZZ
@given(i=st.integers(0, 50), value=st.sampled_from([np.nan, np.inf, -1.0, 0.0, 1e308, -1e-300, 5.0]))
def test_fuzz_llff_values(base, i, value):
    path = base / "llff" / "poses_bounds.npy"
    original = path.read_bytes()
    try:
        arr = np.load(path)
        arr.flat[i] = value
        np.save(path, arr)
        check(base / "llff", load_scene, base / "llff")
    finally:
        path.write_bytes(original)


@FUZZ
@given(rel=st.sampled_from(["pose_avg_stats.txt", "world_setup.json"]), ops=st.lists(op, min_size=1, max_size=3))
def test_fuzz_dfnet_setup(base, rel, ops):
    fuzz_file(base / "setup", rel, ops, load_dfnet_setup, base / "setup")


@FUZZ
@given(choices=st.lists(st.floats(0, 1), max_size=2), value=json_value)
def test_fuzz_world_setup_values(base, choices, value):
    path = base / "setup" / "world_setup.json"
    original = path.read_text()
    try:
        path.write_text(json.dumps(mutate_json(json.loads(original), choices, value)))
        check(base / "setup", load_dfnet_setup, base / "setup")
    finally:
        path.write_text(original)


def test_fuzz_fixture_is_valid(base):
    """The unmutated datasets load (so the fuzz tests start from valid input)."""
    for name in ("7s", "dsac", "ns", "ct", "cb", "llff", "camb"):
        assert len(load_scene(base / name)) > 0
    assert load_dfnet_setup(base / "setup").source == "dfnet-setup"
    shutil.copytree(base / "7s", base / "7s-copy")
    assert len(load_frames(load_scene(base / "7s-copy"), "train")) == 2
