#!/usr/bin/env python3
"""Renders GRAB contact heatmaps in Workbench: the open body's right hand closed around the YCB
mustard bottle, annotated with the add-on's "Compute contacts" over a few frames.

    .venv/bin/python scripts/render_contact_heatmap.py --out out/contacts

Writes `contacts.blend` and Workbench renders: `heatmap_grasp.png` (hand and bottle),
`heatmap_hand.png` (the bottle left out), `heatmap_bottle.png` (the body left out) and
`heatmap_body.png`. Contact regions show yellow (rare) to red (every frame), grey elsewhere (the
heatmap colour attribute; Workbench colour type "Attribute"). Placing the bottle in the hand is set-up
arithmetic here, not add-on code.
"""
import argparse
import time
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix, Vector

from source_addon import enable_source_addon

REPO = Path(__file__).resolve().parents[1]
ADDON = "hoikit_heatmap_addon"  # the add-on from the source tree, under a name of its own
BOTTLE = REPO / "tests" / "data" / "meshes" / "ycb_006_mustard_bottle.obj"
FINGERS = ("index", "middle", "ring", "pinky")
CURL = (0.9, 1.1, 0.8)  # flexion of finger joints 1, 2, 3 (radians)
FRAMES = 8
BACKGROUND = (0.92, 0.93, 0.95)


def hand_frame(model):
    """Model-space (palm centre, palm normal, across-the-palm axis, finger direction) of the right
    hand at rest, from its joints: the knuckles span the palm, the fingers point away from the wrist."""
    names = model.joint_names
    j = model.joints_rest()
    wrist = j[names.index("right_wrist")]
    knuckles = np.array([j[names.index(f"right_{f}1")] for f in FINGERS])
    along = knuckles.mean(0) - wrist
    along /= np.linalg.norm(along)
    across = knuckles[0] - knuckles[-1]  # index to pinky
    across -= along * (across @ along)
    across /= np.linalg.norm(across)
    normal = np.cross(along, across)  # the palm side of a right hand (thumb side = index side)
    return (wrist + knuckles.mean(0)) / 2, normal, across, along


def curl_pose(model, across):
    """Finger flexion about the across-the-palm axis (each bone's local axes are the model's)."""
    pose = np.zeros((model.num_joints, 3), np.float32)
    for finger in FINGERS:
        for k, angle in zip((1, 2, 3), CURL):
            pose[model.joint_names.index(f"right_{finger}{k}")] = -angle * across
    return pose


def add_bottle(context, palm, normal, across, along):
    """The bottle's long axis across the palm, pressed into it (Blender axes)."""
    from hoikit.mesh import load_mesh

    vertices, faces = load_mesh(BOTTLE)
    mesh = bpy.data.meshes.new("mustard_bottle")
    mesh.from_pydata(vertices.tolist(), [], faces.tolist())
    obj = bpy.data.objects.new("mustard_bottle", mesh)
    context.scene.collection.objects.link(obj)
    to_blender = lambda p: Vector((p[0], -p[2], p[1]))  # noqa: E731  (model Y up → Blender Z up)
    x, z = to_blender(along), to_blender(across)
    y = z.cross(x)
    rotation = Matrix((x, y, z)).transposed().to_4x4()
    centre = to_blender(palm + normal * 0.02)  # the bottle's flat side 1 mm into the palm
    obj.matrix_world = Matrix.Translation(centre) @ rotation
    return obj, to_blender(normal)


def key_squeeze(obj, normal):
    """The bottle slides 1.5 mm per frame into the palm and back: contact varies over frames."""
    base = obj.location.copy()
    for f in range(FRAMES):
        obj.location = base - normal * (0.0015 * (f - FRAMES / 2))
        obj.keyframe_insert("location", frame=1 + f)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, FRAMES


def setup_workbench(scene, width, height):
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.image_settings.file_format = 'PNG'
    scene.view_settings.view_transform = 'Standard'
    shading = scene.display.shading
    shading.light, shading.color_type = 'STUDIO', 'VERTEX'  # the active colour attribute
    shading.show_cavity = True
    scene.world = scene.world or bpy.data.worlds.new("World")
    scene.world.color = BACKGROUND


def look_at(scene, target, direction, distance, lens=50):
    camera = bpy.data.objects.get("Camera") or bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    if camera.name not in scene.collection.objects:
        scene.collection.objects.link(camera)
    camera.data.lens = lens
    direction = Vector(direction).normalized()
    camera.location = Vector(target) + direction * distance
    camera.rotation_euler = (-direction).to_track_quat('-Z', 'Y').to_euler()
    scene.camera = camera


def render(scene, path, hidden=()):
    """A still with `hidden` objects left out."""
    for obj in hidden:
        obj.hide_render = True
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    for obj in hidden:
        obj.hide_render = False
    return path


def bounds(obj):
    """World bounding box (min, max) of an object's evaluated mesh."""
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    co = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("co", co)
    evaluated.to_mesh_clear()
    m = np.asarray(obj.matrix_world)
    world = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    return world.min(0), world.max(0)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "contacts")
    parser.add_argument("--resolution", type=int, nargs=2, default=(800, 800), metavar=("W", "H"))
    args = parser.parse_args(argv)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    enable_source_addon(ADDON, "render")
    import hoikit

    bpy.ops.wm.read_homefile(use_empty=True)
    context = bpy.context
    bpy.ops.hoikit.add_body(source='OPEN')
    armature = context.active_object
    model = hoikit.open_body()
    palm, normal, across, along = hand_frame(model)
    for name, q in zip(model.joint_names, hoikit.rotations.aa_to_quat(curl_pose(model, across))):
        armature.pose.bones[name].rotation_quaternion = q.tolist()
    bottle, push = add_bottle(context, palm, normal, across, along)
    key_squeeze(bottle, push)
    context.scene.hoikit_contacts.object = bottle
    context.view_layer.objects.active = armature
    bpy.ops.hoikit.compute_contacts()
    scene = context.scene
    scene.frame_set(FRAMES // 2)
    setup_workbench(scene, *args.resolution)
    body = next(c for c in armature.children if c.type == 'MESH')
    hand = Vector((palm[0], -palm[2], palm[1]))
    side = push.cross(Vector((0.0, 0.0, 1.0))).normalized()
    look_at(scene, hand, push * 0.6 + side * 0.5 + Vector((0.0, -0.3, 0.2)), 0.42)
    pngs = [render(scene, out / "heatmap_grasp.png"), render(scene, out / "heatmap_hand.png", [bottle])]
    look_at(scene, hand, -push + side * 0.3 + Vector((0.0, -0.3, 0.2)), 0.42)
    pngs.append(render(scene, out / "heatmap_bottle.png", [body]))
    lo, hi = bounds(body)
    look_at(scene, Vector((lo + hi) / 2), Vector((0.35, -1.0, 0.2)), 1.6 * float(hi[2] - lo[2]) + 1.0)
    pngs.append(render(scene, out / "heatmap_body.png"))
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "contacts.blend"))
    report = armature.children[0].get("hoikit_contacts_report", "")
    print(f"render: {len(report)} bytes of report; wrote {', '.join(p.name for p in pngs)} and contacts.blend "
          f"in {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
