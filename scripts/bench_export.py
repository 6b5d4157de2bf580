#!/usr/bin/env python3
"""Export benchmark (run by hand; issue 14): GLB of a 1,000-frame take on the open body written by
hoikit's Rust core against Blender's own glTF exporter (the add-on's *glTF binary* preset) on the
same scene, in the same run. Target: hoikit ≥ 10× faster.

    .venv/bin/python scripts/bench_export.py [--frames 1000]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "tests"))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    args = parser.parse_args(argv)
    import bpy
    from hoikit import contact, export, synthetic

    carry = synthetic.pick_and_carry(carry_s=args.frames / 30.0 - 8.0 / 3.0)  # its other phases last 8/3 s
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        take = tmp / "take.npz"
        contact.write_take(take, **carry)
        t = contact.read_take(take)
        started = time.perf_counter()
        out = export.export(take, tmp / "hoikit.glb")
        rust = time.perf_counter() - started
        addon = enable_addon(tmp)
        build_scene(addon, t)
        started = time.perf_counter()
        addon.exporting.run_preset(bpy.context, 'GLB', str(tmp / "blender.glb"))
        blender = time.perf_counter() - started
        sizes = out.stat().st_size / 1e6, (tmp / "blender.glb").stat().st_size / 1e6
    print(f"GLB of {t.num_frames} frames (open body, 55 joints, 1 object): hoikit (Rust) {rust:.3f} s, {sizes[0]:.1f} MB; "
          f"Blender's glTF exporter {blender:.2f} s, {sizes[1]:.1f} MB; hoikit {blender / rust:.0f}× faster "
          f"(target ≥ 10×: {'met' if blender / rust >= 10 else 'NOT met'})")


def enable_addon(tmp):
    import addon_utils

    (tmp / "addons").mkdir()
    (tmp / "addons" / "hoikit_dev_addon").symlink_to(REPO / "addon", target_is_directory=True)
    sys.path.insert(0, str(tmp / "addons"))
    return addon_utils.enable("hoikit_dev_addon", default_set=True)


def build_scene(addon, t):
    import bpy
    from hoikit import animation, open_body

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.hoikit.add_body()
    armature = bpy.context.active_object
    names = open_body().joint_names
    frames = np.arange(t.num_frames) + 1
    scene.render.fps, scene.frame_start, scene.frame_end = int(t.framerate), 1, t.num_frames
    armature.animation_data_create().action = bpy.data.actions.new("take")
    addon.keyframes.key_bone_rotations(armature, frames, names, animation.key_quaternions_from_aa(t.poses))
    addon.keyframes.key_bone_locations(armature, frames, names[:1], t.trans[:, None])
    axes = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)
    box = addon.import_scene.create_rigid_mesh(scene.collection, "box", t.object_vertices, t.object_faces)
    addon.import_scene.key_object_motion(box, frames, animation.key_quaternions_from_matrices(
        (axes @ t.object_rotations)[:, None])[:, 0], t.object_translations @ axes.T)


if __name__ == "__main__":
    main()
