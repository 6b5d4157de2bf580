#!/usr/bin/env python3
"""Real-data check of the body fit (issues 4 and 10): the open body on CMU 02_05 and CMU 01_01.

    .venv/bin/python scripts/fit_real_cmu.py [--out out/fit_real_cmu] [--no-render]

1. Markers (issue 4): the open body fitted to all 1,854 frames of ``tests/data/c3d/cmu_02_05.c3d``
   with the shipped CMU 41 layout, through ``hoikit fit`` (so the command line is what is checked).
   Prints the residual median / p95 / max (targets: median ≤ 15 mm, p95 ≤ 30 mm), the worst
   markers, frames flagged, the speed, and a flipped-limb check: for knees and elbows, the bend
   of the posed limb away from its rest direction must not go the wrong way (hyperextension
   beyond 15°) in any frame. Renders ``markers.png``: the fitted body at three frames with the
   captured markers (red) and the body's fitted marker places (blue), each turned to face the camera.
2. Joints: the open body fitted to the joint positions of all frames of
   ``tests/data/bvh/cmu_01_01.bvh`` through ``hoikit fit-joints`` (the shipped ``cmu`` skeleton
   profile), printing the per-joint error.
3. Against CMU's own solve (issue 10, "body fits that look right"): marker fits of CMU 01_01 and
   02_05 (``hoikit fit --layout cmu41``), each compared with CMU's BVH of the same take through
   ``hoikit compare FIT.npz TAKE.bvh --markers TAKE.c3d`` (docs/compare.md). Prints per take a
   table of the medians with their targets and PASS/FAIL: pelvis vs ``Hips`` ≤ 8°, thorax
   (spine3) vs ``Spine1`` ≤ 10°, head vs ``Head`` (reported), hip and shoulder lines vs the
   waist / shoulder markers ≤ 3° (CMU's own beside), the spine/neck/head local rotations ≤ 15°
   each (CMU's beside), thigh, shin, upper-arm directions ≤ 6°, forearm ≤ 8°, marker residual
   median ≤ 5 mm and p95 ≤ 12 mm. For 02_05 only the local rotations and the residual median are
   targets; the rest is printed as information. Renders ``cmu_01_01_front.png`` and
   ``cmu_01_01_side.png``: at three frames (01_01 is forward jumps: a crouch, a still stand and a
   flight, see ``pick_frames``), the fitted body (its own joints and bones drawn on it,
   red) beside CMU's skeleton in the same world (blue, shifted to the right), turned by the
   fitted pelvis so that the body faces the camera (front) or shows its left side (side).
Writes ``report.json`` (every part, the compare reports and the pass/fail summary) next to the PNGs.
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
from hoikit import compare, layouts, rotations, skeletons  # noqa: E402
from hoikit.animation import c3d_points_m  # noqa: E402

C3D = DATA / "c3d" / "cmu_02_05.c3d"
BVH = DATA / "bvh" / "cmu_01_01.bvh"
TAKES = {"cmu_01_01": (DATA / "c3d" / "cmu_01_01.c3d", DATA / "bvh" / "cmu_01_01.bvh"),
         "cmu_02_05": (C3D, DATA / "bvh" / "cmu_02_05.bvh")}
# Issue 10 targets (medians). Per row: (key, target, targeted for 02_05 too).
LOCAL_PAIRS = (("spine1", ("LowerBack",)), ("spine2", ("Spine",)), ("spine3", ("Spine1",)),
               ("neck", ("Neck", "Neck1")), ("head", ("Head",)))
SEGMENTS = (("thigh", ("hip", "knee"), 6.0), ("shin", ("knee", "ankle"), 6.0),
            ("upper arm", ("shoulder", "elbow"), 6.0), ("forearm", ("elbow", "wrist"), 8.0))
SKELETON_FRAMES = ((300, "crouch"), (1375, "stand"), (2450, "flight"))  # 01_01 renders (see pick_frames)
RENDER_FRAMES = (0, 927, 1853)
HYPEREXTENSION_LIMIT_DEG = 15.0
# Limb: (joint, child joint, direction the limb bends towards, in the rest pose's model axes).
BENDS = {"left_knee": ("left_ankle", (0, 0, -1)), "right_knee": ("right_ankle", (0, 0, -1)),
         "left_elbow": ("left_wrist", (0, 0, 1)), "right_elbow": ("right_wrist", (0, 0, 1))}


def hoikit_cli(*args) -> str:
    """Run the ``hoikit`` command (the venv's script beside this Python, else ``-m hoikit.cli``)."""
    script = Path(sys.executable).with_name("hoikit")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "hoikit.cli"]
    done = subprocess.run(command + [str(a) for a in args], capture_output=True, text=True)
    if done.returncode:
        sys.exit(f"fit_real_cmu: hoikit {args[0]} failed: {done.stderr.strip()}")
    return done.stdout


def fit_markers(out: Path, take: str = "cmu_02_05") -> dict:
    result, report_path = out / f"{take}.npz", out / f"{take}_report.json"
    started = time.perf_counter()
    hoikit_cli("fit", TAKES[take][0], "--body", "open", "--layout", "cmu41", "--out", result, "--report", report_path)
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
    result, report_path = out / "cmu_01_01_joints.npz", out / "cmu_01_01_joints_report.json"
    hoikit_cli("fit-joints", BVH, "--skeleton", "cmu", "--out", result, "--report", report_path)
    report = json.loads(report_path.read_text())
    poses = np.load(result)["poses"].reshape(-1, 55, 3)  # the skeleton is Y up: model axes
    report["flipped"] = flipped_limbs(hoikit.open_body(), poses)
    return report


def compare_take(out: Path, take: str) -> dict:
    """``hoikit compare`` of the take's marker fit with CMU's BVH and the capture's markers."""
    c3d, bvh = TAKES[take]
    report_path = out / f"{take}_compare.json"
    hoikit_cli("compare", out / f"{take}.npz", bvh, "--markers", c3d, "--report", report_path)
    return json.loads(report_path.read_text())


def _median(stats):
    return None if stats is None else stats.get("median")


def issue10_rows(take: str, fit: dict, cmp: dict) -> list[dict]:
    """The issue-10 table of one take: per measure the fit's median, CMU's beside (where it has
    one), the target and pass/fail (``None`` where the measure is information only)."""
    full = take == "cmu_01_01"  # 02_05: only the locals and the residual median are targets
    rows = []

    def row(measure, value, target=None, cmu=None, unit="°", note="", targeted=full):
        target = target if targeted else None
        passed = None if target is None else (value is not None and value <= target)
        rows.append({"measure": measure, "fit": value, "cmu": cmu, "unit": unit, "target": target,
                     "passed": passed, "note": note})

    for joint, ref, target in (("pelvis", "Hips", 8.0), ("spine3", "Spine1", 10.0), ("head", "Head", None)):
        o = cmp["orientation"].get(joint)
        if o is None:
            row(f"{joint} orientation vs {ref}", None, target)
            continue
        rest = _median(o["without_offset_deg"])
        row(f"{'thorax (spine3)' if joint == 'spine3' else joint} orientation vs {ref}", _median(o["angle_deg"]),
            target, note=f"constant {o['offset_angle_deg']:.1f}° {o['offset_deg']}, varying {rest:.1f}°")
        c = o.get("marker_convention")
        if c:  # the skeletons' rest conventions for the segment, from the markers alone (docs/compare.md)
            row("  without the markers' rest convention", _median(c["without_deg"]),
                note=f"convention {c['angle_deg']:.1f}° {c['turn_deg']} ({'/'.join(c['markers'])})")
    for line, what in (("hips", "hip line vs waist markers"), ("shoulders", "shoulder line vs LSHO−RSHO")):
        e = cmp.get("lines_deg", {}).get(line)
        row(what, None if e is None else _median(e["fit"]), 3.0, cmu=None if e is None else _median(e.get("reference")))
    chain = cmp.get("neck_chain_deg")
    if chain:  # two joints share this turn: one of them carries at least half of it
        row("total turn thorax → head (neck + head)", _median(chain["fit_deg"]), cmu=f"{_median(chain['reference_deg']):.1f}°",
            note="a two-joint neck carries ≥ half of it at one joint")
    fit_local, ref_local = cmp["local_deg"]["fit"], cmp["local_deg"]["reference"]
    for joint, refs in LOCAL_PAIRS:
        cmu = " / ".join(f"{r} {_median(ref_local[r]):.1f}°" for r in refs if r in ref_local)
        row(f"local rotation {joint}", _median(fit_local.get(joint)), 15.0, cmu=cmu, targeted=True)
    for name, (a, b), target in SEGMENTS:
        for side in ("left", "right"):
            s = cmp["segments_deg"].get(f"{side}_{a}->{side}_{b}")
            row(f"{name} direction ({side})", _median(s), target, note="" if s is None else s["reference"])
    for seg, s in cmp["segments_deg"].items():  # the rest (feet, neck→head): information
        if not any(seg == f"{side}_{a}->{side}_{b}" for _, (a, b), _ in SEGMENTS for side in ("left", "right")):
            row(f"direction {seg}", _median(s), note=s["reference"])
    for joint, e in cmp.get("landmarks_mm", {}).items():  # where each skeleton puts its joint centres
        row(f"{joint} to {'/'.join(e['markers'])}", _median(e["fit_mm"]), cmu=_median(e["reference_mm"]), unit=" mm")
    overall = fit["residual_mm"]["overall"]
    row("marker residual median", overall["median"], 5.0, unit=" mm", targeted=True)
    row("marker residual p95", overall["p95"], 12.0, unit=" mm")
    row("joint distance to CMU (mapped joints)", _median(cmp["joint_distance_mm"]), unit=" mm")
    return rows


def print_table(take: str, fit: dict, cmp: dict, rows: list[dict]) -> None:
    print(f"\n{take.upper().replace('_', ' ', 1)} marker fit vs CMU's solve: {cmp['frames']} frames "
          f"(fit {fit['seconds']:.1f} s), offset {cmp['offset']}, axes {cmp['axes']}")

    def fmt(v, unit):
        return "–" if v is None else (v if isinstance(v, str) else f"{v:.1f}{unit}")

    cells = [("measure", "fit", "CMU", "target", "", "")]
    for r in rows:
        mark = "" if r["passed"] is None else ("PASS" if r["passed"] else "FAIL")
        value = fmt(r["fit"], r["unit"])
        if r["passed"] is False and r["fit"] is not None and round(r["fit"], 1) <= r["target"]:
            value = f"{r['fit']:.2f}{r['unit']}"  # a fail that one decimal would hide
        cells.append((r["measure"], value, fmt(r["cmu"], r["unit"]),
                      "" if r["target"] is None else f"≤ {r['target']:g}{r['unit']}", mark, r["note"]))
    width = [max(len(c[i]) for c in cells) for i in range(6)]
    for c in cells:
        print("  " + "  ".join(x.ljust(w) for x, w in zip(c, width)).rstrip())


# ---- the 01_01 renders: fitted body beside CMU's skeleton ----------------------------------------
BODY_JOINTS = 22  # pelvis … right_wrist: the body's own skeleton drawn on it (no hands, jaw, eyes)
FIT_COLOURS = ((0.8, 0.08, 0.08, 1.0), (0.55, 0.05, 0.05, 1.0))  # joints, bones
CMU_COLOURS = ((0.1, 0.35, 0.95, 1.0), (0.05, 0.2, 0.6, 1.0))
# The pelvis-to-head chains, drawn in their own colours so that a kinked spine stands out.
FIT_SPINE = ("pelvis", "spine1", "spine2", "spine3", "neck", "head")
CMU_SPINE = ("Hips", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head")
SPINE_COLOURS = {"fit": ((1.0, 0.6, 0.0, 1.0), (0.85, 0.45, 0.0, 1.0)), "cmu": ((0.0, 0.75, 0.75, 1.0), (0.0, 0.5, 0.55, 1.0))}


def pick_frames(positions, flagged, phases=SKELETON_FRAMES, window=120) -> list[tuple[int, str]]:
    """01_01 is a take of forward jumps with both feet: per (frame, phase), the frame within
    ±window (not flagged by the fit) that shows the phase best: ``crouch`` the lowest pelvis,
    ``flight`` the highest, ``stand`` the stillest pelvis at standing height (where the back
    should be straight)."""
    pelvis = positions[:, 0]
    height = pelvis[:, 2]
    speed = np.r_[0.0, np.linalg.norm(np.diff(pelvis, axis=0), axis=1)]
    standing = height > np.median(height) - 0.03
    score = {"crouch": -height, "flight": height, "stand": np.where(standing, -speed, -np.inf)}
    frames = []
    for f, phase in phases:
        f = min(f, len(positions) - 1)
        candidates = [k for k in range(max(0, f - window), min(len(positions), f + window + 1)) if k not in flagged]
        frames.append((int(max(candidates or [f], key=lambda k: score[phase][k])), phase))
    return frames


def _sphere(radius, segments=12, rings=7):
    """(vertices, faces) of a UV sphere at the origin."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.sin(theta)[:, None] * np.cos(phi), np.sin(theta)[:, None] * np.sin(phi),
                     np.cos(theta)[:, None] * np.ones_like(phi)], -1).reshape(-1, 3)
    verts = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]]) * radius
    faces = [(0, 1 + (i + 1) % segments, 1 + i) for i in range(segments)]
    for r in range(rings - 2):
        a, b = 1 + r * segments, 1 + (r + 1) * segments
        faces += [(a + i, a + (i + 1) % segments, b + (i + 1) % segments, b + i) for i in range(segments)]
    last, bottom = 1 + (rings - 2) * segments, len(verts) - 1
    faces += [(last + i, last + (i + 1) % segments, bottom) for i in range(segments)]
    return verts, faces


def _cylinder(a, b, radius, sides=8):
    """(vertices, faces) of an open cylinder from a to b (None when a and b coincide)."""
    d = b - a
    length = np.linalg.norm(d)
    if length < 1e-6:
        return None
    d = d / length
    u = np.cross(d, [0, 0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    phi = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    circle = radius * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v)
    verts = np.concatenate([a + circle, b + circle])
    faces = [(i, (i + 1) % sides, sides + (i + 1) % sides, sides + i) for i in range(sides)]
    return verts, faces


def _add_mesh(scene, name, parts, colour, in_front=False):
    """One Blender object from a list of (vertices, faces) parts, smooth shaded."""
    import bpy

    verts, faces, base = [], [], 0
    for v, f in parts:
        verts.append(v)
        faces += [tuple(i + base for i in face) for face in f]
        base += len(v)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.concatenate(verts).tolist(), [], faces)
    mesh.polygons.foreach_set("use_smooth", [True] * len(mesh.polygons))
    obj = bpy.data.objects.new(name, mesh)
    obj.color, obj.show_in_front = colour, in_front
    scene.collection.objects.link(obj)
    return obj


def _skeleton_parts(points, parents, joint_radius, bone_radius):
    ball_v, ball_f = _sphere(joint_radius)
    balls = [(ball_v + p, ball_f) for p in points]
    bones = [_cylinder(points[parent], points[j], bone_radius) for j, parent in enumerate(parents) if parent >= 0]
    return balls, [b for b in bones if b is not None]


def skeleton_panels(model, saved, fit: compare.Skeletal, ref: compare.Skeletal, frames, view: str) -> list[dict]:
    """Per frame, the body's vertices, its joints and CMU's joints in Blender's world (Z up, the
    capture's), turned about the vertical by the fitted pelvis (front: its forward axis towards
    the camera at −Y; side: its left axis towards the camera), CMU's skeleton shifted to the right."""
    poses = saved["poses"].reshape(len(saved["poses"]), -1, 3)
    at = [f for f, _ in frames]
    verts, joints = model.forward(poses[at], betas=saved["betas"][:model.num_betas], transl=saved["trans"][at])
    panels = []
    for k, (f, phase) in enumerate(frames):
        pelvis = fit.globals[f, fit.index("pelvis")]
        axis = pelvis[:, 2] if view == "front" else pelvis[:, 0]
        angle = -np.pi / 2 - np.arctan2(axis[1], axis[0])
        c, s = np.cos(angle), np.sin(angle)
        turn = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        centre = np.array([*fit.positions[f, 0, :2], 0.0])
        place = lambda p: (np.asarray(p, np.float64) - centre) @ turn.T  # noqa: E731
        body, body_joints, cmu = place(verts[k]), place(joints[k][:BODY_JOINTS]), place(ref.positions[f])
        cmu[:, 0] += body[:, 0].max() - cmu[:, 0].min() + 0.12
        middle = 0.5 * (body[:, 0].min() + cmu[:, 0].max())
        for p in (body, body_joints, cmu):
            p[:, 0] -= middle
        panels.append({"frame": int(f), "phase": phase, "verts": body, "joints": body_joints, "cmu": cmu})
    return panels


def render_skeleton_panels(png: Path, model, ref_names, ref_parents, panels, resolution=(1800, 1000)) -> None:
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.image_settings.color_mode, scene.render.image_settings.compression = 'RGB', 90
    scene.view_settings.view_transform = 'Standard'
    shading = scene.display.shading
    shading.light, shading.color_type, shading.show_cavity = 'STUDIO', 'OBJECT', True
    scene.world = scene.world or bpy.data.worlds.new("World")
    scene.world.color = (0.92, 0.93, 0.95)
    body_parents = [p if p < BODY_JOINTS else -1 for p in np.asarray(model.parents)[:BODY_JOINTS]]
    every = np.concatenate([np.concatenate([p["verts"], p["cmu"]]) for p in panels])
    low, high = every[:, 2].min(), every[:, 2].max()
    width = max(np.ptp(np.concatenate([p["verts"][:, 0], p["cmu"][:, 0]])) for p in panels) + 0.25
    for k, panel in enumerate(panels):
        shift = np.array([(k - (len(panels) - 1) / 2) * width, 0.0, -0.5 * (low + high)])
        body = _add_mesh(scene, "body", [(panel["verts"] + shift, np.asarray(model.faces).tolist())], (0.85, 0.7, 0.6, 1.0))
        body.data.polygons.foreach_set("use_smooth", [True] * len(body.data.polygons))
        for name, points, parents, names, spine, radii in (
                ("fit", panel["joints"], body_parents, model.joint_names[:BODY_JOINTS], FIT_SPINE, (0.016, 0.006)),
                ("cmu", panel["cmu"], ref_parents, ref_names, CMU_SPINE, (0.02, 0.008))):
            in_spine = np.array([n in spine for n in names])
            limbs = [p if not (in_spine[j] and p >= 0 and in_spine[p]) else -1 for j, p in enumerate(parents)]
            chain = [p if (in_spine[j] and p >= 0 and in_spine[p]) else -1 for j, p in enumerate(parents)]
            for part, keep, joint_parents, (joint_colour, bone_colour) in (
                    ("limbs", ~in_spine, limbs, FIT_COLOURS if name == "fit" else CMU_COLOURS),
                    ("spine", in_spine, chain, SPINE_COLOURS[name])):
                balls, bones = _skeleton_parts(points + shift, joint_parents, *radii)
                _add_mesh(scene, f"{name}_{part}_joints", [b for b, k in zip(balls, keep) if k], joint_colour, in_front=True)
                if bones:
                    _add_mesh(scene, f"{name}_{part}_bones", bones, bone_colour, in_front=True)
        bpy.ops.object.text_add(location=(shift[0] - 0.45 * width + 0.05, 0, low + shift[2] - 0.1),
                                rotation=(np.pi / 2, 0, 0))
        text = bpy.context.active_object
        text.data.body = f"frame {panel['frame']} ({panel['phase']}): fit | CMU"
        text.data.size, text.color = 0.07, (0.1, 0.1, 0.2, 1)
    w, h = resolution
    total, height = len(panels) * width, high - low + 0.35
    scale = 1.04 * max(total, height * w / h)
    bpy.ops.object.text_add(location=(-0.5 * total + 0.05, 0, -0.06 + 0.5 * scale * h / w - 0.1), rotation=(np.pi / 2, 0, 0))
    text = bpy.context.active_object
    text.data.body = ("the fit: the body with its joints (red, spine chain orange)    CMU's BVH solve in the same world "
                      "(blue, spine chain cyan), shifted right")
    text.data.size, text.color = 0.06, (0.1, 0.1, 0.2, 1)
    camera = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    camera.data.type = 'ORTHO'
    camera.data.ortho_scale = scale
    camera.location = (0, -10, -0.06)
    camera.rotation_euler = (np.pi / 2, 0, 0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.filepath = str(png)
    bpy.ops.render.render(write_still=True)


def render_skeletons(out: Path, model, take: str, fit_report: dict, cmp: dict) -> list[Path]:
    """``TAKE_front.png`` and ``TAKE_side.png``: the fitted body beside CMU's skeleton at three frames."""
    from hoikit.bvh import read_bvh

    npz = out / f"{take}.npz"
    saved = np.load(npz)
    fit, _ = compare.fit_skeletal(npz, model)
    profile = skeletons.load("cmu")
    bvh = read_bvh(TAKES[take][1])
    offset = int(cmp["offset"])
    ref = compare.reference_skeletal(bvh, compare.parse_axes(profile.capture_axes or "z,x,y"), profile.scale_m,
                                     slice(offset, offset + len(fit.positions)))
    frames = pick_frames(fit.positions, set(fit_report["frames_flagged"]["frames"]))
    pngs = []
    for view in ("front", "side"):
        png = out / f"{take}_{view}.png"
        render_skeleton_panels(png, model, ref.names, list(ref.parents), skeleton_panels(model, saved, fit, ref, frames, view))
        pngs.append(png)
    return pngs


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

    # Issue 10: marker fits against CMU's own solve of the same takes.
    fits = {"cmu_01_01": fit_markers(out, "cmu_01_01"), "cmu_02_05": markers}
    takes = {}
    for take, fit in fits.items():
        cmp = compare_take(out, take)
        rows = issue10_rows(take, fit, cmp)
        print_table(take, fit, cmp, rows)
        takes[take] = {"passed": all(r["passed"] is not False for r in rows),
                       "failed": [r["measure"] for r in rows if r["passed"] is False],
                       "table": rows, "compare": cmp, "fit": {k: v for k, v in fit.items() if k != "flipped"}}
    looks_right = all(t["passed"] for t in takes.values())
    (out / "report.json").write_text(json.dumps(
        {"markers": markers, "joints": joints, "passed": passed,
         "issue10": {"passed": looks_right, "takes": takes}}, indent=1, allow_nan=False))
    if not args.no_render:
        print(f"rendered {render_markers(out, model, saved)}")
        for png in render_skeletons(out, model, "cmu_01_01", fits["cmu_01_01"], takes["cmu_01_01"]["compare"]):
            print(f"rendered {png}")
    print("acceptance (issue 4, 02_05 markers):", "PASS" if passed else "FAIL")
    for take, t in takes.items():
        print(f"issue 10, {take}:", "PASS" if t["passed"] else f"FAIL ({', '.join(t['failed'])})")
    return 0 if passed and looks_right else 1


if __name__ == "__main__":
    sys.exit(main())
