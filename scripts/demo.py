#!/usr/bin/env python3
"""Demo job: the open body, posed with a few keyframes, saved and rendered headless.

    .venv/bin/python scripts/demo.py --out out/demo

Enables the add-on from the source tree, adds the open body (`hoikit.add_body`), keys a short
wave-and-step motion through the add-on's bulk keyframe helper, saves `demo.blend` and renders
two frames with Workbench (`frame_XXXX.png`; Workbench works without a GPU, EEVEE may not).
"""
import argparse
import math
import time
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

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
SKIN = (0.80, 0.56, 0.45, 1.0)
BACKGROUND = (0.92, 0.93, 0.95)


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


def add_material(mesh_obj):
    material = bpy.data.materials.new("hoikit_skin")
    material.diffuse_color = SKIN  # what Workbench shows with color_type 'MATERIAL'
    mesh_obj.data.materials.append(material)


def body_bounds(mesh_obj, frames):
    """World-space bounding box of the deformed body over `frames`."""
    scene, points = bpy.context.scene, []
    for frame in frames:
        scene.frame_set(frame)
        evaluated = mesh_obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = evaluated.to_mesh()
        co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        evaluated.to_mesh_clear()
        points.append(co.reshape(-1, 3))
    points = np.concatenate(points)
    return points.min(axis=0), points.max(axis=0)


def add_camera(lo, hi, aspect, margin=1.25):
    """A 3/4 front view (the body faces -Y) that fits the whole bounding box."""
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(camera)
    camera.data.lens, camera.data.sensor_fit = 50, 'VERTICAL'
    centre, size = Vector((lo + hi) / 2), Vector(hi - lo)
    half_tan_y = math.tan(camera.data.angle_y / 2)
    half_width = 0.5 * math.hypot(size.x, size.y)  # seen from the side, depth adds to width
    distance = margin * max(size.z / 2 / half_tan_y, half_width / (half_tan_y * aspect))
    direction = Vector((0.45, -1.0, 0.12)).normalized()
    camera.location = centre + direction * (distance + half_width)
    camera.rotation_euler = (-direction).to_track_quat('-Z', 'Y').to_euler()
    bpy.context.scene.camera = camera


def setup_workbench(scene, width, height):
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = 'PNG'
    scene.view_settings.view_transform = 'Standard'  # show the material colour as set
    shading = scene.display.shading
    shading.light, shading.color_type = 'STUDIO', 'MATERIAL'
    shading.show_shadows, shading.show_cavity = False, True  # hard shadows streak the torso
    scene.world = scene.world or bpy.data.worlds.new("World")
    scene.world.color = BACKGROUND  # Workbench's render background


def render_frames(scene, out, frames):
    paths = []
    for frame in frames:
        scene.frame_set(frame)
        scene.render.filepath = str(out / f"frame_{frame:04d}.png")
        bpy.ops.render.render(write_still=True)
        paths.append(Path(scene.render.filepath))
    return paths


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
    add_material(mesh_obj)

    scene = bpy.context.scene
    setup_workbench(scene, *args.resolution)
    lo, hi = body_bounds(mesh_obj, range(scene.frame_start, scene.frame_end + 1, 6))
    add_camera(lo, hi, args.resolution[0] / args.resolution[1])
    scene.frame_set(RENDER_FRAMES[0])
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "demo.blend"))
    pngs = render_frames(scene, out, RENDER_FRAMES)
    print(f"demo: wrote {out / 'demo.blend'} and {', '.join(p.name for p in pngs)} "
          f"in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
