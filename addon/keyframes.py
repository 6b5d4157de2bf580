"""Bulk keyframe writing: one `keyframe_points.add` + `foreach_set` per F-curve.

Every animation import goes through `write_channels`; never `keyframe_insert` in loops
(super-linear, 100× slower: blender-notes §4.1). Works with the 4.2/4.3 `action.fcurves`
list and with the 4.4+ slotted actions (channelbags), where `action.fcurves` is gone in 5.0.
"""
from dataclasses import dataclass

import bpy
import numpy as np

INTERPOLATION = {'CONSTANT': 0, 'LINEAR': 1, 'BEZIER': 2}
SLOTTED_ACTIONS = bpy.app.version >= (4, 4, 0)


@dataclass
class Channel:
    """One animated property: `values` (N,) at the frames given to `write_channels`."""
    data_path: str
    index: int
    values: np.ndarray
    group: str = ""


def write_channels(id_data, frames, channels, action_name=None, interpolation='LINEAR'):
    """Write `channels` on `id_data` at `frames` (N,), replacing any keys they had.

    `id_data` is the animated ID (an Object for pose bones, a Key for shape keys).
    Frames must be ascending; fractional frames are fine. Returns the action.
    """
    frames = np.asarray(frames, dtype=np.float32)
    action = ensure_action(id_data, action_name or f"{id_data.name}Action")
    fcurves, groups = _curve_collections(action, id_data)
    for channel in channels:
        fcurve = _new_fcurve(fcurves, groups, channel)
        _fill(fcurve, frames, channel.values, INTERPOLATION[interpolation])
    return action


def insert_channels(id_data, frame, channels):
    """Insert one key per channel (`values` a scalar) at `frame` into the ID's active action,
    keeping the other keys of those F-curves (for a handful of curves: not for imports)."""
    fcurves, groups = _curve_collections(id_data.animation_data.action, id_data)
    for channel in channels:
        fcurve = fcurves.find(channel.data_path, index=channel.index) or _new_fcurve(fcurves, groups, channel)
        fcurve.keyframe_points.insert(frame, float(channel.values), options={'FAST'})
        fcurve.update()


def ensure_action(id_data, name):
    animation_data = id_data.animation_data or id_data.animation_data_create()
    if animation_data.action is None:
        animation_data.action = bpy.data.actions.new(name)
    return animation_data.action


def activate_copy(id_data, name):
    """A copy of the ID's action named `name` (a new empty one when it has none) made its active
    action, on the same slot; the captured action is left as it was. Returns (copy, captured,
    captured slot): enough to take it back (`restore_action`)."""
    data = id_data.animation_data or id_data.animation_data_create()
    captured, slot = data.action, data.action_slot if SLOTTED_ACTIONS else None
    action = captured.copy() if captured is not None else bpy.data.actions.new(name)
    action.name = name
    data.action = action
    if slot is not None:
        data.action_slot = action.slots[slot.identifier]
    return action, captured, slot


def restore_action(id_data, action, captured, slot, had_animation_data=True):
    """Undoes `activate_copy`: the captured action (and slot) back, the copy removed."""
    data = id_data.animation_data
    data.action = captured
    if slot is not None:
        data.action_slot = slot
    bpy.data.actions.remove(action)
    if not had_animation_data:
        id_data.animation_data_clear()


def _curve_collections(action, id_data):
    """(fcurves, groups) where this ID's curves live: its slot's channelbag, or the action."""
    if not SLOTTED_ACTIONS:
        return action.fcurves, None
    animation_data = id_data.animation_data
    if animation_data.action_slot is None:
        animation_data.action_slot = action.slots.new(id_data.id_type, id_data.name)
    channelbag = _ensure_channelbag(action, animation_data.action_slot)
    return channelbag.fcurves, channelbag.groups


def _ensure_channelbag(action, slot):
    # bpy_extras.anim_utils.action_ensure_channelbag_for_slot does this, but only from 5.0.
    layer = action.layers[0] if action.layers else action.layers.new("Layer")
    strip = layer.strips[0] if layer.strips else layer.strips.new(type='KEYFRAME')
    return strip.channelbag(slot, ensure=True)


def _new_fcurve(fcurves, groups, channel):
    old = fcurves.find(channel.data_path, index=channel.index)
    if old is not None:
        fcurves.remove(old)
    if groups is None:  # 4.2/4.3
        return fcurves.new(channel.data_path, index=channel.index, action_group=channel.group)
    fcurve = fcurves.new(channel.data_path, index=channel.index)  # group_name only exists from 5.0
    if channel.group:
        fcurve.group = groups.get(channel.group) or groups.new(channel.group)
    return fcurve


def _fill(fcurve, frames, values, interpolation):
    count = len(frames)
    co = np.empty(2 * count, dtype=np.float32)
    co[0::2], co[1::2] = frames, np.asarray(values, dtype=np.float32)
    points = fcurve.keyframe_points
    points.add(count)
    points.foreach_set("co", co)
    points.foreach_set("interpolation", np.full(count, interpolation, dtype=np.int32))
    # Keys arrive sorted; only Bezier keys need the handle recalculation update() does
    # (Blender's own bake skips it too, and it is a third of an import's time).
    if interpolation == INTERPOLATION['BEZIER']:
        fcurve.update()


def pose_bone_path(bone_name, prop):
    return f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"].{prop}'


def key_bone_rotations(armature, frames, bone_names, quaternions, action_name=None):
    """Key pose-bone quaternions (N, B, 4) (w, x, y, z) for `bone_names` on an armature object."""
    quaternions = np.asarray(quaternions, dtype=np.float32)
    channels = [Channel(pose_bone_path(name, "rotation_quaternion"), i, quaternions[:, b, i], name)
                for b, name in enumerate(bone_names) for i in range(4)]
    return write_channels(armature, frames, channels, action_name)


def key_bone_locations(armature, frames, bone_names, locations, action_name=None):
    """Key pose-bone locations (N, B, 3), in each bone's local (rest) frame."""
    locations = np.asarray(locations, dtype=np.float32)
    channels = [Channel(pose_bone_path(name, "location"), i, locations[:, b, i], name)
                for b, name in enumerate(bone_names) for i in range(3)]
    return write_channels(armature, frames, channels, action_name)


def key_shape_keys(mesh_obj, frames, key_names, values, action_name=None):
    """Key shape-key values (N, K) of a mesh object (animation lives on its Key datablock)."""
    values = np.asarray(values, dtype=np.float32)
    channels = [Channel(f'key_blocks["{bpy.utils.escape_identifier(name)}"].value', 0, values[:, k])
                for k, name in enumerate(key_names)]
    return write_channels(mesh_obj.data.shape_keys, frames, channels, action_name)
