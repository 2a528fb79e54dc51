"""The benchmark report: combined sections render from the saved results, one column per variant."""

import argparse
import json

import pytest
from bench import _report, demo_seeds, dm, redkitchen
from bench.research import dm_ceiling

from dfnet.pipeline.demo import DEMO_PRESETS


def test_write_markdown_replaces_appends_above_notes_and_drops(tmp_path):
    docs = tmp_path / "benchmarks.md"
    docs.write_text(
        "# Benchmarks\n\n<!-- section:a -->\nold a\n<!-- /section:a -->\n\n<!-- section:b -->\nb\n"
        f"<!-- /section:b -->\n\n{_report.HAND_WRITTEN_TAIL}\n\nnotes\n"
    )
    _report.write_markdown("a", "new a", docs=docs, drop=("a", "b"))
    _report.write_markdown("c", "c", docs=docs)
    text = docs.read_text()
    assert "new a" in text and "old a" not in text and "section:b" not in text
    assert text.index("section:a") < text.index("section:c") < text.index(_report.HAND_WRITTEN_TAIL)
    assert text.rstrip().endswith("notes")


def test_write_section_keeps_a_section_from_another_work_folder_unless_told(tmp_path, monkeypatch):
    monkeypatch.setattr(_report, "results_path", lambda name: tmp_path / f"bench-{name}.json")
    docs = tmp_path / "benchmarks.md"
    _report.write_section("a", "from one", {"x": 1}, docs=docs, work=tmp_path / "one")
    _report.write_section("a", "one again", {"x": 2}, docs=docs, work=tmp_path / "one")  # same folder: rewritten
    with pytest.raises(SystemExit, match=r"bench-a.json holds results from .*one, not .*two: .*--overwrite"):
        _report.write_section("a", "from two", {"x": 3}, docs=docs, work=tmp_path / "two")
    assert "one again" in docs.read_text() and json.loads((tmp_path / "bench-a.json").read_text())["x"] == 2
    _report.write_section("a", "from two", {"x": 3}, docs=docs, work=tmp_path / "two", overwrite=True)
    assert json.loads((tmp_path / "bench-a.json").read_text()) == {"x": 3, "work": str(tmp_path / "two")}


def test_table_leaves_out_empty_columns():
    assert _report.table(["x", "p", "q"], [["1", "-", "2"], ["3", "-", "-"]]) == [
        "| x | q |",
        "|---|---|",
        "| 1 | 2 |",
        "| 3 | - |",
    ]


def test_dm_section_has_a_column_per_saved_variant():
    variants = dm.saved_variants()
    assert list(variants)[:4] == list(dm.VARIANTS)  # the research script's files are not variants
    md = dm.markdown(variants)
    header = next(line for line in md.splitlines() if line.startswith("| method |"))
    assert all(label in header for label in dm.VARIANTS.values())
    assert md.count("### Table 4(b)") == 1


def test_ceiling_section_has_a_column_per_saved_variant():
    variants = _report.load_results(list(dm_ceiling.VARIANTS), has=("pseudo", "true", "fit"))
    md = dm_ceiling.markdown(variants)
    header = next(line for line in md.splitlines() if line.startswith("| epoch |"))
    assert all(f"{label}: true poses" in header for label in dm_ceiling.VARIANTS.values())


def test_demo_seeds_groups_runs_by_kind_variant_and_epochs(tmp_path):
    def run(name, kind, seed, epochs, t, variant="demo"):
        d = tmp_path / "room-1" / name
        d.mkdir(parents=True)
        rec = {"room": "1", "kind": kind, "seed": seed, "variant": variant, "train_cpu_s": None if seed else 10.0}
        (d / "bench-run.json").write_text(json.dumps(rec))
        (d / "eval-test.json").write_text(json.dumps({"median_t_m": t, "median_r_deg": 10 * t}))
        (d / "metrics.json").write_text(json.dumps({"steps": 5 * epochs, "epochs": epochs}))

    run("baseline-s0", "baseline", 0, 27, 0.2)
    run("dfnet-s0", "dfnet", 0, 18, 0.1)
    run("dfnet-s1", "dfnet", 1, 18, 0.3)
    dm_epochs = DEMO_PRESETS["full"].finetune_epochs  # the demo's count, which the link counts compare at
    run("dfnet_dm-s0", "dfnet_dm", 0, dm_epochs, 0.09)
    run("dfnet-s0-30ep", "dfnet", 0, 30, 0.5)
    run("baseline-s0-from-baseline", "baseline", 0, 18, 0.15, demo_seeds.FROM_BASELINE)
    run("dfnet-s0-from-baseline", "dfnet", 0, 18, 0.16, demo_seeds.FROM_BASELINE)
    (tmp_path / "room-1" / "dfnet-s2").mkdir()  # an unfinished run: no record, left out
    runs = demo_seeds.collect(tmp_path)
    assert sorted(runs) == [
        "1 / baseline / 0 / demo / 27",
        "1 / baseline / 0 / from-baseline / 18",
        "1 / dfnet / 0 / demo / 18",
        "1 / dfnet / 0 / demo / 30",
        "1 / dfnet / 0 / from-baseline / 18",
        "1 / dfnet / 1 / demo / 18",
        f"1 / dfnet_dm / 0 / demo / {dm_epochs}",
    ]
    md = demo_seeds.markdown({"runs": runs}, argparse.Namespace(title="", note=""), "python -m bench.demo_seeds")
    assert "- dfnet, variant 'demo', 18 epochs, 2 runs: mean of the medians 0.200 m / 2.00°" in md
    assert "| 1 / dfnet / 1 / demo / 18 | 0.300 / 3.00 | 90 | - |" in md
    assert "the demo's counts, DFNet below the baseline in 1 of 1 draws (room, seed) in median translation" in md
    assert "baseline run, DFNet below the baseline in 0 of 1 draws (room, seed) in median translation" in md
    assert "counts, DFNet_dm below DFNet in 1 of 1 draws (room, seed) in median translation and in 1 in" in md


def _redkitchen_args(tmp_path, *options):
    """bench.redkitchen's options for a work folder in ``tmp_path``: small counts, one seed, then ``options``."""
    small = ["--nerf-steps", "10", "--weights", "w.pth", "--refine-frames", "2", "--refine-steps", "2", "--seeds", "0"]
    where = ["--work", str(tmp_path), "--data", str(tmp_path / "data"), "--dfnet-setup", ""]
    return redkitchen.parser().parse_args([*where, *small, *options])


def test_redkitchen_pose_warmup_splits_dfnet_budget_and_the_camera_reaches_nerf(tmp_path):
    def stage(name, *options):
        return next(st for st in redkitchen.stages(_redkitchen_args(tmp_path, *options)) if st.name == name)

    assert "--pose-warmup" not in stage("dfnet-s0").commands[0]
    train, _ = stage("dfnet-s0", "--pose-warmup", "6").commands
    assert train[train.index("--pose-warmup") + 1] == "6.0" and train[train.index("--minutes") + 1] == "30.0"
    assert "--lr-schedule" not in stage("baseline-s0").commands[0]
    for name in ("baseline-s0", "dfnet-s0"):
        train = stage(name, "--lr-schedule", "cosine").commands[0]
        assert train[train.index("--lr-schedule") + 1] == "cosine"
    assert "--intrinsics" not in stage("nerf-histogram").commands[0]
    nerf = stage("nerf-histogram", "--intrinsics", "525", "525", "320", "240").commands[0]
    assert nerf[nerf.index("--intrinsics") + 1 :][:4] == ("525.0", "525.0", "320.0", "240.0")


def test_redkitchen_stage_refuses_to_run_before_what_it_needs(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(redkitchen, "run_stage", lambda st, work: ran.append(st.name))
    argv = ["--work", str(tmp_path), "--data", str(tmp_path / "data"), "--dfnet-setup", "", "--stages", "dfnet-s0"]
    with pytest.raises(SystemExit, match="stage dfnet-s0 needs nerf-histogram, not finished"):
        redkitchen.main(argv)
    assert ran == []


def test_redkitchen_camera_axes_of_a_regressor_that_turns_with_its_sideways_error(tmp_path):
    import numpy as np

    from dfnet.evaluation.posefiles import PoseFile, write_poses

    n, names = 40, [f"seq-02/frame-{i:06d}.color.jpg" for i in range(40)]
    gt = np.tile(np.eye(3, 4), (n, 1, 1))
    gt[:, :3, 3] = np.random.default_rng(0).normal(size=(n, 3))
    side = np.linspace(-0.05, 0.05, n)  # metres along the camera's x axis
    turn = np.radians(-20 * side)  # about its y axis, opposite in sign, 1 degree per 5 cm
    pred = gt.copy()
    pred[:, 0, 0] = pred[:, 2, 2] = np.cos(turn)
    pred[:, 0, 2], pred[:, 2, 0] = np.sin(turn), -np.sin(turn)
    pred[:, 0, 3] += side
    (tmp_path / "dfnet-s0").mkdir()
    write_poses(tmp_path / "dfnet-s0" / "predictions-test.txt", pred, names=names)
    truth = {"test": PoseFile(tmp_path / "gt.txt", "12col", gt, tuple(names))}
    axes = redkitchen.camera_axes(tmp_path, truth, ["dfnet-s0", "dm-paper-feature"])  # the second: not evaluated
    assert list(axes) == ["dfnet-s0"]
    c = axes["dfnet-s0"]
    assert np.allclose(c["turn_deg"], [0, np.median(np.abs(np.degrees(turn))), 0], atol=1e-9)
    assert np.allclose(c["step_m"], [np.median(np.abs(side)), 0, 0], atol=1e-9)
    assert c["corr_turn_y_step_x"] == pytest.approx(-1.0) and c["corr_turn_x_step_y"] is None  # no vertical error


def test_redkitchen_label_bounds_train_on_a_view_with_sequence3_as_training_split(tmp_path):
    data = tmp_path / "data"
    for seq in ("seq-01", "seq-02", "seq-03"):
        (data / seq).mkdir(parents=True)
    for name, seqs in (
        ("TrainSplit.txt", "sequence1"),
        ("TestSplit.txt", "sequence2"),
        ("UnlabeledSplit.txt", "sequence3"),
    ):
        (data / name).write_text(seqs + "\n")
    (data / "camera-intrinsics.txt").write_text("525 0 320\n0 525 240\n0 0 1\n")
    redkitchen.view_one(data, tmp_path / "view", ["train", "unlabeled"])
    view = tmp_path / "view"
    assert (view / "TrainSplit.txt").read_text().split() == ["sequence1", "sequence3"]
    assert (view / "UnlabeledSplit.txt").read_text() == "sequence3\n"
    assert (view / "seq-03").is_symlink() and (view / "seq-03").resolve() == (data / "seq-03").resolve()
    assert not (view / "TrainSplit.txt").is_symlink() and (data / "TrainSplit.txt").read_text() == "sequence1\n"

    a = _redkitchen_args(tmp_path)
    by_name = {st.name: st for st in redkitchen.stages(a)}
    view_cmd, train, *evals = by_name["labels-seq3"].commands
    assert view_cmd == ("@view", str(data), f"{tmp_path}/views/unlabeled", "unlabeled")
    assert train[1] == f"{tmp_path}/views/unlabeled" and set(redkitchen.POSE_ONLY) <= set(train)
    assert train[train.index("--weights") + 1] == f"{tmp_path}/dfnet-s0/model.pt"
    assert train[train.index("--lr") + 1] == "1e-5" and train[train.index("--minutes") + 1] == "5.0"
    assert evals[-1][evals[-1].index("--split") + 1] == "unlabeled"
    continued = by_name["continued"].commands[0]
    assert continued[1] == str(data) and "--no-rvs" not in continued


def test_paired_median_gap_interval_excludes_zero_only_for_a_consistent_gap():
    base = [0.01 * i for i in range(1, 101)]
    same = redkitchen.paired_median_gap(base, base)
    assert same["gap_m"] == 0.0 and same["ci95_m"] == [0.0, 0.0] and same["a_better"] == 0.0
    lower = redkitchen.paired_median_gap([e - 0.005 for e in base], base)
    assert abs(lower["gap_m"] + 0.005) < 1e-9 and lower["ci95_m"][1] < 0 and lower["a_better"] == 1.0
    shuffled = redkitchen.paired_median_gap(base[::-1], base)  # the same errors on other frames: no gap
    assert shuffled["gap_m"] == 0.0 and shuffled["ci95_m"][0] < 0 < shuffled["ci95_m"][1]


def test_redkitchen_paper_dfnet_dm_from_every_dm_seed_and_its_mean_ratio(tmp_path):
    a = _redkitchen_args(tmp_path, "--seeds", "0", "1", "2", "--dm-seeds", "0", "1", "2", "--paper-holdout-every", "0")
    by_name = {st.name: st for st in redkitchen.stages(a)}
    assert "dm-clean-feature-s1" not in by_name and by_name["dm-clean-feature"].commands[0][1] == f"{tmp_path}/dfnet-s0"
    for seed, name in ((0, "dm-paper-photometric"), (2, "dm-paper-photometric-s2")):
        finetune = by_name[name].commands[0]
        assert (
            finetune[1] == f"{tmp_path}/dfnet-s{seed}" and finetune[finetune.index("--out") + 1] == f"{tmp_path}/{name}"
        )
        assert finetune[finetune.index("--holdout-every") + 1] == "0"  # --paper-holdout-every 0
    assert "--holdout-every" not in by_name["dm-clean-feature"].commands[0]  # the clean protocol keeps its hold-out
    assert "--render-scale" not in by_name["dm-clean-feature"].commands[0]
    assert by_name["refine-dm-clean-feature"].commands[0] == ("@refine", f"{tmp_path}/dm-clean-feature", "2", "2")
    scaled = {st.name: st for st in redkitchen.stages(_redkitchen_args(tmp_path, "--render-scale", "1"))}
    finetune = scaled["dm-clean-feature"].commands[0]
    assert finetune[finetune.index("--render-scale") + 1] == "1.0"
    refine = {st.name: st for st in redkitchen.stages(_redkitchen_args(tmp_path, "--refine-render-scale", "1"))}
    assert refine["refine-dm-clean-feature"].commands[0][-1] == "1.0"
    # refinement from the true pose (where the losses' minimum lies), at the refinement's render size
    assert refine["optimum-dfnet-s0"].commands[0] == ("@optimum", f"{tmp_path}/dfnet-s0", "2", "2", "1.0")
    poses = {f"dfnet-s{s}": {"median_t_m": 0.1, "median_r_deg": 2.0} for s in (0, 1, 2)}
    for s, suffix in ((0, ""), (1, "-s1"), (2, "-s2")):
        poses[f"dm-paper-feature{suffix}"] = {"median_t_m": 0.05 + 0.01 * s, "median_r_deg": 1.0}
        poses[f"dm-paper-photometric{suffix}"] = {"median_t_m": 0.07, "median_r_deg": 1.5}
    lines = redkitchen._over_seeds(poses, a)
    assert (
        lines[0]
        == "- DFNet_dm paper (feature) <= 0.6x DFNet, mean of the medians over seeds [0, 1, 2]: 0.60x / 0.50x, met."
    )
    assert lines[1].startswith("- DFNet_dm paper (photometric)") and "0.70x / 0.75x, **missed**" in lines[1]
    assert lines[2].endswith("over seeds [0, 1, 2]: 0.060 against 0.070 m, met.")
    del poses["dm-paper-feature-s2"]  # a seed not run yet: no mean for feature, none for the comparison
    assert [line[:30] for line in redkitchen._over_seeds(poses, a)] == ["- DFNet_dm paper (photometric)"]
    assert redkitchen._over_seeds(poses, a, "clean") == []  # the clean protocol: from the first seed alone


def test_redkitchen_clean_dfnet_dm_from_every_clean_seed_and_its_mean_ratio(tmp_path):
    a = _redkitchen_args(tmp_path, "--seeds", "0", "1", "2", "--clean-seeds", "0", "2")
    by_name = {st.name: st for st in redkitchen.stages(a)}
    assert "dm-paper-feature-s2" not in by_name and "dm-clean-feature-s1" not in by_name
    finetune = by_name["dm-clean-photometric-s2"].commands[0]
    assert finetune[1] == f"{tmp_path}/dfnet-s2" and finetune[finetune.index("--protocol") + 1] == "clean"
    poses = {f"dfnet-s{s}": {"median_t_m": 0.1, "median_r_deg": 2.0} for s in (0, 2)}
    for suffix in ("", "-s2"):
        poses[f"dm-clean-feature{suffix}"] = {"median_t_m": 0.08, "median_r_deg": 1.6}
        poses[f"dm-clean-photometric{suffix}"] = {"median_t_m": 0.09, "median_r_deg": 1.8}
    assert redkitchen._over_seeds(poses, a, "clean") == [
        "- DFNet_dm clean (feature) <= 0.85x DFNet, mean of the medians over seeds [0, 2]: 0.80x / 0.80x, met.",
        "- DFNet_dm clean (photometric) <= 0.85x DFNet, mean of the medians over seeds [0, 2]: 0.90x / 0.90x, "
        "**missed**.",
        "- feature DFNet_dm (clean) at least as good as photometric, mean of the median translations over seeds "
        "[0, 2]: 0.080 against 0.090 m, met.",
    ]


def test_redkitchen_extractor_arch_trains_a_wider_dfnet_per_seed_and_fine_tunes_with_it_as_g(tmp_path):
    a = _redkitchen_args(tmp_path, "--seeds", "0", "1", "--dm-seeds", "0", "1", "--extractor-arch", "0.5", "16", "32")
    by_name = {st.name: st for st in redkitchen.stages(a)}
    train, dfnet = by_name["extractor-s1"].commands[0], by_name["dfnet-s1"].commands[0]
    arch = ["--width-mult", "0.5", "--adapt-channels", "16", "--feature-channels", "32"]
    assert [v for v in train if v not in arch] == [v.replace("dfnet-s1", "extractor-s1") for v in dfnet]
    assert " ".join(arch) in " ".join(train)  # DFNet's budget and recipe at another width
    finetune = by_name["dm-paper-feature-extractor-s1"].commands[0]
    assert finetune[1] == f"{tmp_path}/dfnet-s1" and finetune[finetune.index("--matching") + 1] == "feature"
    assert finetune[finetune.index("--extractor") + 1] == f"{tmp_path}/extractor-s1"
    assert "extractor-s1" in by_name["dm-paper-feature-extractor-s1"].needs
    assert "refine-dm-paper-feature-extractor" in by_name and "dm-clean-feature-extractor" not in by_name
    assert "--extractor" not in by_name["dm-paper-feature-s1"].commands[0]
    assert not any("extractor" in n for n in (st.name for st in redkitchen.stages(_redkitchen_args(tmp_path))))
    poses = {f"dfnet-s{s}": {"median_t_m": 0.1, "median_r_deg": 2.0} for s in (0, 1)}
    for suffix in ("", "-s1"):
        poses[f"dm-paper-feature-extractor{suffix}"] = {"median_t_m": 0.05, "median_r_deg": 1.1}
    assert redkitchen._over_seeds(poses, a) == [
        "- DFNet_dm paper (feature-extractor) <= 0.6x DFNet, mean of the medians over seeds [0, 1]: 0.50x / 0.55x, met."
    ]


@pytest.mark.parametrize(
    "flag, variant", [("--photometric-weight", "combined"), ("--label-weight", "labelled")], ids=["rgb", "labels"]
)
def test_redkitchen_loss_weight_adds_a_weighted_paper_protocol_dm_per_seed(tmp_path, flag, variant):
    a = _redkitchen_args(tmp_path, "--seeds", "0", "1", "--dm-seeds", "0", "1", flag, "30")
    by_name = {st.name: st for st in redkitchen.stages(a)}
    finetune = by_name[f"dm-paper-{variant}-s1"].commands[0]
    assert finetune[1] == f"{tmp_path}/dfnet-s1" and finetune[finetune.index("--matching") + 1] == "feature"
    assert finetune[finetune.index(flag) + 1] == "30"
    assert f"refine-dm-paper-{variant}" in by_name and f"dm-clean-{variant}" not in by_name
    assert flag not in by_name["dm-paper-feature-s1"].commands[0]
    assert not any(variant in st.name for st in redkitchen.stages(_redkitchen_args(tmp_path)))
    if variant == "labelled":  # the photometric twin rides along
        twin = by_name["dm-paper-photometric-labelled-s1"].commands[0]
        assert twin[twin.index("--matching") + 1] == "photometric" and twin[twin.index(flag) + 1] == "30"
