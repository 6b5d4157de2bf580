#!/usr/bin/env python3
"""Demo job: the open body, posed with a few keyframes, saved and rendered headless.

    .venv/bin/python scripts/demo.py --out out/demo

Enables the add-on from the source tree, adds the open body (`hoikit.add_body`), keys a short
wave-and-step motion through the add-on's bulk keyframe helper, saves `demo.blend` and renders
two frames with Workbench (`frame_XXXX.png`; Workbench works without a GPU, EEVEE may not).
"""
import argparse
import time
from pathlib import Path

import bpy
import numpy as np

from source_addon import enable_source_addon

REPO = Path(__file__).resolve().parents[1]
ADDON = "hoikit_demo_addon"  # the add-on from the source tree, under a name of its own
FPS = 24
# Key poses: {frame: {joint: axis-angle in model axes (x left, y up, z forward)}}.
# Every bone's rest frame equals the model frame, so these are local SMPL-X rotations. The open
# body rests in an A-pose (upper arms ~50° below horizontal): z-rotations raise/lower the arms.
LEFT_ELBOW_FLEX = np.array([-0.66, -0.75, 0.0])  # bends the left forearm forward
RIGHT_ELBOW_FLEX = np.array([-0.66, 0.75, 0.0])
KEY_POSES = {
    1: {"left_shoulder": (0, 0, -0.5), "right_shoulder": (0, 0, 0.5),
        "left_elbow": 0.3 * LEFT_ELBOW_FLEX, "right_elbow": 0.3 * RIGHT_ELBOW_FLEX},
    24: {"right_shoulder": (0, 0, -1.7), "right_elbow": (0, 0, -0.5),
         "left_shoulder": (0, 0, -0.6), "left_elbow": 1.2 * LEFT_ELBOW_FLEX,
         "left_hip": (-0.6, 0, 0), "left_knee": (0.9, 0, 0), "right_hip": (0.2, 0, 0),
         "spine2": (0.08, 0, 0), "neck": (0, 0.35, 0), "head": (-0.1, 0.1, 0.1)},
    48: {"right_shoulder": (0, 0, -1.7), "right_elbow": (0, 0, -1.2),
         "left_shoulder": (0, 0, -0.6), "left_elbow": 1.2 * LEFT_ELBOW_FLEX,
         "right_hip": (-0.6, 0, 0), "right_knee": (0.9, 0, 0), "left_hip": (0.2, 0, 0),
         "spine2": (0.08, 0, 0), "neck": (0, -0.2, 0)},
}
RENDER_FRAMES = (12, 36)


def key_demo_motion(addon, armature, joint_names):
    import hoikit.rotations

    frames = np.array(sorted(KEY_POSES), dtype=np.float32)
    axis_angle = np.zeros((len(frames), len(joint_names), 3), dtype=np.float32)
    for f, frame in enumerate(sorted(KEY_POSES)):
        for joint, rotation in KEY_POSES[frame].items():
            axis_angle[f, joint_names.index(joint)] = rotation
    quaternions = hoikit.rotations.aa_to_quat(axis_angle)
    addon.keyframes.key_bone_rotations(armature, frames, joint_names, quaternions, "DemoMotion")
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "demo")
    parser.add_argument("--resolution", type=int, nargs=2, default=(720, 960), metavar=("W", "H"))
    args = parser.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    addon = enable_source_addon(ADDON, "demo")
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.hoikit.add_body(source='OPEN')
    armature = bpy.context.active_object
    mesh_obj = next(child for child in armature.children if child.type == 'MESH')
    joint_names = [b.name for b in armature.pose.bones]
    key_demo_motion(addon, armature, joint_names)
    headless = addon.headless
    headless.add_material(mesh_obj, headless.SKIN, "hoikit_skin")

    scene = bpy.context.scene
    headless.setup_workbench(scene, *args.resolution)
    lo, hi = headless.mesh_bounds([mesh_obj], range(scene.frame_start, scene.frame_end + 1, 6))
    headless.add_camera(lo, hi, args.resolution[0] / args.resolution[1])
    scene.frame_set(RENDER_FRAMES[0])
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "demo.blend"))
    pngs = headless.render_frames(scene, out, RENDER_FRAMES)
    print(f"demo: wrote {out / 'demo.blend'} and {', '.join(p.name for p in pngs)} "
          f"in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
