"""Blender objects from hoikit model arrays: armature, skinned mesh, shape keys.

Everything here is data layout (axis swap, bulk writes); the arrays come from the Rust core.
"""
from contextlib import contextmanager

import bpy
import numpy as np

from .models import PROP_KIND

# Bones point along +Z with roll 0, so each bone's local axes equal the model axes and
# SMPL-X axis-angle rotations map 1:1 to pose-bone quaternions (blender-notes §1.1).
BONE_LENGTH = 0.1
SHAPE_SLIDER_RANGE = 5.0
# (R - I) entries, the corrective weights, reach ±2.
POSE_SLIDER_RANGE = 10.0
SHAPE_PREFIX, EXPRESSION_PREFIX, POSE_PREFIX = "Shape", "Exp", "Pose"


def to_blender(points) -> np.ndarray:
    """Model (x, y, z) (Y up) → Blender (x, -z, y) (Z up) for arrays of shape (..., 3)."""
    p = np.asarray(points, dtype=np.float32)
    return np.ascontiguousarray(np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1))


def _directions(dirs) -> np.ndarray:
    """smplx (V, 3, K) blend-shape directions → (K, V, 3) in Blender coordinates."""
    return to_blender(np.moveaxis(np.asarray(dirs), 1, -1)).transpose(1, 0, 2)


def build_body(context, model, name, num_betas, num_expressions, correctives):
    """Armature + skinned mesh for `model`; on any failure nothing created is left behind."""
    created = []
    try:
        armature = create_armature(context, name, model, created)
        mesh_obj = create_mesh(context, name, model, armature, created)
        add_vertex_groups(mesh_obj, model.joint_names, model.weights)
        add_blend_shapes(mesh_obj, model, num_betas, num_expressions, correctives)
    except BaseException:
        remove_datablocks(created)
        raise
    return armature, mesh_obj


def remove_datablocks(created):
    """Remove datablocks in reverse creation order (objects before their data)."""
    if bpy.context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    for datablock in reversed(created):
        collection = {
            bpy.types.Object: bpy.data.objects,
            bpy.types.Mesh: bpy.data.meshes,
            bpy.types.Armature: bpy.data.armatures,
        }[type(datablock)]
        collection.remove(datablock)


def _link(context, name, data, created):
    obj = bpy.data.objects.new(name, data)
    created.append(obj)
    (context.collection or context.scene.collection).objects.link(obj)
    return obj


def create_armature(context, name, model, created):
    data = bpy.data.armatures.new(name)
    created.append(data)
    armature = _link(context, name, data, created)
    names, parents = model.joint_names, model.parents.tolist()
    with edit_mode(context, armature) as edit_bones:
        for joint_name in names:
            edit_bones.new(joint_name)
        for joint_name, parent in zip(names, parents):
            if parent >= 0:
                edit_bones[joint_name].parent = edit_bones[names[parent]]
        place_bones(edit_bones, names, to_blender(model.joints_rest()))
    for pose_bone in armature.pose.bones:
        pose_bone.rotation_mode = 'QUATERNION'
    return armature


def place_bones(edit_bones, names, heads):
    """Heads at the joints, tails straight up (+Z), roll 0: see BONE_LENGTH."""
    for joint_name, (x, y, z) in zip(names, heads.tolist()):
        bone = edit_bones[joint_name]
        bone.head = (x, y, z)
        bone.tail = (x, y, z + BONE_LENGTH)
        bone.roll = 0.0


def set_rest_joints(context, armature, names, joints):
    """Move the rest pose to new model-space joints; pose-bone rotations are untouched."""
    with edit_mode(context, armature) as edit_bones:
        place_bones(edit_bones, names, to_blender(joints))


@contextmanager
def edit_mode(context, obj):
    """Edit mode on `obj`, then back to the object's previous mode and active object."""
    view_layer = context.view_layer
    previous_active = view_layer.objects.active
    previous_mode = obj.mode
    if context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        yield obj.data.edit_bones
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
        if previous_mode not in ('OBJECT', 'EDIT'):
            bpy.ops.object.mode_set(mode=previous_mode)
        view_layer.objects.active = previous_active


def create_mesh(context, name, model, armature, created):
    verts, faces = to_blender(model.v_template), np.ascontiguousarray(model.faces, dtype=np.int32)
    mesh = bpy.data.meshes.new(name + "_mesh")
    created.append(mesh)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    mesh.shade_smooth()
    obj = _link(context, name + "_mesh", mesh, created)
    obj.parent = armature
    modifier = obj.modifiers.new("Armature", 'ARMATURE')
    modifier.object = armature
    modifier.use_vertex_groups = True
    modifier.use_bone_envelopes = False
    modifier.use_deform_preserve_volume = False  # plain LBS, as the model defines it
    return obj


def add_vertex_groups(obj, names, weights):
    """One vertex group per joint from dense (V, J) weights."""
    weights = np.asarray(weights)
    for j, joint_name in enumerate(names):
        group = obj.vertex_groups.new(name=joint_name)
        for weight, indices in _equal_weight_runs(weights[:, j]):
            group.add(indices, weight, 'REPLACE')


def _equal_weight_runs(column):
    """(weight, vertex indices) per distinct non-zero weight: VertexGroup.add takes one weight."""
    nonzero = np.flatnonzero(column)
    values, inverse = np.unique(column[nonzero], return_inverse=True)
    runs = np.split(nonzero[np.argsort(inverse, kind="stable")], np.cumsum(np.bincount(inverse))[:-1])
    return zip(values.tolist(), (run.tolist() for run in runs))


def add_blend_shapes(obj, model, num_betas, num_expressions, correctives):
    """Basis, Shape###, Exp### and optionally Pose### shape keys from the model's directions."""
    basis = to_blender(model.v_template)
    obj.shape_key_add(name="Basis", from_mix=False)
    add_shape_keys(obj, SHAPE_PREFIX, basis, model.shapedirs, min(num_betas, model.num_betas),
                   SHAPE_SLIDER_RANGE)
    add_shape_keys(obj, EXPRESSION_PREFIX, basis, model.exprdirs,
                   min(num_expressions, model.num_expression), SHAPE_SLIDER_RANGE)
    if correctives:
        add_shape_keys(obj, POSE_PREFIX, basis, model.posedirs, model.num_pose_correctives,
                       POSE_SLIDER_RANGE)


def add_shape_keys(obj, prefix, basis, dirs, count, slider_range):
    if count <= 0:
        return
    directions = _directions(np.asarray(dirs)[:, :, :count])
    for k in range(count):
        key = obj.shape_key_add(name=f"{prefix}{k:03d}", from_mix=False)
        key.data.foreach_set("co", (basis + directions[k]).ravel())
        key.slider_min, key.slider_max = -slider_range, slider_range
        key.value = 0.0


def shape_keys_with_prefix(obj, prefix):
    """The `prefix###` shape keys of a mesh object, in index order."""
    if obj.data.shape_keys is None:
        return []
    keys = [kb for kb in obj.data.shape_keys.key_blocks
            if kb.name.startswith(prefix) and kb.name[len(prefix):].isdigit()]
    return sorted(keys, key=lambda kb: int(kb.name[len(prefix):]))


def shape_key_values(obj, prefix) -> np.ndarray:
    return np.array([kb.value for kb in shape_keys_with_prefix(obj, prefix)], dtype=np.float32)


def set_shape_key_values(obj, prefix, values):
    for key, value in zip(shape_keys_with_prefix(obj, prefix), np.asarray(values).tolist()):
        key.value = value


def pose_quaternions(armature, names) -> np.ndarray:
    """(J, 4) pose-bone quaternions (w, x, y, z) in joint order."""
    bones = armature.pose.bones
    return np.array([bones[joint_name].rotation_quaternion[:] for joint_name in names], dtype=np.float32)


def select_only(context, obj):
    for other in context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


def find_body(obj):
    """(armature, mesh) of the hoikit body that `obj` belongs to, or (None, None)."""
    if obj is None or PROP_KIND not in obj:
        return None, None
    armature = obj if obj.type == 'ARMATURE' else obj.parent
    if armature is None or armature.type != 'ARMATURE':
        return None, None
    meshes = [child for child in armature.children if child.type == 'MESH' and PROP_KIND in child]
    return armature, (meshes[0] if meshes else None)
