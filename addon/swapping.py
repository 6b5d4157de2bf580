"""Swap prop (`hoikit.swap`): move the active body's captured grasps from a dummy prop onto a
replacement mesh over the scene's frame range.

The body's motion and the dummy's animation are read frame by frame as *Compute contacts* reads
them (`contacts.Capture`); the replacement is read in the dummy's frame at the current frame,
where the user placed it. The swap runs as a `jobs.CaptureJob` (a thread the modal operator
polls; Esc cancels; headless runs block). On success: the re-solved hands are keyed in a new action
"<action> swap" (the captured one kept), the replacement gets the aligned mesh and a Copy
Transforms constraint on the dummy, the dummy is hidden and the report stored on the body.
A failure or a cancel changes nothing.
"""
import functools
import json
import math

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty
from mathutils import Matrix

from . import contacts, jobs, keyframes, models, rig
from .operators import report_failure

PROP_REPORT = "hoikit_swap_report"  # JSON of the last swap (body mesh object)
CONSTRAINT = "hoikit swap"
ERRORS = (ValueError, OSError, models.BodyModelError)  # hoikit.swap.SwapError is a ValueError
METHOD_ITEMS = (
    ('SOLVE', "Re-solve", "Re-solve the hands onto the contacts moved from the dummy (no checkpoint)"),
    ('GRIP', "GRIP", "GRIP makes both hands anew for the replacement (the GRIP checkpoints, an SMPL-X body)"),
)
TRANSFER_ITEMS = (
    ('PATCHES', "Patches", "Each finger segment's contacts go over as one rigid patch, seated on the replacement"),
    ('POINTS', "Points", "Each contact goes to the replacement's closest point"),
)
ALIGN_ITEMS = (
    ('AS_IS', "As is", "The replacement as placed on the dummy at the current frame"),
    ('PRINCIPAL', "Principal axes", "Its centroid on the dummy's and its principal axes along the dummy's"),
    ('BOUNDS', "Bounds", "Its bounding box centred on the dummy's, scaled so that the longest sides match"),
)


def hoikit_modules():
    models.hoikit_package()
    import hoikit.animation
    import hoikit.grasp
    import hoikit.swap

    return hoikit.swap, hoikit.grasp, hoikit.animation


class SwapSettings(bpy.types.PropertyGroup):
    dummy: PointerProperty(name="Dummy", type=bpy.types.Object, poll=contacts.is_plain_mesh,
                           description="The captured prop the hands hold (keyed over the frame range)")
    replacement: PointerProperty(name="Replacement", type=bpy.types.Object, poll=contacts.is_plain_mesh,
                                 description="The closed mesh to put in the hands instead")
    align: EnumProperty(name="Alignment", items=ALIGN_ITEMS, default='AS_IS')
    offset: FloatVectorProperty(name="Offset", size=3, subtype='TRANSLATION',
                                description="Moves the aligned replacement, in the dummy's local axes")
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default='SOLVE')
    transfer: EnumProperty(name="Transfer", items=TRANSFER_ITEMS, default='PATCHES')
    wrist_range: FloatProperty(name="Wrist range", subtype='ANGLE', default=0.0, min=0.0, max=math.pi,
                               description="How far the wrists may turn to reach the replacement "
                                           "(0: the arms stay as captured)")
    physics: BoolProperty(name="Physics check", default=True,
                          description="Judge with pybullet whether the hands hold the replacement")
    physics_every: IntProperty(name="Every", default=1, min=1,
                               description="Judge every k-th grasp frame (1: all; the physics is the slow part)")
    grip_search: BoolProperty(name="Grip search", default=True,
                              description="With the physics check: per grasp, try stronger grips until the "
                                          "replacement holds in the check (a few seconds per grasp)")


# ------------------------------------------------------------------------------ reading

class SwapCapture(contacts.Capture):
    """The body's motion and the dummy's over the frame range (read as contacts reads them), and
    the replacement in the dummy's frame."""

    def __init__(self, context):
        if None in rig.find_body(context.active_object):
            raise ValueError("select a hoikit body")
        settings = context.scene.hoikit_swap
        dummy, self.replacement = chosen_meshes(settings)
        super().__init__(context, dummy)
        self.replacement_vertices, self.replacement_faces, self.dummy_scale = in_dummy_frame(self.object, self.replacement)
        self.settings = {"align_how": settings.align.lower(), "offset": tuple(settings.offset),
                         "physics": settings.physics, "physics_every": settings.physics_every,
                         "grip_search": settings.grip_search, "transfer": settings.transfer.lower(),
                         "wrist_range_rad": settings.wrist_range,
                         "method": settings.method.lower()}
        if settings.method == 'GRIP':
            from . import gripping

            self.settings["grip_assets"] = gripping.assets(context)

    @property
    def dummy(self):
        return self.object

    def swap_call(self):
        """The swap as a call of `progress` alone (the take is built here, on the main thread)."""
        swap, _, _ = hoikit_modules()
        return functools.partial(swap.swap, self.take(), self.replacement_vertices, self.replacement_faces,
                                 model=self.model, name=self.replacement.name, **self.settings)


def chosen_meshes(settings):
    dummy, replacement = settings.dummy, settings.replacement
    if dummy is None or dummy.type != 'MESH':
        raise ValueError("choose the dummy (the captured prop, a mesh) in the Swap prop panel")
    if replacement is None or replacement.type != 'MESH':
        what = f"{replacement.name} is a {replacement.type.lower()}" if replacement else "none chosen"
        raise ValueError(f"the replacement must be a mesh object ({what})")
    if replacement == dummy or models.PROP_KIND in replacement:
        raise ValueError(f"{replacement.name} cannot replace {dummy.name}: choose another mesh than the dummy or a body")
    if replacement.data.shape_keys is not None:
        raise ValueError(f"{replacement.name} has shape keys: apply or remove them first")
    return dummy, replacement


def in_dummy_frame(dummy, obj):
    """`obj`'s (V, 3) vertices and (T, 3) triangles in the dummy's frame as the take has it (its
    local axes, its scale applied to the mesh: `take_from_world`), and the dummy's scale."""
    vertices, faces = contacts.mesh_arrays(obj.data)
    location, rotation, scale = dummy.matrix_world.decompose()
    frame = Matrix.Translation(location) @ rotation.to_matrix().to_4x4()
    to_frame = np.array(frame.inverted() @ obj.matrix_world)
    local = vertices.astype(np.float64) @ to_frame[:3, :3].T + to_frame[:3, 3]
    return local, faces, np.array(scale, dtype=np.float64)


# ------------------------------------------------------------------------------ writing

def write_results(capture, result):
    """The new action, the replacement's mesh and constraint, the hidden dummy and the report;
    on any failure everything this did is taken back. Returns the new action."""
    undo = []
    try:
        action = key_swapped_hands(capture, result, undo)
        stale = [c for c in capture.replacement.constraints if c.name.startswith(CONSTRAINT)]
        follow_dummy(capture, result, undo)
        hide(capture.dummy, undo)
        store_report(capture, result, action, undo)
    except BaseException:
        for step in reversed(undo):
            step()
        raise
    for constraint in stale:  # an earlier swap's
        capture.replacement.constraints.remove(constraint)
    return action


def key_swapped_hands(capture, result, undo):
    """Keys the hands that held the dummy, every frame, in a copy of the captured action."""
    _, grasp, animation = hoikit_modules()
    armature = capture.armature
    had_data = armature.animation_data is not None
    base = armature.animation_data.action.name if had_data and armature.animation_data.action else armature.name
    action, captured, slot = keyframes.activate_copy(armature, f"{base} swap")
    undo.append(lambda: keyframes.restore_action(armature, action, captured, slot, had_data))
    names = capture.names
    for side, frames in result.grasp_frames.items():
        if len(frames):
            bones = grasp.hand_joint_names(names, side)
            rotations = animation.key_quaternions_from_aa(result.poses[:, [names.index(b) for b in bones]])
            keyframes.key_bone_rotations(armature, capture.frames, bones, rotations)
    return action


def follow_dummy(capture, result, undo):
    """The aligned replacement as a new mesh of the replacement object, which copies the dummy's
    transforms (its scale too, hence the division)."""
    obj, old = capture.replacement, capture.replacement.data
    mesh = old.copy()
    mesh.name = f"{old.name} swap"
    undo.append(lambda: bpy.data.meshes.remove(mesh))
    local = np.asarray(result.replacement_vertices, dtype=np.float64) / capture.dummy_scale
    mesh.vertices.foreach_set("co", local.astype(np.float32).ravel())
    mesh.update()
    obj.data = mesh
    undo.append(lambda: setattr(obj, "data", old))
    constraint = obj.constraints.new('COPY_TRANSFORMS')
    undo.append(lambda: obj.constraints.remove(constraint))
    constraint.name, constraint.target = CONSTRAINT, capture.dummy


def hide(obj, undo):
    before = obj.hide_viewport, obj.hide_render
    undo.append(lambda: (setattr(obj, "hide_viewport", before[0]), setattr(obj, "hide_render", before[1])))
    obj.hide_viewport = obj.hide_render = True


def store_report(capture, result, action, undo):
    body, before = capture.body, capture.body.get(PROP_REPORT)
    undo.append(lambda: body.pop(PROP_REPORT, None) if before is None else body.__setitem__(PROP_REPORT, before))
    body[PROP_REPORT] = json.dumps({**result.report, "dummy": capture.dummy.name,
                                    "replacement_object": capture.replacement.name, "action": action.name,
                                    "frame_start": capture.frames[0]}, default=plain)


def plain(value):
    """JSON for the numpy values a report may hold."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def stored_report(context):
    _, body = rig.find_body(context.active_object)
    text = body.get(PROP_REPORT) if body is not None else None
    return json.loads(text) if text else None


def report_lines(report):
    """The panel's lines for a stored report, before → after (also for tests: panels cannot draw
    headless). "Before" is the captured hands against the replacement."""
    b = report.get("before") or {}
    arrow = lambda key, fmt, scale=1.0: (f"{fmt.format(scale * b[key])} → " if b.get(key) is not None else "")  # noqa: E731
    lines = [f"{report['dummy']} → {report['replacement_object']}: {report['grasp_frames']} grasp frames",
             f"Action: {report['action']}",
             f"Penetration {arrow('penetration_depth_mm', '{:.1f}')}{report['penetration_depth_mm']:.1f} mm, "
             f"{arrow('penetration_volume_cm3', '{:.2f}')}{report['penetration_volume_cm3']:.2f} cm³"]
    # short lines: the sidebar cuts off what does not fit
    if report["contact_ratio"] is not None:
        lines.append(f"Holds (thumb + finger): {arrow('contact_ratio', '{:.0f}%', 100)}"
                     f"{100 * report['contact_ratio']:.0f}%")
    if report["targets_within_3mm"] is not None:
        lines.append(f"Contacts within 3 mm: {arrow('targets_within_3mm', '{:.0f}%', 100)}"
                     f"{100 * report['targets_within_3mm']:.0f}%")
        if report.get("transfer") == "points" and report.get("targets_segment_bound") is not None:  # patches: ~100 %
            lines.append(f"  (the prop's shape allows ~{100 * report['targets_segment_bound']:.0f}%)")
    if report.get("stable_ratio") is not None:
        lines.append(f"Physics: stable in {100 * report['stable_ratio']:.0f}% of judged frames")
    else:
        lines.append(f"Physics: {report.get('physics_problem') or 'not checked'}")
    lines.append(f"Largest finger change {report['largest_finger_change_deg']:.1f}°")
    if "finger_acceleration" in report:
        lines.append(f"Finger acceleration {report['finger_acceleration_source']:.4f} → {report['finger_acceleration']:.4f}")
    return lines


# ---------------------------------------------------------------------------- operator

class HOIKIT_OT_swap_prop(jobs.CaptureJob, bpy.types.Operator):
    """Move the grasps on the dummy prop onto the replacement mesh over the scene's frame range:
    the hands re-solved in a new action "<action> swap" (the captured one kept), the replacement
    following the dummy, the dummy hidden. Esc cancels"""
    bl_idname = "hoikit.swap_prop"
    bl_label = "Swap prop"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        armature, body = rig.find_body(context.active_object)
        settings = context.scene.hoikit_swap
        return (armature is not None and body is not None and settings.dummy is not None
                and settings.replacement is not None)

    ERRORS = ERRORS
    job_name = "swap"
    failure = "Swap prop failed"

    def make_capture(self, context):
        return SwapCapture(context)

    def make_call(self, capture):
        return capture.swap_call()

    def fail(self, context, err):
        settings = context.scene.hoikit_swap
        names = [o.name if o is not None else "?" for o in (settings.dummy, settings.replacement)]
        self.report({'ERROR'}, f"Could not swap {names[0]} for {names[1]}: {err}")
        return {'CANCELLED'}

    def finish(self, capture, result):
        try:
            action = write_results(capture, result)
        except Exception as err:  # taken back by write_results
            return report_failure(self, "Could not store the swap", err)
        capture.restore_frame()  # the pose of the new action at the current frame
        r = result.report
        self.report({'INFO'}, f"Swapped {capture.dummy.name} for {capture.replacement.name} in {r['grasp_frames']} "
                              f"grasp frames (action {action.name}): penetration {r['penetration_depth_mm']:.1f} mm, "
                              f"largest finger change {r['largest_finger_change_deg']:.1f}°")
        if r.get("physics_problem"):
            self.report({'WARNING'}, f"Physics not checked: {r['physics_problem']}")
        return {'FINISHED'}


class HOIKIT_PT_swap(bpy.types.Panel):
    bl_label = "Swap prop"
    bl_idname = "HOIKIT_PT_swap"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "hoikit"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.hoikit_swap
        layout.prop(settings, "dummy")
        layout.prop(settings, "replacement")
        layout.prop(settings, "align")
        layout.prop(settings, "offset")
        layout.prop(settings, "method")
        row = layout.row(align=True)
        row.prop(settings, "transfer")
        row.prop(settings, "wrist_range")
        row = layout.row(align=True)
        row.prop(settings, "physics")
        row.prop(settings, "physics_every")
        row.prop(settings, "grip_search")
        layout.operator("hoikit.swap_prop", icon='FILE_REFRESH')
        report = stored_report(context)
        if report is None:
            return
        box = layout.box()
        for line in report_lines(report):
            box.label(text=line)


CLASSES = (SwapSettings, HOIKIT_OT_swap_prop, HOIKIT_PT_swap)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.hoikit_swap = PointerProperty(type=SwapSettings)


def unregister():
    del bpy.types.Scene.hoikit_swap
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
