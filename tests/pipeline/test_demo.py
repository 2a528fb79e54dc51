"""The `--quick` demo end to end (the whole pipeline at toy size), then a rerun that resumes from state.json."""

import json

from dfnet.cli.main import main


def test_quick_demo_runs_every_stage_and_resumes(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--quick", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    state = json.loads((out / "state.json").read_text())
    assert [k for k, v in state.items() if v["status"] == "done"] == [
        "scene", "nerf", "apr", "dfnet_dm", "eval", "report"]
    evals = state["eval"]["result"]
    assert set(evals) == {"baseline", "dfnet", "dfnet+refine2", "dfnet_dm", "dfnet_dm+refine2"}
    for m in evals.values():
        assert m["n"] == 16 and m["median_t_m"] >= 0 and 0 <= m["median_r_deg"] <= 180
    for name in ("report.md", "report.html"):
        assert (out / "report" / name).stat().st_size > 1000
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
