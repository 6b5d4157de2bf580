#!/usr/bin/env python3
"""Real-data check of the body fit (issue 4 acceptance): the open body on CMU 02_05 and CMU 01_01.

    .venv/bin/python scripts/fit_real_cmu.py [--out out/fit_real_cmu] [--no-render]

1. Markers: the open body fitted to all 1,854 frames of ``tests/data/c3d/cmu_02_05.c3d`` with
   the shipped CMU 41 layout, through ``hoikit fit`` (so the command line is what is checked).
   Prints the residual median / p95 / max (targets: median ≤ 15 mm, p95 ≤ 30 mm), the worst
   markers, frames flagged, the speed, and a flipped-limb check: for knees and elbows, the bend
   of the posed limb away from its rest direction must not go the wrong way (hyperextension
   beyond 15°) in any frame. Renders ``markers.png``: the fitted body at three frames with the
   captured markers (red) and the body's fitted marker places (blue), each turned to face the camera.
2. Joints: the open body fitted to the joint positions of all frames of
   ``tests/data/bvh/cmu_01_01.bvh`` through ``hoikit fit-joints`` (the shipped ``cmu`` skeleton
   profile), printing the per-joint error.
Writes ``report.json`` (both parts) next to the PNG.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "scripts"))

import hoikit  # noqa: E402
from hoikit import layouts, rotations  # noqa: E402
from hoikit.animation import c3d_points_m  # noqa: E402

C3D = DATA / "c3d" / "cmu_02_05.c3d"
BVH = DATA / "bvh" / "cmu_01_01.bvh"
RENDER_FRAMES = (0, 927, 1853)
HYPEREXTENSION_LIMIT_DEG = 15.0
# Limb: (joint, child joint, direction the limb bends towards, in the rest pose's model axes).
BENDS = {"left_knee": ("left_ankle", (0, 0, -1)), "right_knee": ("right_ankle", (0, 0, -1)),
         "left_elbow": ("left_wrist", (0, 0, 1)), "right_elbow": ("right_wrist", (0, 0, 1))}


def fit_markers(out: Path) -> dict:
    result, report_path = out / "cmu_02_05.npz", out / "cmu_02_05_report.json"
    command = [sys.executable, "-m", "hoikit.cli", "fit", str(C3D), "--body", "open", "--layout", "cmu41",
               "--out", str(result), "--report", str(report_path)]
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode:
        sys.exit(f"fit_real_cmu: hoikit fit failed: {done.stderr.strip()}")
    report = json.loads(report_path.read_text())
    report["wall_seconds"] = time.perf_counter() - started
    return report


def bend_angles(model, full_pose) -> dict:
    """Per limb, (F,) signed bend (degrees) of the child bone about the joint in the parent's
    frame: positive towards the limb's natural bend, negative = hyperextension."""
    rest = dict(zip(model.joint_names, model.joints_rest().astype(np.float64)))
    names = model.joint_names
    out = {}
    for joint, (child, toward) in BENDS.items():
        d = rest[child] - rest[joint]
        d /= np.linalg.norm(d)
        axis = np.cross(d, toward)
        axis /= np.linalg.norm(axis)
        r = rotations.aa_to_matrix(full_pose[:, names.index(joint)]).astype(np.float64)
        posed = r @ d
        out[joint] = np.degrees(np.arctan2(np.cross(d, posed) @ axis, posed @ d))
    return out


def flipped_limbs(model, full_pose) -> dict:
    angles = bend_angles(model, full_pose)
    return {joint: {"min_bend_deg": float(a.min()), "max_bend_deg": float(a.max()),
                    "frames_hyperextended": int(np.count_nonzero(a < -HYPEREXTENSION_LIMIT_DEG))}
            for joint, a in angles.items()}


def render_markers(out: Path, model, saved) -> Path:
    """The fitted body at RENDER_FRAMES with captured (red) and fitted (blue) markers."""
    from make_layouts import Panel, render

    c3d = hoikit.read_c3d(C3D)
    fitted = layouts.from_placement(saved["hoikit_marker_labels"], saved["hoikit_marker_vertex"],
                                    saved["hoikit_marker_face"], saved["hoikit_marker_barycentric"],
                                    saved["hoikit_marker_offset"], model)
    captured = c3d_points_m(c3d)[:, [c3d.labels.index(label) for label in fitted.labels]]
    poses = saved["poses"].reshape(len(saved["poses"]), -1, 3)
    frames = list(RENDER_FRAMES)
    verts, _ = model.forward(poses[frames], betas=saved["betas"][:model.num_betas], transl=saved["trans"][frames])
    panels = []
    for k, f in enumerate(frames):
        to_model = lambda p: layouts.world_to_model(p, "z")  # noqa: E731  (the renderer takes model axes)
        facing = rotations.aa_to_matrix(poses[f, 0])[:, 2]  # the body's forward (+Z) in the Z-up world
        angle = -np.pi / 2 - np.arctan2(facing[1], facing[0])  # turn it towards the camera (−Y)
        panels.append(Panel(to_model(verts[k]), model.faces, to_model(captured[f]), view=angle,
                            extra_points=to_model(fitted.surface_points(verts[k], model.faces))))
    png = out / "markers.png"
    render(png, panels, resolution=(1800, 1000))
    return png


def fit_bvh_joints(out: Path) -> dict:
    result, report_path = out / "cmu_01_01.npz", out / "cmu_01_01_report.json"
    command = [sys.executable, "-m", "hoikit.cli", "fit-joints", str(BVH), "--skeleton", "cmu",
               "--out", str(result), "--report", str(report_path)]
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode:
        sys.exit(f"fit_real_cmu: hoikit fit-joints failed: {done.stderr.strip()}")
    report = json.loads(report_path.read_text())
    poses = np.load(result)["poses"].reshape(-1, 55, 3)  # the skeleton is Y up: model axes
    report["flipped"] = flipped_limbs(hoikit.open_body(), poses)
    return report


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "fit_real_cmu")
    parser.add_argument("--no-render", action="store_true")
    args = parser.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)

    markers = fit_markers(out)
    model = hoikit.open_body()
    saved = np.load(out / "cmu_02_05.npz")
    # Only the root differs between the npz (Z-up world) and the model frame: limb bends are local.
    markers["flipped"] = flipped_limbs(model, saved["poses"].reshape(len(saved["poses"]), -1, 3))
    overall = markers["residual_mm"]["overall"]
    worst = sorted(markers["residual_mm"]["per_marker"].items(), key=lambda kv: -kv[1]["p95"])[:6]
    print(f"CMU 02_05 markers: {markers['frames']} frames in {markers['seconds']:.1f} s "
          f"({markers['frames_per_second']:.0f} frames/s): residual median {overall['median']:.1f} mm "
          f"(≤ 15), p95 {overall['p95']:.1f} mm (≤ 30), max {overall['max']:.1f} mm")
    print("  worst markers (p95 mm): " + ", ".join(f"{k} {v['p95']:.1f}" for k, v in worst))
    flagged = {k: v for k, v in markers["frames_flagged"].items() if k != "frames"}
    print(f"  frames flagged: {flagged}")
    for joint, check in markers["flipped"].items():
        print(f"  {joint}: bend {check['min_bend_deg']:.1f}…{check['max_bend_deg']:.1f}°, "
              f"{check['frames_hyperextended']} frames hyperextended beyond {HYPEREXTENSION_LIMIT_DEG:.0f}°")

    joints = fit_bvh_joints(out)
    print(f"CMU 01_01 joints: {joints['frames']} frames in {joints['seconds']:.1f} s: error mean "
          f"{joints['error_mm']['mean']:.1f} mm, median {joints['error_mm']['median']:.1f} mm")
    for name, s in joints["per_joint_mm"].items():
        print(f"  {name:>14} → {joints['mapped'][name]:<15} mean {s['mean_mm']:6.1f}  median {s['median_mm']:6.1f}"
              f"  max {s['max_mm']:6.1f} mm")
    passed = overall["median"] <= 15 and overall["p95"] <= 30 and \
        all(c["frames_hyperextended"] == 0 for c in markers["flipped"].values())
    (out / "report.json").write_text(json.dumps({"markers": markers, "joints": joints, "passed": passed}, indent=1))
    if not args.no_render:
        print(f"rendered {render_markers(out, model, saved)}")
    print("acceptance:", "PASS" if passed else "FAIL")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
