"""The `--quick` demo end to end (the whole pipeline at toy size), then a rerun that resumes from state.json."""

import contextlib
import io
import json
import os
import stat

import pytest

from dfnet.cli.main import main


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    """One `--quick` demo run, under umask 022 (a shared machine's usual one): its folder, exit code, stdout."""
    out = tmp_path_factory.mktemp("quick") / "demo"
    old = os.umask(0o022)
    try:
        with contextlib.redirect_stdout(io.StringIO()) as printed:
            code = main(["demo", "--out", str(out), "--quick", "--no-progress"])
    finally:
        os.umask(old)
    return out, code, printed.getvalue()


def test_quick_demo_output_is_readable_by_others_under_umask_022(quick_demo):
    out, code, _ = quick_demo
    assert code == 0
    private = []
    for p in [out, *sorted(out.rglob("*"))]:
        mode = stat.S_IMODE(p.lstat().st_mode)
        needed = stat.S_IROTH | (stat.S_IXOTH if p.is_dir() else 0)
        if mode & needed != needed:
            private.append(f"{p.relative_to(out.parent)} ({oct(mode)})")
    assert not private, "not readable by others:\n  " + "\n  ".join(private)


def test_quick_demo_runs_every_stage_and_resumes(quick_demo, capsys):
    out, code, printed = quick_demo
    assert code == 0
    state = json.loads((out / "state.json").read_text())
    assert [k for k, v in state.items() if v["status"] == "done"] == [
        "scene",
        "nerf",
        "apr",
        "dfnet_dm",
        "eval",
        "report",
    ]
    evals = state["eval"]["result"]
    assert list(evals) == ["baseline", "retrieval", "dfnet", "dfnet+refine2", "dfnet_dm", "dfnet_dm+refine2"]
    dm = json.loads((out / "dfnet_dm" / "metrics.json").read_text())["unlabeled"]
    # the paper's protocol: every 5th of the 16 test frames, all trained on
    assert dm["protocol"] == "paper" and dm["split"] == "test" and dm["n_train"] == 4 and dm["holdout_trained"]
    for m in evals.values():
        assert m["n"] == 16 and m["median_t_m"] >= 0 and 0 <= m["median_r_deg"] <= 180
    for name in ("report.md", "report.html"):
        assert (out / "report" / name).stat().st_size > 1000
    report = (out / "report" / "report.md").read_text()
    assert "| nearest-training-camera oracle |" in report and "| retrieval" in report
    rows = [line.split(" |")[0] for line in report.splitlines() if line.startswith("| DFNet")]
    assert rows[:3] == ["| DFNet", "| DFNet + 2-step photometric refinement", "| DFNet_dm (paper protocol)"]
    assert all(v["cpu_seconds"] >= 0 for v in state.values())
    assert "baseline" in printed and "report:" in printed
    # a second run finds every stage done and only prints the summary again
    assert main(["demo", "--out", str(out), "--quick", "--no-progress"]) == 0
    again = capsys.readouterr().out
    assert again.count("skipped") == 6


def test_done_stage_whose_output_vanished_runs_again(tmp_path):
    from dfnet.pipeline.stages import Stage, run_stages

    out, calls = tmp_path / "made.txt", []

    def make(resume):
        calls.append(resume)
        out.write_text("x")
        return {"path": str(out)}

    stages = [Stage("make", "make a file", 1.0, make, out)]
    run_stages(stages, tmp_path / "state.json", echo=lambda s: None)
    run_stages(stages, tmp_path / "state.json", echo=lambda s: None)
    assert calls == [False]  # recorded as done and present: skipped
    out.unlink()
    run_stages(stages, tmp_path / "state.json", echo=lambda s: None)
    assert calls == [False, False] and out.exists()
