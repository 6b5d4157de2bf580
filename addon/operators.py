"""Operators: add a body, update its rest shape, set its pose correctives.

All are fast enough to run blocking in `execute` (also headless). Failures become ERROR
reports (headless callers get a RuntimeError) and leave the scene unchanged.
"""
import traceback

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from . import models, rig
from .preferences import get_preferences


class HOIKIT_OT_add_body(bpy.types.Operator):
    """Add a skinned body (armature + mesh with shape keys) built by the hoikit core"""
    bl_idname = "hoikit.add_body"
    bl_label = "Add body"
    bl_options = {'REGISTER', 'UNDO'}

    source: EnumProperty(
        name="Body",
        items=(
            ('OPEN', "Open body", "CC0 MakeHuman-based body with the SMPL-X skeleton; no licence needed"),
            ('SMPLX', "SMPL-X", "SMPL-X model file from the folder set in the preferences"),
        ),
        default='OPEN',
    )
    gender: EnumProperty(
        name="Gender",
        items=models.SMPLX_GENDER_ITEMS,
        default='NEUTRAL',
    )
    filepath: StringProperty(
        name="SMPL-X file",
        description="SMPL-X .npz to use instead of the preferences folder (optional)",
        subtype='FILE_PATH',
    )
    num_betas: IntProperty(name="Shape keys", description="Number of Shape### keys (betas)",
                           default=10, min=0, max=400)
    num_expressions: IntProperty(name="Expression keys", description="Number of Exp### keys",
                                 default=10, min=0, max=100)
    correctives: BoolProperty(
        name="Pose correctives",
        description="Add the Pose### corrective shape keys (486 for SMPL-X; slow to play back)",
        default=False,
    )

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "source")
        if self.source == 'SMPLX':
            layout.prop(self, "gender")
            layout.prop(self, "filepath")
        layout.prop(self, "num_betas")
        layout.prop(self, "num_expressions")
        layout.prop(self, "correctives")

    def execute(self, context):
        try:
            model, path = self.load_model(context)
        except models.BodyModelError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        correctives = self.correctives and model.num_pose_correctives > 0
        if self.correctives and not correctives:
            self.report({'WARNING'}, f"{self.body_name()} has no pose correctives")
        try:
            armature, mesh_obj = rig.build_body(
                context, model, self.body_name(), self.num_betas, self.num_expressions, correctives)
        except Exception as err:  # build_body has removed what it created
            return report_failure(self, f"Could not build {self.body_name()}", err)
        for obj in (armature, mesh_obj):
            for key, value in models.source_props(model, path).items():
                obj[key] = value
            if self.source == 'SMPLX':
                obj[models.PROP_GENDER] = self.gender
        rig.select_only(context, armature)
        self.report({'INFO'}, f"Added {armature.name}: {model.num_vertices} vertices, "
                              f"{model.num_joints} joints")
        return {'FINISHED'}

    def load_model(self, context):
        """(model, path it was loaded from)."""
        if self.source == 'OPEN':
            return models.load_model("open"), ""
        path = self.filepath and bpy.path.abspath(self.filepath)
        if not path:
            path = models.smplx_file(get_preferences(context).smplx_dir, self.gender)
        return models.load_model("smplx", str(path)), str(path)

    def body_name(self):
        return "OpenBody" if self.source == 'OPEN' else f"SMPLX-{self.gender.lower()}"


class BodyOperator:
    """Operators acting on the active hoikit body."""
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        armature, mesh_obj = rig.find_body(context.active_object)
        return armature is not None and mesh_obj is not None

    def execute(self, context):
        armature, mesh_obj = rig.find_body(context.active_object)
        try:
            model = models.model_of(armature)
        except models.BodyModelError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        try:
            return self.apply(context, model, armature, mesh_obj)
        except Exception as err:
            return report_failure(self, f"{self.bl_label} failed on {armature.name}", err)


def start_modal_job(operator, context, total, timer_seconds):
    """A modal job's start: no job yet, a timer to poll it, a progress bar of ``total`` steps."""
    operator.job = None
    wm = context.window_manager
    operator.timer = wm.event_timer_add(timer_seconds, window=context.window)
    wm.progress_begin(0, total)
    wm.modal_handler_add(operator)
    return {'RUNNING_MODAL'}


def end_modal_job(operator, context):
    """A modal job's end (*Compute contacts*, *Swap prop*): its timer, progress bar and status text
    go, and the frame the scene was on comes back when no job was started yet."""
    wm = context.window_manager
    wm.event_timer_remove(operator.timer)
    wm.progress_end()
    if context.workspace is not None:
        context.workspace.status_text_set(None)
    if operator.job is None:
        operator.capture.restore_frame()


def report_failure(operator, what, err):
    """An ERROR report for the user; the traceback goes to the console for bug reports."""
    traceback.print_exc()
    operator.report({'ERROR'}, f"{what}: {err}")
    return {'CANCELLED'}


class HOIKIT_OT_set_shape(BodyOperator, bpy.types.Operator):
    """Move the skeleton's rest joints to the body shape given by the Shape### keys"""
    bl_idname = "hoikit.set_shape"
    bl_label = "Set shape"

    def apply(self, context, model, armature, mesh_obj):
        betas = rig.shape_key_values(mesh_obj, rig.SHAPE_PREFIX)
        joints = model.joints_rest(betas if len(betas) else None)
        rig.set_rest_joints(context, armature, model.joint_names, joints)
        self.report({'INFO'}, f"Rest joints updated from {len(betas)} shape values")
        return {'FINISHED'}


class HOIKIT_OT_update_correctives(BodyOperator, bpy.types.Operator):
    """Set the Pose### corrective shape keys from the current pose-bone rotations"""
    bl_idname = "hoikit.update_correctives"
    bl_label = "Update correctives"

    def apply(self, context, model, armature, mesh_obj):
        keys = rig.shape_keys_with_prefix(mesh_obj, rig.POSE_PREFIX)
        if not keys:
            self.report({'WARNING'}, "This body has no Pose### keys (add it with pose correctives)")
            return {'CANCELLED'}
        rotations = models.hoikit_package().rotations
        quaternions = rig.pose_quaternions(armature, model.joint_names)
        matrices = rotations.aa_to_matrix(rotations.quat_to_aa(quaternions))
        features = rotations.pose_features(matrices[None])[0]
        rig.set_shape_key_values(mesh_obj, rig.POSE_PREFIX, features)
        return {'FINISHED'}


CLASSES = (HOIKIT_OT_add_body, HOIKIT_OT_set_shape, HOIKIT_OT_update_correctives)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
