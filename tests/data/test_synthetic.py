"""The embedded synthetic scene: determinism, file formats, exact geometry, exposure and transients."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from dfnet.data.synthetic import make_scene
from dfnet.data.synthetic import writer as writer_mod
from dfnet.data.synthetic.exposure import TEST_EXPOSURE, TRAIN_EXPOSURE, apply_exposure, exposure_schedule
from dfnet.data.synthetic.layout import ROOM_HI, ROOM_LO, Box, Cylinder, Sphere, default_layout
from dfnet.data.synthetic.noise import NoiseBank
from dfnet.data.synthetic.render import render_frames, render_rays
from dfnet.data.synthetic.trajectory import (
    TEST_VISIT,
    TRAIN_PATH,
    UNLABELED_VISIT,
    Revisit,
    follow_path,
    look_rotation,
    revisit_path,
)
from dfnet.data.synthetic.writer import format_7scenes_number, scene_assets, sequence_poses
from dfnet.errors import ConfigError

SMALL = dict(height=30, width=40, n_train=24, n_test=12, n_unlabeled=8, seed=3, device="cpu")
SEQS = (("seq-01", "train", 24), ("seq-02", "test", 12), ("seq-03", "unlabeled", 8))

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return make_scene(tmp_path_factory.mktemp("synthetic") / "room", **SMALL)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _meta(scene: Path) -> dict:
    return json.loads((scene / "scene.json").read_text())


def _poses(scene: Path, seq: str) -> np.ndarray:
    return np.stack([np.loadtxt(p) for p in sorted((scene / seq).glob("frame-*.pose.txt"))])


def test_layout_and_split_files(scene: Path):
    assert (scene / "TrainSplit.txt").read_text() == "sequence1\n"
    assert (scene / "TestSplit.txt").read_text() == "sequence2\n"
    assert (scene / "UnlabeledSplit.txt").read_text() == "sequence3\n"
    for seq, _, n in SEQS:
        for kind in ("color.png", "depth.png", "pose.txt"):
            names = sorted(p.name for p in (scene / seq).glob(f"frame-*.{kind}"))
            assert names == [f"frame-{i:06d}.{kind}" for i in range(n)]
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
    other = make_scene(tmp_path / "other", **{**SMALL, "n_train": 2, "n_test": 1, "n_unlabeled": 0, "seed": 4})
    first = "seq-01/frame-000000.color.png"
    assert (other / first).read_bytes() != (scene / first).read_bytes()
    assert not (other / "UnlabeledSplit.txt").exists()


def test_7scenes_number_format(scene: Path):
    assert format_7scenes_number(0.70352107) == "  7.0352107e-001"
    assert format_7scenes_number(-0.63492483) == " -6.3492483e-001"
    assert format_7scenes_number(1.0) == "  1.0000000e+000"
    assert format_7scenes_number(0.0) == "  0.0000000e+000"
    lines = (scene / "seq-01/frame-000000.pose.txt").read_bytes().split(b"\r\n")
    assert len(lines) == 5 and lines[-1] == b"" and all(len(x.split(b"\t")) == 5 for x in lines[:4])


def test_poses_are_rigid_and_inside_the_room(scene: Path):
    for seq, _, n in SEQS:
        m = _poses(scene, seq)
        assert m.shape == (n, 4, 4)
        np.testing.assert_allclose(m[:, 3], np.tile([0.0, 0, 0, 1], (n, 1)))
        r = m[:, :3, :3]
        np.testing.assert_allclose(r.transpose(0, 2, 1) @ r, np.tile(np.eye(3), (n, 1, 1)), atol=1e-6)
        np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-6)
        assert (m[:, :3, 3] > np.array(ROOM_LO) + 0.6).all() and (m[:, :3, 3] < np.array(ROOM_HI) - 0.6).all()
        assert (np.abs(m[:, :2, 3]) < (1.7, 1.4)).all()  # the furniture-free floor (layout.default_layout)
        # OpenCV axes: the image's "down" (camera +y) points roughly down in the z-up world
        assert (m[:, 2, 1] < -0.7).all()


def _surface_distance(p: np.ndarray) -> np.ndarray:
    """Distance (N,) from points (N, 3) to the nearest surface of the room or its furniture (written from scratch)."""
    lo, hi = np.array(ROOM_LO), np.array(ROOM_HI)
    best = np.minimum(np.abs(p - lo), np.abs(hi - p)).min(1)
    for q in default_layout():
        if isinstance(q, Box):
            a = math.radians(q.yaw_deg)
            rot = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
            local = np.abs((p - np.array(q.center)) @ rot) - np.array(q.half)
            sdf = np.linalg.norm(np.maximum(local, 0), axis=1) + np.minimum(local.max(1), 0)
        elif isinstance(q, Cylinder):
            radial = np.hypot(p[:, 0] - q.center_xy[0], p[:, 1] - q.center_xy[1]) - q.radius
            half = (q.z1 - q.z0) / 2
            axial = np.abs(p[:, 2] - (q.z0 + half)) - half
            e = np.stack([radial, axial], 1)
            sdf = np.linalg.norm(np.maximum(e, 0), axis=1) + np.minimum(e.max(1), 0)
        else:
            assert isinstance(q, Sphere)
            sdf = np.linalg.norm(p - np.array(q.center), axis=1) - q.radius
        best = np.minimum(best, np.abs(sdf))
    return best


def _backproject(scene: Path, seq: str, i: int) -> tuple[np.ndarray, np.ndarray]:
    """World points (H*W, 3) of a frame's depth pixels, and those points in the camera frame."""
    k = np.loadtxt(scene / "camera-intrinsics.txt")
    pose = np.loadtxt(scene / f"{seq}/frame-{i:06d}.pose.txt")
    with Image.open(scene / f"{seq}/frame-{i:06d}.depth.png") as im:
        depth = np.asarray(im).astype(np.float64) / 1000.0
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w] + 0.5
    cam = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], -1) * depth[..., None]
    cam = cam.reshape(-1, 3)
    return cam @ pose[:3, :3].T + pose[:3, 3], cam


def test_depth_backprojects_onto_surfaces_and_transients(scene: Path):
    meta = _meta(scene)
    for seq, split, n in SEQS:
        frames = meta["sequences"][split]["frames"]
        for i in range(n):
            world, cam = _backproject(scene, seq, i)
            off = _surface_distance(world) > 3e-3  # depth is rounded to 1 mm
            info = frames[i]
            if not info["transient"]:
                assert not off.any(), f"{seq} frame {i}: {off.sum()} depth pixels off every surface"
                continue
            assert off.any(), f"{seq} frame {i}: transient occluder not visible in depth"
            on_sphere = np.linalg.norm(cam[off] - np.array(info["transient_center_cam"]), axis=1)
            np.testing.assert_allclose(on_sphere, info["transient_radius"], atol=3e-3)


def test_analytic_depth_of_a_wall():
    """A camera at height 1.6 m looking straight at the east wall (x = 2.5) sees it at depth 2.5 - x0."""
    hw = (24, 32)
    pose = np.zeros((1, 3, 4))
    pose[0, :, :3] = look_rotation(np.zeros(1), np.zeros(1), np.zeros(1))[0]
    pose[0, :, 3] = (0.3, 0.25, 1.6)
    np.testing.assert_allclose(pose[0, :, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)
    k = torch.tensor([[60.0, 60.0, 16.0, 12.0]])  # +-15 x 11 degrees: only the wall above the sofa
    _, depth, ids = render_frames(torch.tensor(pose, dtype=torch.float32), k, hw, default_layout(), NoiseBank(0))
    assert (ids[0] == 1).all()  # face 1 = the east wall
    np.testing.assert_allclose(depth[0].numpy(), 2.2, atol=1e-5)  # depth along the axis is the same on the plane


def test_colours_are_view_independent():
    """The same surface point has the same linear colour from any camera position."""
    g = np.random.default_rng(0)
    prims, bank, maps = scene_assets(1, 30)
    o1 = torch.tensor(g.uniform([-1.2, -0.9, 1.2], [1.2, 0.9, 1.7], (500, 3)), dtype=torch.float32)
    d1 = torch.nn.functional.normalize(torch.tensor(g.normal(size=(500, 3)), dtype=torch.float32), dim=1)
    c1, t1, id1 = render_rays(o1, d1, prims, bank, maps)
    p = o1 + t1[:, None] * d1
    o2 = torch.tensor(g.uniform([-1.2, -0.9, 1.2], [1.2, 0.9, 1.7], (500, 3)), dtype=torch.float32)
    c2, t2, id2 = render_rays(o2, p - o2, prims, bank, maps)
    same = (t2 - 1).abs() < 1e-4  # the point is visible from the second camera too
    assert same.sum() > 200
    assert (id1[same] == id2[same]).all()
    np.testing.assert_allclose(c1[same].numpy(), c2[same].numpy(), atol=2e-4)
    assert c1.std(0).min() > 0.05  # not a flat colour


def test_colour_files_follow_the_recorded_exposure(scene: Path):
    meta = _meta(scene)
    k = np.loadtxt(scene / "camera-intrinsics.txt")
    intr = torch.tensor([[k[0, 0], k[1, 1], k[0, 2], k[1, 2]]], dtype=torch.float32)
    frame = next(f for f in meta["sequences"]["test"]["frames"] if not f["transient"])
    pose = torch.tensor(np.loadtxt(scene / f"{frame['name']}.pose.txt")[None, :3], dtype=torch.float32)
    prims, bank, maps = scene_assets(SMALL["seed"], 30)
    linear, _, _ = render_frames(pose, intr, (30, 40), prims, bank, shadow_maps=maps)
    with Image.open(scene / f"{frame['name']}.color.png") as im:
        stored = np.asarray(im)
    np.testing.assert_array_equal(stored, apply_exposure(linear[0].numpy(), frame["gain"], frame["gamma"]))
    assert stored.astype(float).std() > 20  # textured, not flat
    dark = apply_exposure(linear[0].numpy(), frame["gain"] / 2, frame["gamma"])
    assert dark.mean() < stored.mean() - 10


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_test_views_revisit_the_route_without_repeating_it(seed: int):
    train = sequence_poses(200, 1, None, seed)
    for visit, number in ((TEST_VISIT, 2), (UNLABELED_VISIT, 3)):
        query = sequence_poses(100, number, visit, seed)
        d = np.linalg.norm(query[:, None, :3, 3] - train[None, :, :3, 3], axis=-1).min(1)
        assert 0.05 <= np.median(d) <= 0.3  # near the route, never on it
        assert (np.abs(query[:, :2, 3]) < (1.7, 1.4)).all()  # the furniture-free floor (layout.default_layout)
        assert ((query[:, 2, 3] > 1.1) & (query[:, 2, 3] < 1.8)).all()
        turn = np.einsum("nji,mjk->nmik", query[:, :3, :3], train[:, :3, :3])
        ang = np.degrees(np.arccos(np.clip((np.trace(turn, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
        assert np.median(ang.min(1)) >= 1.0


def test_the_test_sequence_is_shot_in_chunks_of_video_spaced_frames():
    poses = sequence_poses(80, 2, TEST_VISIT, 0)
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    jumps = np.flatnonzero(step > 0.1) + 1  # where a chunk starts
    assert TEST_VISIT.chunks == 4 and jumps.tolist() == [20, 40, 60]
    within = np.delete(step, jumps - 1)
    assert 0.005 < np.median(within) < 0.03 and within.max() < 0.05  # a video's spacing, as 7-Scenes' test chunks
    assert np.array_equal(TEST_VISIT.times(80)[:20], TEST_VISIT.frame_step * np.arange(20))
    assert np.array_equal(Revisit(0, 0, 0, 0).times(8), np.arange(8) / 8)  # one walk over the route


@pytest.mark.parametrize("seed", [0, 1])
def test_unlabeled_walk_along_the_test_walk(seed: int):
    from dfnet.data.synthetic.writer import UNLABELED_WALKS

    test = sequence_poses(100, 2, TEST_VISIT, seed)

    def nearest_to_test(walk: str) -> np.ndarray:
        query = sequence_poses(100, 3, UNLABELED_WALKS[walk], seed)
        return np.linalg.norm(test[:, None, :3, 3] - query[None, :, :3, 3], axis=-1).min(1)

    along, route = nearest_to_test("test"), nearest_to_test("route")
    assert np.median(along) < np.median(route)  # nearer the test walk ...
    assert along.min() > 1e-3  # ... at other poses

    # with no offsets of its own, the follower stays on the leader's displaced path (a dense copy of the test walk)
    def rng(number: int) -> np.random.Generator:  # the writer's draws of the route (1) and the test walk (2)
        return np.random.default_rng([seed, number, 1])

    on_path = follow_path(100, TRAIN_PATH, rng(1), TEST_VISIT, rng(2), Revisit(0, 0, 0, 0, start=0.5), rng(3))
    whole_walk = dataclasses.replace(TEST_VISIT, chunks=1, frame_step=None)  # the walk the test chunks are cut from
    dense = revisit_path(20000, TRAIN_PATH, rng(1), whole_walk, rng(2))
    gap = np.linalg.norm(on_path[:, None, :3, 3] - dense[None, :, :3, 3], axis=-1)
    j = gap.argmin(1)
    assert gap.min(1).max() < 2e-3
    cos = (np.einsum("nij,nij->n", on_path[:, :3, :3], dense[j, :3, :3]) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.5
    assert np.array_equal(
        sequence_poses(100, 3, UNLABELED_WALKS["route"], seed), sequence_poses(100, 3, UNLABELED_VISIT, seed)
    )


def test_recorded_test_to_train_distance(scene: Path):
    train, test = _poses(scene, "seq-01")[:, :3, 3], _poses(scene, "seq-02")[:, :3, 3]
    d = np.linalg.norm(test[:, None] - train[None], axis=-1).min(1)
    assert _meta(scene)["test_to_train_median_m"] == pytest.approx(float(np.median(d)), abs=1e-6)


def test_exposure_ranges(scene: Path):
    seqs = _meta(scene)["sequences"]
    tr, te = seqs["train"], seqs["test"]
    log_tr = np.log2([f["gain"] for f in tr["frames"]])
    log_te = np.log2([f["gain"] for f in te["frames"]])
    assert np.ptp(log_tr) >= 1.0 - 1e-6 and np.ptp(log_te) >= 1.0
    assert log_te.min() < log_tr.min() - 0.25 and log_te.max() > log_tr.max() + 0.25
    gam_tr = [f["gamma"] for f in tr["frames"]]
    gam_te = [f["gamma"] for f in te["frames"]]
    assert min(gam_te) < min(gam_tr) and max(gam_te) > max(gam_tr)
    for n in (2, 7, 100):
        gain, gamma = exposure_schedule(n, TRAIN_EXPOSURE, np.random.default_rng(n))
        assert np.ptp(np.log2(gain)) == pytest.approx(TRAIN_EXPOSURE.stops)
        assert gamma.min() == pytest.approx(TRAIN_EXPOSURE.gamma[0]) and gamma.max() == pytest.approx(2.4)
    gain, _ = exposure_schedule(50, TEST_EXPOSURE, np.random.default_rng(0))
    assert np.ptp(np.log2(gain)) == pytest.approx(2.0)


def test_exposure_changes_brightness(scene: Path):
    frames = _meta(scene)["sequences"]["test"]["frames"]
    lum = []
    for f in frames:
        with Image.open(scene / f"{f['name']}.color.png") as im:
            lum.append(np.asarray(im).mean())
    order = np.argsort([f["gain"] for f in frames])
    assert np.mean(np.array(lum)[order[-3:]]) > np.mean(np.array(lum)[order[:3]]) + 20


def test_transient_fraction(scene: Path):
    for _, split, n in SEQS:
        flags = [f["transient"] for f in _meta(scene)["sequences"][split]["frames"]]
        assert sum(flags) == round(0.15 * n)


def test_unlabeled_transient_fraction(tmp_path: Path):
    out = make_scene(
        tmp_path / "s",
        height=12,
        width=16,
        n_train=20,
        n_test=20,
        n_unlabeled=10,
        unlabeled_transients=1.0,
        device="cpu",
    )
    seqs = _meta(out)["sequences"]
    assert all(f["transient"] for f in seqs["unlabeled"]["frames"])
    assert [sum(f["transient"] for f in seqs[s]["frames"]) for s in ("train", "test")] == [3, 3]
    with pytest.raises(ConfigError, match="transient fraction"):
        make_scene(tmp_path / "bad", height=12, width=16, unlabeled_transients=1.5)


def test_existing_folder_and_interrupted_run(tmp_path: Path, monkeypatch):
    small = {**SMALL, "n_train": 2, "n_test": 1, "n_unlabeled": 1}
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x.txt").write_text("keep")
    with pytest.raises(ConfigError, match="busy"):
        make_scene(tmp_path / "busy", **small)
    make_scene(tmp_path / "busy", **small, overwrite=True)
    assert not (tmp_path / "busy" / "x.txt").exists() and (tmp_path / "busy" / "scene.json").exists()
    (tmp_path / "empty").mkdir()
    assert (make_scene(tmp_path / "empty", **small) / "TrainSplit.txt").exists()

    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(*args, **kwargs)

    original = writer_mod._write_sequence
    monkeypatch.setattr(writer_mod, "_write_sequence", failing)
    with pytest.raises(KeyboardInterrupt):
        make_scene(tmp_path / "cut", **small)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy", "empty"]


def test_loader_reads_the_scene(scene: Path):
    from dfnet.data.loading import load_scene

    s = load_scene(scene)
    assert s.format == "7scenes"
    assert {k: len(v) for k, v in s.splits.items() if k != "all"} == {"train": 24, "test": 12, "unlabeled": 8}
    np.testing.assert_allclose(s.intrinsics, np.tile([585 * 40 / 640, 585 * 40 / 640, 20, 15], (44, 1)))
    i = int(s.split("test")[0])
    np.testing.assert_allclose(s.world_from_cam_raw[i], np.loadtxt(scene / f"{s.names[i][:-10]}.pose.txt")[:3])


def test_cli_make_scene(tmp_path: Path, capsys):
    from dfnet.cli.main import main

    code = main(
        [
            "make-scene",
            str(tmp_path / "cli"),
            "--height",
            "12",
            "--width",
            "16",
            "--n-train",
            "3",
            "--n-test",
            "2",
            "--n-unlabeled",
            "1",
            "--seed",
            "5",
            "--device",
            "cpu",
        ]
    )
    assert code == 0
    meta = _meta(tmp_path / "cli")
    assert meta["settings"] == {
        "height": 12,
        "width": 16,
        "n_train": 3,
        "n_test": 2,
        "n_unlabeled": 1,
        "seed": 5,
        "transient_fraction": 0.15,
        "unlabeled_walk": "route",
        "unlabeled_transient_fraction": 0.15,
    }
    assert main(["make-scene", str(tmp_path / "cli"), "--height", "12", "--width", "16"]) == 2
    assert "exists" in capsys.readouterr().err
