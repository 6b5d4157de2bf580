"""Objects for imports: marker and skeleton armatures, rigid meshes, timeline markers, rollback.

No maths: positions arrive in Blender axes and metres, quaternions in key form (`hoikit.animation`).
"""
from contextlib import contextmanager

import bpy
import numpy as np

from . import keyframes, rig

# Objects first: removing them frees their data for removal (shape keys go with their mesh).
ROLLBACK_COLLECTIONS = ("objects", "collections", "meshes", "armatures", "actions", "materials")
PROP_SOURCE_FILE = "hoikit_source_file"
PROP_SOURCE_RATE = "hoikit_source_rate"
PROP_SUBJECT = "hoikit_subject"
PROP_SUBJECTS = "hoikit_subjects"


@contextmanager
def rollback_on_error(context):
    """On any exception: remove what was created, restore the scene's timing and markers."""
    scene = context.scene
    before = {name: {d.session_uid for d in getattr(bpy.data, name)} for name in ROLLBACK_COLLECTIONS}
    markers = {m.as_pointer() for m in scene.timeline_markers}
    timing = scene_timing(scene)
    try:
        yield
    except BaseException:
        if context.mode != 'OBJECT':
            bpy.ops.object.mode_set(mode='OBJECT')
        for name in ROLLBACK_COLLECTIONS:
            collection = getattr(bpy.data, name)
            for datablock in [d for d in collection if d.session_uid not in before[name]]:
                collection.remove(datablock)
        for marker in [m for m in scene.timeline_markers if m.as_pointer() not in markers]:
            scene.timeline_markers.remove(marker)
        set_scene_timing(scene, *timing)
        raise


def scene_timing(scene):
    render = scene.render
    return render.fps, render.fps_base, scene.frame_start, scene.frame_end, scene.frame_current


def set_scene_timing(scene, fps, fps_base, frame_start, frame_end, frame_current):
    scene.render.fps, scene.render.fps_base = fps, fps_base
    # Start before end: Blender pushes the end along when the start passes it.
    scene.frame_start, scene.frame_end = frame_start, frame_end
    scene.frame_current = frame_current


def new_collection(context, name):
    collection = bpy.data.collections.new(name)
    target_collection(context).children.link(collection)
    return collection


def move_to_collection(collection, objects):
    for obj in objects:
        for other in obj.users_collection:
            other.objects.unlink(obj)
        collection.objects.link(obj)


def link_object(collection, name, data):
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    return obj


def target_collection(context):
    return context.collection or context.scene.collection


def set_source(obj, path, rate):
    obj[PROP_SOURCE_FILE] = str(path)
    obj[PROP_SOURCE_RATE] = float(rate)


def create_marker_armature(context, name, labels, bone_length):
    """An armature with one bone per label; returns (object, bone names as Blender made them unique).

    Bones rest at the origin along +Y with roll 0 (identity rest matrix), so a pose bone's
    location is the marker's position in the armature's space.
    """
    obj = link_object(target_collection(context), name, bpy.data.armatures.new(name))
    with rig.edit_mode(context, obj) as edit_bones:
        names = []
        for label in labels:
            bone = edit_bones.new(label)
            bone.head, bone.tail, bone.roll = (0.0, 0.0, 0.0), (0.0, bone_length, 0.0), 0.0
            names.append(bone.name)
    obj.data.show_names = True
    obj.show_in_front = True
    return obj, names


def key_markers(obj, bone_names, frames, positions, visibility):
    """Location keys where each marker was seen; its scale, keyed 1/0 (CONSTANT), hides it between.

    `positions` (N, P, 3) has NaN where a marker is missing; `visibility` holds per marker the
    (sample indices, values) of its scale keys. Missing samples get no location key: the curve
    bridges a gap while the marker is hidden.
    """
    frames = np.asarray(frames, dtype=np.float32)
    for p, (name, (indices, values)) in enumerate(zip(bone_names, visibility)):
        seen = ~np.isnan(positions[:, p, 0])
        if seen.any():
            keyframes.write_channels(obj, frames[seen], [
                keyframes.Channel(keyframes.pose_bone_path(name, "location"), i, positions[seen, p, i], name)
                for i in range(3)])
        keyframes.write_channels(obj, frames[indices], [
            keyframes.Channel(keyframes.pose_bone_path(name, "scale"), i, values, name) for i in range(3)],
            interpolation='CONSTANT')


def create_skeleton_armature(context, name, names, parents, heads, bone_length):
    """Bones at `heads` (Blender axes) pointing +Z with roll 0, like the body rig (rig.py): each
    bone's local axes are the source's Y-up axes, so its local rotations key 1:1."""
    obj = link_object(target_collection(context), name, bpy.data.armatures.new(name))
    with rig.edit_mode(context, obj) as edit_bones:
        for joint_name in names:
            edit_bones.new(joint_name)
        for joint_name, parent, (x, y, z) in zip(names, parents, np.asarray(heads).tolist()):
            bone = edit_bones[joint_name]
            bone.head, bone.tail, bone.roll = (x, y, z), (x, y, z + bone_length), 0.0
            if parent >= 0:
                bone.parent = edit_bones[names[parent]]
    for pose_bone in obj.pose.bones:
        pose_bone.rotation_mode = 'QUATERNION'
    return obj


def create_rigid_mesh(collection, name, vertices, faces):
    """A mesh object in `collection` from (V, 3) vertices (Blender axes) and (F, 3) triangles."""
    mesh = bpy.data.meshes.new(name)
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    obj = link_object(collection, name, mesh)
    obj.rotation_mode = 'QUATERNION'
    return obj


def key_object_motion(obj, frames, quaternions, locations):
    """Object rotation (N, 4) and location (N, 3) keys."""
    channels = [keyframes.Channel("rotation_quaternion", i, quaternions[:, i], "Object Transforms")
                for i in range(4)]
    channels += [keyframes.Channel("location", i, locations[:, i], "Object Transforms") for i in range(3)]
    keyframes.write_channels(obj, frames, channels)


def add_timeline_markers(scene, named_frames):
    for name, frame in named_frames:
        scene.timeline_markers.new(name, frame=frame)
