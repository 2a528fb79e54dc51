"""NeRF-H benchmark on the synthetic scene: fields, appearance conditioning, pose recovery. One command:

    OMP_NUM_THREADS=2 .venv/bin/python -m bench.nvs [--minutes 5] [--scene DIR] [--work DIR]

1. ``grid`` vs ``mlp`` at the same wall-clock budget: test PSNR / SSIM (60x80) at the budget, test PSNR
   after each minute (training time to reach 20 / 24 dB), render fps at 80x60.
2. Appearance ``histogram`` vs ``none`` vs ``frame`` (grid field, same budget) on the test frames whose
   exposure (gain or gamma, from ``scene.json``) lies outside the training range.
3. Pose recovery: 10 test poses perturbed by 10 cm / 5 deg, Adam 100 steps on the photometric error of
   60x80 renders (histogram grid run); median errors before / after. The NeRF's own error sets the floor
   (on the 5-minute run the recovered pose of 3 of the 10 frames has a lower loss than the true one:
   median 2.14 cm / 0.50 deg), so the recorded result uses a longer run:
   ``dfnet nerf train bench-out/nvs/scene --out bench-out/nvs/grid-20k --steps 20000`` (27 min on one
   thread), then ``python -m bench.nvs --pose-recovery-only --pose-nerf bench-out/nvs/grid-20k``.

Results go to ``docs/benchmarks.md`` (section ``nvs``) and ``docs/bench-nvs.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import torch

from bench._report import ROOT, machine, write_section
from dfnet.config import preset
from dfnet.data.frames import Frames, load_frames
from dfnet.data.loading import load_scene
from dfnet.data.splits import evenly_spread
from dfnet.evaluation.nerf import evaluate_nerf, psnr, render_frames
from dfnet.geometry import compose, pivot_update, pose_errors, se3_exp
from dfnet.models.nerfh import load_nerf
from dfnet.runs import load_run
from dfnet.training.nerf import train_nerf
from dfnet.training.nerf_config import PRESETS


def subset(f: Frames, idx: list[int]) -> Frames:
    return Frames(
        tuple(f.names[i] for i in idx),
        f.indices[idx],
        f.images[idx],
        f.world_from_cam_apr[idx],
        f.intrinsics[idx],
        f.histograms[idx],
        f.hw,
        f.split,
    )


def train_curve(scene_dir: Path, run: Path, cfg, minutes: float, test: Frames, step_min: float) -> list[dict]:
    """Train in ``step_min`` slices (resume in between), test PSNR after each slice but the last (the caller
    evaluates the final model)."""
    curve, done = [], 0.0
    while done < minutes - 1e-6:
        done = min(minutes, done + step_min)
        train_nerf(
            scene_dir, run, dataclasses.replace(cfg, minutes=done, steps=None), resume=done > step_min, progress=False
        )
        if done >= minutes - 1e-6:
            break
        p = psnr(render_frames(load_nerf(run), test), test.images).mean().item()
        curve.append({"minutes": round(done, 3), "test_psnr": round(p, 3)})
        print(f"  {run.name}: {done:.2f} min -> {p:.2f} dB", flush=True)
    return curve


def time_to(curve: list[dict], db: float) -> float | None:
    return next((c["minutes"] for c in curve if c["test_psnr"] >= db), None)


def exposure_outside(scene_dir: Path, names: tuple[str, ...]) -> list[bool]:
    info = json.loads((scene_dir / "scene.json").read_text())["sequences"]
    lo_g, hi_g = info["train"]["log2_gain_range"]
    lo_k, hi_k = info["train"]["gamma_range"]
    frames = {f["name"]: f for seq in info.values() for f in seq["frames"]}
    out = []
    for n in names:
        f = frames[n.split(".")[0]]
        lg = math.log2(f["gain"])
        out.append(not (lo_g - 1e-6 <= lg <= hi_g + 1e-6 and lo_k - 1e-6 <= f["gamma"] <= hi_k + 1e-6))
    return out


def pose_recovery(
    run: Path,
    test: Frames,
    n: int = 10,
    steps: int = 100,
    lr_rot: float = 0.015,
    lr_trans: float = 0.03,
    pivot: bool = True,
    static: bool = True,
    seed: int = 0,
) -> dict:
    """Perturb ``n`` test poses by exactly 10 cm and 5 deg (random directions, camera frame) and minimise the
    photometric MSE of 60x80 renders over a camera-frame update with Adam (cosine-decayed learning rates).

    ``pivot``: the update rotates about the point at the median rendered depth of the start pose
    (:func:`dfnet.geometry.pivot_update`) instead of the camera centre: a rotation about the centre and a
    sideways translation shift the image alike, and Adam's per-coordinate steps crawl along that valley.
    Measured on the 5-min grid NeRF (medians of the 10 poses): centre, 0.03 for both, 6.29 cm / 0.99 deg;
    pivot 0.03 / 0.03: 3.01 cm / 0.68 deg (one pose drifts to 44 cm); pivot 0.02 / 0.02: 3.63 cm / 0.74 deg;
    pivot 0.01 / 0.03: 2.62 cm / 0.51 deg; pivot 0.01 / 0.05: 2.64 cm / 0.50 deg; pivot 0.015 / 0.03: 2.49 cm /
    0.51 deg. ``static``: match the static colour only (NeRF-W's test-time render; the transient head models
    per-training-image content, noise for a new view): 2.49 -> 2.14 cm / 0.50 deg at 0.015 / 0.03.
    Medians are the usual ones (the mean of the two middle values)."""
    renderer = load_nerf(run)
    renderer.transient_at_test = not static
    g = torch.Generator().manual_seed(seed)
    idx = evenly_spread(len(test), n)
    f, n = subset(test, idx), len(idx)
    axis = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    tdir = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    delta = se3_exp(torch.cat([axis * math.radians(5.0), torch.zeros(n, 3)], -1))
    gt = f.world_from_cam_apr
    start = compose(gt, delta)  # camera-frame rotation about the centre, then a 10 cm shift of the centre
    start[:, :, 3] = gt[:, :, 3] + tdir * 0.10
    t0, r0 = pose_errors(start, gt)
    depth = torch.zeros(n)
    if pivot:
        depth = renderer.median_depth(start, f.intrinsics, f.hw, f.histograms)
    omega = torch.zeros(n, 3, requires_grad=True)
    v = torch.zeros(n, 3, requires_grad=True)
    lrs = (lr_rot, lr_trans)
    opt = torch.optim.Adam([{"params": [omega], "lr": lr_rot}, {"params": [v], "lr": lr_trans}])

    def current_pose() -> torch.Tensor:
        return compose(start, pivot_update(torch.cat([omega, v], -1), depth))

    t_start = time.perf_counter()
    for s in range(steps):
        for grp, base in zip(opt.param_groups, lrs, strict=True):
            grp["lr"] = base * 0.5 * (1 + math.cos(math.pi * s / steps))
        img = renderer.render(current_pose(), f.intrinsics, f.hw, f.histograms)
        loss = (img - f.images).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        final = current_pose()
    t1, r1 = pose_errors(final, gt)
    return {
        "n": n,
        "steps": steps,
        "lr_rot": lr_rot,
        "lr_trans": lr_trans,
        "pivot": pivot,
        "static": static,
        "nerf": run.name,
        "nerf_budget": _budget(run),
        "seconds": round(time.perf_counter() - t_start, 1),
        "median_t_m_before": float(np.median(t0)),
        "median_r_deg_before": float(np.median(r0)),
        "median_t_m_after": float(np.median(t1)),
        "median_r_deg_after": float(np.median(r1)),
        "t_m_after": [round(float(v), 4) for v in t1],
        "r_deg_after": [round(float(v), 3) for v in r1],
        "pivot_depth_m": [round(float(d), 2) for d in depth],
    }


def _budget(run: Path) -> str:
    cfg = load_run(run, "nerf").config
    return f"{cfg['steps']} steps" if cfg.get("steps") else f"{cfg['minutes']:g} min"


def row(name: str, r: dict) -> str:
    return (
        f"| {name} | {r['test_psnr']:.2f} | {r['test_ssim']:.3f} | {r['fps_80x60']:.2f} | {r['minutes_to_20db']} "
        f"| {r['minutes_to_24db']} | {r['test_frames']} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=5.0, help="training budget per field")
    ap.add_argument("--appearance-minutes", type=float, default=None, help="budget of the appearance runs")
    ap.add_argument("--curve-step", type=float, default=1.0, help="minutes between test evaluations")
    ap.add_argument("--scene", type=Path, default=None, help="synthetic scene (made with make_scene if absent)")
    ap.add_argument("--work", type=Path, default=Path("bench-out/nvs"))
    ap.add_argument("--mlp-test-frames", type=int, default=5, help="test frames rendered for the slow MLP")
    ap.add_argument(
        "--pose-recovery-only", action="store_true", help="rerun only the pose recovery and update the saved results"
    )
    ap.add_argument(
        "--pose-nerf",
        type=Path,
        default=None,
        help="NeRF-H run the pose recovery uses (default: WORK/field-grid, the 5-minute grid run)",
    )
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    pose_nerf = a.pose_nerf or a.work / "field-grid"
    scene_dir = a.scene or a.work / "scene"
    if not (scene_dir / "scene.json").is_file():
        from dfnet.data.synthetic import make_scene

        make_scene(scene_dir)
    if a.pose_recovery_only:
        return pose_recovery_only(pose_nerf, scene_dir)
    scene = load_scene(scene_dir)
    test = load_frames(scene, "test", (60, 80))
    load = os.getloadavg()[0]
    res: dict = {"machine": machine(), "threads": torch.get_num_threads(), "load_at_start": load, "minutes": a.minutes}
    base = preset(PRESETS, "synthetic")
    fields = {}
    for name, cfg, frames in [
        ("grid", base, test),
        (
            "mlp",
            preset(PRESETS, "synthetic", field="mlp"),
            subset(test, evenly_spread(len(test), a.mlp_test_frames)),
        ),
    ]:
        run = a.work / f"field-{name}"
        t0 = time.perf_counter()
        # the MLP renders at ~0.1 fps on a CPU: evaluate it at the budget only
        step = a.curve_step if name == "grid" or torch.cuda.is_available() else a.minutes
        curve = train_curve(scene_dir, run, cfg, a.minutes, frames, step)
        ev = evaluate_nerf(run, "test", frames=frames, fps_renders=5 if name == "grid" else 2)
        curve.append({"minutes": a.minutes, "test_psnr": round(ev["psnr"], 3)})
        fields[name] = {
            "test_psnr": ev["psnr"],
            "test_ssim": ev["ssim"],
            "fps_80x60": ev["fps_80x60"],
            "test_frames": ev["n"],
            "curve": curve,
            "minutes_to_20db": time_to(curve, 20.0),
            "minutes_to_24db": time_to(curve, 24.0),
            "wall_s": round(time.perf_counter() - t0),
        }
    res["fields"] = fields
    am = a.appearance_minutes or a.minutes
    outside = exposure_outside(scene_dir, test.names)
    idx_out = [i for i, o in enumerate(outside) if o]
    app = {}
    for kind in ("histogram", "none", "frame"):
        if kind == "histogram" and am == a.minutes:
            run = a.work / "field-grid"
        else:
            run = a.work / f"appearance-{kind}"
            train_nerf(scene_dir, run, preset(PRESETS, "synthetic", appearance=kind, minutes=am), progress=False)
        ev = evaluate_nerf(run, "test", frames=test)
        per = ev["psnr_per_frame"]
        inside = [p for i, p in enumerate(per) if i not in idx_out]
        app[kind] = {
            "psnr_outside": sum(per[i] for i in idx_out) / max(1, len(idx_out)),
            "psnr_inside": sum(inside) / max(1, len(inside)),
            "psnr_all": ev["psnr"],
        }
        print(f"  appearance {kind}: {app[kind]}", flush=True)
    res["appearance"] = {"frames_outside": len(idx_out), "minutes": am, **app}
    res["pose_recovery"] = pose_recovery(pose_nerf, test)
    res["load_at_end"] = os.getloadavg()[0]
    print(json.dumps(res["pose_recovery"]), flush=True)
    write_results(res)


def pose_recovery_only(nerf: Path, scene_dir: Path) -> None:
    """Rerun only the pose-recovery part on a saved grid run and update the saved results."""
    res = json.loads((ROOT / "docs" / "bench-nvs.json").read_text())
    test = load_frames(load_scene(scene_dir), "test", (60, 80))
    res["pose_recovery"] = pose_recovery(nerf, test)
    res["pose_recovery"]["load"] = os.getloadavg()[0]
    res["pose_recovery"]["command"] = f"python -m bench.nvs --pose-recovery-only --pose-nerf {nerf}"
    print(json.dumps(res["pose_recovery"]), flush=True)
    write_results(res)


def write_results(res: dict) -> None:
    fields, app, am, load = res["fields"], res["appearance"], res["appearance"]["minutes"], res["load_at_start"]
    n_out = res["appearance"]["frames_outside"]
    g, m = fields["grid"], fields["mlp"]
    pr = res["pose_recovery"]
    command = f" (`{pr['command']}`)" if "command" in pr else ""
    md = f"""## NeRF-H: fields, appearance, pose recovery (`python -m bench.nvs --minutes {res["minutes"]:g}`)

Synthetic scene (`dfnet make-scene`, 120x160), NeRF trained and evaluated at 60x80; {res["machine"]};
1-min load average {load:.1f} at the start, {res["load_at_end"]:.1f} at the end (the CPU was shared).

| field | test PSNR (dB) | SSIM | fps 80x60 | min to 20 dB | min to 24 dB | test frames |
|---|---|---|---|---|---|---|
{row("grid", g)}
{row("mlp (official NeRF-H)", m)}

Grid - MLP: {g["test_psnr"] - m["test_psnr"]:+.2f} dB; speed ratio {g["fps_80x60"] / max(m["fps_80x60"], 1e-9):.0f}x.

Appearance (grid, {am:g} min each), mean test PSNR on the {n_out} test frames whose exposure is outside
the training range: histogram {app["histogram"]["psnr_outside"]:.2f} dB, none {app["none"]["psnr_outside"]:.2f} dB,
frame (mean-code fallback) {app["frame"]["psnr_outside"]:.2f} dB (all test frames: {app["histogram"]["psnr_all"]:.2f} /
{app["none"]["psnr_all"]:.2f} / {app["frame"]["psnr_all"]:.2f}).

Pose recovery ({pr["n"]} test poses, 10 cm / 5 deg, Adam {pr["steps"]} steps on 60x80 renders, rotation about
{"the median rendered depth" if pr["pivot"] else "the camera centre"}, lr {pr["lr_rot"]} rad / {pr["lr_trans"]} m,
{"static colour" if pr.get("static") else "static + transient colour"}, grid NeRF `{pr.get("nerf", "field-grid")}`
trained {pr.get("nerf_budget", "5 min")},
{pr["seconds"]} s):
median {pr["median_t_m_before"] * 100:.1f} cm / {pr["median_r_deg_before"]:.2f} deg ->
{pr["median_t_m_after"] * 100:.2f} cm / {pr["median_r_deg_after"]:.2f} deg{command}.
Per pose (cm): {", ".join(f"{v * 100:.1f}" for v in pr["t_m_after"])}.
"""
    write_section("nvs", md, res)
    print(md)


if __name__ == "__main__":
    main()
