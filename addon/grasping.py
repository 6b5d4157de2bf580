"""Auto-grasp (`hoikit.grasp`): close the active hoikit body's hand onto a mesh at the current
frame, without any checkpoint.

The add-on reads the pose-bone quaternions, the root location, the shape keys and both objects'
world matrices, hands them to the core in model coordinates, and keys the hand's joints at the
current frame in a new action "<action> grasp": the captured action is kept as it was. A
failure or a hand that starts inside the object changes nothing.
"""
import json

import bpy
import numpy as np
from bpy.props import EnumProperty, PointerProperty

from . import keyframes, models, rig
from .contacts import is_plain_mesh, mesh_arrays
from .operators import report_failure

PROP_REPORT = "hoikit_grasp_report"  # JSON of the last grasp (body mesh object)
SIDE_ITEMS = (('RIGHT', "Right", "The right hand"), ('LEFT', "Left", "The left hand"))
KIND_ITEMS = (('POWER', "Power", "The whole hand closes on the object"),
              ('PINCH', "Pinch", "Thumb, index and middle finger close; the others curl and stop short of it"),
              ('LATERAL', "Lateral", "The fingers make a fist; the thumb presses a thin object against the side "
                                     "of the index finger (a key grip)"))
ERRORS = (ValueError, OSError, models.BodyModelError)


class GraspSettings(bpy.types.PropertyGroup):
    object: PointerProperty(name="Object", type=bpy.types.Object, poll=is_plain_mesh,
                            description="The mesh the hand closes on")
    side: EnumProperty(name="Hand", items=SIDE_ITEMS, default='RIGHT')
    kind: EnumProperty(name="Grasp", items=KIND_ITEMS, default='POWER')


def from_blender(points) -> np.ndarray:
    """Blender (x, y, z) (Z up) → model (x, z, −y) (Y up): the inverse of `rig.to_blender`."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def object_in_model(armature, obj) -> tuple[np.ndarray, np.ndarray]:
    """The object's mesh (vertices, triangles) in the body's model coordinates."""
    vertices, faces = mesh_arrays(obj.data)
    to_armature = np.linalg.inv(np.array(armature.matrix_world)) @ np.array(obj.matrix_world)
    local = vertices.astype(np.float64) @ to_armature[:3, :3].T + to_armature[:3, 3]
    return from_blender(local).astype(np.float32), faces


def grasp_module():
    models.hoikit_package()
    import hoikit.grasp

    return hoikit.grasp


def key_at_frame(armature, action_name, bone_names, quaternions, frame):
    """Keys `quaternions` (B, 4) of `bone_names` at `frame` in a copy of the armature's action
    named `action_name` (a new action when it has none); the copy becomes the active action."""
    action, _, _ = keyframes.activate_copy(armature, action_name)
    keyframes.insert_channels(armature, frame, [
        keyframes.Channel(keyframes.pose_bone_path(name, "rotation_quaternion"), i, q[i], name)
        for name, q in zip(bone_names, quaternions) for i in range(4)])
    for name, q in zip(bone_names, quaternions):
        armature.pose.bones[name].rotation_quaternion = [float(x) for x in q]
    return action


class HOIKIT_OT_auto_grasp(bpy.types.Operator):
    """Close the body's hand onto the chosen mesh at the current frame (fingers until they touch, the wrist a little)"""
    bl_idname = "hoikit.auto_grasp"
    bl_label = "Auto-grasp"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        armature, body = rig.find_body(context.active_object)
        return armature is not None and body is not None and context.scene.hoikit_grasp.object is not None

    def execute(self, context):
        settings = context.scene.hoikit_grasp
        armature, body = rig.find_body(context.active_object)
        side = settings.side.lower()
        try:
            hoikit = models.hoikit_package()
            model = models.model_of(armature)
            names = model.joint_names
            pose = hoikit.rotations.quat_to_aa(rig.pose_quaternions(armature, names)).astype(np.float64)
            transl = np.array(armature.pose.bones[names[0]].location[:], dtype=np.float64)
            betas = rig.shape_key_values(body, rig.SHAPE_PREFIX)
            vertices, faces = object_in_model(armature, settings.object)
            g = grasp_module().auto_grasp(model, vertices, faces, pose=pose, transl=transl, betas=betas, side=side,
                                          kind=settings.kind.lower())
            report = grasp_module().report(model, g, vertices, faces)
        except ERRORS as err:
            self.report({'ERROR'}, f"Auto-grasp on {settings.object.name}: {err}")
            return {'CANCELLED'}
        except Exception as err:
            return report_failure(self, "Auto-grasp failed", err)
        bones = grasp_module().hand_joint_names(names, side)
        quaternions = hoikit.rotations.aa_to_quat(g.pose[[names.index(b) for b in bones]].astype(np.float32))
        base = armature.animation_data.action.name if armature.animation_data and armature.animation_data.action else armature.name
        key_at_frame(armature, f"{base} grasp", bones, quaternions, context.scene.frame_current)
        body[PROP_REPORT] = json.dumps({**report, "object": settings.object.name, "frame": context.scene.frame_current})
        touching = ", ".join(report["fingers_in_contact"]) or "no digit"
        self.report({'INFO'} if report["holds"] else {'WARNING'},
                    f"{touching} touch {settings.object.name}; penetration {report['penetration_depth_mm']:.1f} mm")
        return {'FINISHED'}


class HOIKIT_PT_grasp(bpy.types.Panel):
    bl_label = "Grasp"
    bl_idname = "HOIKIT_PT_grasp"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "hoikit"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.hoikit_grasp
        layout.prop(settings, "object")
        layout.prop(settings, "side")
        layout.prop(settings, "kind")
        layout.operator("hoikit.auto_grasp", icon='HAND')
        _, body = rig.find_body(context.active_object)
        text = body.get(PROP_REPORT) if body is not None else None
        if not text:
            return
        report = json.loads(text)
        box = layout.box()
        box.label(text=f"Frame {report['frame']}: {', '.join(report['fingers_in_contact']) or 'no digit'} touch")
        box.label(text=f"Penetration {report['penetration_depth_mm']:.1f} mm, {report['penetration_volume_cm3']:.2f} cm³")
        stable = report.get("stable")
        box.label(text="Physics: not checked (pybullet missing)" if stable is None else
                  f"Physics: {'stable' if stable else 'not stable'} ({report['object_displacement_mm'] or 0:.1f} mm)")


CLASSES = (GraspSettings, HOIKIT_OT_auto_grasp, HOIKIT_PT_grasp)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.hoikit_grasp = PointerProperty(type=GraspSettings)


def unregister():
    del bpy.types.Scene.hoikit_grasp
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
