"""Generate (GrabNet, GOAL) from the checkpoints in the add-on preferences.

*Generate grasp* (`hoikit.grabnet`): right-hand grasps of the chosen mesh, one latent draw per
frame from the current one, on a new MANO hand placed on the mesh (scrub the frames to choose).
Without GrabNet's files it falls back to *Auto-grasp* (the active body's hand closed on the mesh).

*Generate approach and grasp (GOAL)* (`hoikit.goal`): the active SMPL-X body walks from its pose
at the current frame (and the 1/3 s before it) to the chosen mesh where it is at that frame,
and grasps it. Each sample (a latent draw) is keyed from the current frame in its own new
action "<action> goal N" at the scene's frame rate; the first becomes active, the panel lists
them to choose from. The networks run as a `jobs.CaptureJob` (progress, Esc cancels, nothing
changes until the result is written; headless runs block).
"""
import functools
import json

import bpy
import numpy as np
from bpy.props import BoolProperty, IntProperty, PointerProperty
from mathutils import Matrix

from . import contacts, gripping, import_scene, importers, keyframes, models, preferences, rig
from .grasping import HOIKIT_OT_auto_grasp, from_blender
from .operators import report_failure

PROP_GOAL = "hoikit_goal_report"  # JSON of the last GOAL run (body mesh object)
PROP_GRABNET = "hoikit_grabnet_report"  # JSON on the generated hand's armature
ERRORS = (ValueError, OSError, models.BodyModelError)


def hoikit_modules():
    models.hoikit_package()
    import hoikit.animation
    import hoikit.goal
    import hoikit.grabnet

    return hoikit.goal, hoikit.grabnet, hoikit.animation


class GenerateSettings(bpy.types.PropertyGroup):
    object: PointerProperty(name="Object", type=bpy.types.Object, poll=contacts.is_plain_mesh,
                            description="The mesh to grasp (GOAL: where it is at the current frame)")
    samples: IntProperty(name="Samples", default=3, min=1, max=16,
                         description="Latent draws: one grasp (GrabNet) or one motion (GOAL) each, to choose from")
    seed: IntProperty(name="Seed", default=0, min=0, description="The draws' seed: the same seed, the same samples")
    open_body: BoolProperty(
        name="Open body through SMPL-X", default=True,
        description="For an open body: run GOAL on SMPL-X (SMPLX_NEUTRAL.npz from the preferences' SMPL-X folder, "
                    "mean shape) and key its motion on the open body (same skeleton, other proportions)")


# ------------------------------------------------------------------------------- GrabNet


def mano_right(context):
    path = importers.mano_file(preferences.get_preferences(context).mano_dir, "right")
    if path is None:
        raise ValueError("GrabNet needs MANO_RIGHT (.npz or .pkl) in the preferences' MANO folder")
    return models.load_model("mano", str(path))


def object_metres(obj):
    """The mesh's vertices in its own axes with its scale applied (model axes, Y up), triangles."""
    vertices, faces = contacts.mesh_arrays(obj.data)
    return from_blender(vertices * np.array(obj.matrix_world.to_scale())).astype(np.float32), faces


def place_hand(armature, obj, centre, scale):
    """The hand's armature on the mesh: GrabNet's frame is the mesh's, centred (and scaled down
    when over 30 cm)."""
    location, rotation, _ = obj.matrix_world.decompose()
    offset = rig.to_blender(np.asarray(centre, np.float32)[None])[0]
    armature.matrix_world = (Matrix.Translation(location) @ rotation.to_matrix().to_4x4()
                             @ Matrix.Translation(offset.tolist()) @ Matrix.Scale(float(scale), 4))


class HOIKIT_OT_generate_grasp(bpy.types.Operator):
    """Right-hand grasps of the chosen mesh with GrabNet, one sample per frame from the current one on a
    new MANO hand; without GrabNet's files, Auto-grasp closes the active body's hand instead"""
    bl_idname = "hoikit.generate_grasp"
    bl_label = "Generate grasp"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if context.scene.hoikit_generate.object is None:
            cls.poll_message_set("choose the object in the Generate panel")
            return False
        ready, message = gripping.survey(context, "GrabNet")
        armature, body = rig.find_body(context.active_object)
        if not ready and (armature is None or body is None):
            cls.poll_message_set(f"{message}; or select a hoikit body for Auto-grasp")
            return False
        return True

    def execute(self, context):
        ready, message = gripping.survey(context, "GrabNet")
        if not ready:
            return self.auto_grasp(context, message)
        settings = context.scene.hoikit_generate
        obj = settings.object
        try:
            _, grabnet, _ = hoikit_modules()
            mano = mano_right(context)
            assets = gripping.cached_assets(context, "GrabNet", lambda folder: grabnet.load_assets(folder, mano))
            vertices, faces = object_metres(obj)
            g = grabnet.grasps(vertices, faces, assets, samples=settings.samples, seed=settings.seed)
            with import_scene.rollback_on_error(context):
                armature = self.create_hand(context, obj, mano, g)
        except ERRORS as err:
            self.report({'ERROR'}, f"GrabNet on {obj.name}: {err}")
            return {'CANCELLED'}
        except Exception as err:
            return report_failure(self, "Generate grasp failed", err)
        frame = context.scene.frame_current
        armature[PROP_GRABNET] = json.dumps({"object": obj.name, "first_frame": frame, "samples": settings.samples,
                                             "contact_mm": [round(float(x) * 1e3, 2) for x in g["contact_m"]]})
        self.report({'INFO'}, f"GrabNet: {settings.samples} grasps of {obj.name} on {armature.name}, frames "
                              f"{frame}–{frame + settings.samples - 1} (one sample a frame)")
        return {'FINISHED'}

    def create_hand(self, context, obj, mano, g):
        """The MANO hand with its pose correctives keyed (GrabNet's contact is measured with them)."""
        hoikit = models.hoikit_package()
        _, _, animation = hoikit_modules()
        armature, mesh_obj = rig.build_body(context, mano, f"{obj.name}_grabnet_hand", 0, 0, True)
        for o in (armature, mesh_obj):
            for key, value in models.source_props(mano, mano.path).items():
                o[key] = value
        place_hand(armature, obj, g["object_centre"], g["object_scale"])
        frames = context.scene.frame_current + np.arange(len(g["aa"]))
        aa = np.asarray(g["aa"], np.float32)
        motion = importers.BodyMotion(animation.key_quaternions_from_aa(aa), np.asarray(g["transl"], np.float32),
                                      hoikit.rotations.pose_features(hoikit.rotations.aa_to_matrix(aa)))
        importers.key_body(armature, mesh_obj, mano.joint_names, frames, motion)
        return armature

    def auto_grasp(self, context, why):
        armature, body = rig.find_body(context.active_object)
        if armature is None or body is None:
            self.report({'ERROR'}, f"{why}; select a hoikit body for Auto-grasp")
            return {'CANCELLED'}
        context.scene.hoikit_grasp.object = context.scene.hoikit_generate.object
        result = HOIKIT_OT_auto_grasp.execute(self, context)
        if result == {'FINISHED'}:
            self.report({'INFO'}, f"Auto-grasp used ({why})")
        return result


# ---------------------------------------------------------------------------------- GOAL


class GoalCapture(contacts.Capture):
    """The body's frames from 1/3 s before the current one, and the mesh."""

    def __init__(self, context):
        goal, _, _ = hoikit_modules()
        settings = context.scene.hoikit_generate
        if settings.object is None or settings.object.type != 'MESH':
            raise ValueError("choose the object (a mesh) in the Generate panel")
        super().__init__(context, settings.object)
        scene = context.scene
        fps = scene.render.fps / scene.render.fps_base
        current = scene.frame_current
        before = int(np.ceil((goal.HISTORY - 1) * fps / goal.FPS))
        self.frames = list(range(max(scene.frame_start, current - before), current + 1))
        self.first_frame = current
        self.goal_model = self.model
        if self.model.kind == "open" and settings.open_body:
            smplx_dir = preferences.get_preferences(context).smplx_dir
            self.goal_model = models.load_model("smplx", str(models.smplx_file(smplx_dir, "NEUTRAL")))
        elif self.model.kind != "smplx":
            raise ValueError(f"GOAL needs an SMPL-X body; {self.armature.name} is the {self.model.kind} body "
                             "(for the open body, tick 'Open body through SMPL-X')")
        self.assets = gripping.cached_assets(context, "GOAL", goal.load_assets)
        self.samples, self.seed = settings.samples, settings.seed

    def call(self):
        goal, _, _ = hoikit_modules()
        return functools.partial(goal.generate_take, self.take(), self.assets, model=self.goal_model,
                                 samples=self.samples, seed=self.seed)


def key_samples(capture, results):
    """Each motion keyed from the current frame in its own copy of the captured action, named
    "<action> goal N"; the first is left active. Returns the actions."""
    _, _, animation = hoikit_modules()
    armature = capture.armature
    had_data = armature.animation_data is not None
    data = armature.animation_data or armature.animation_data_create()
    captured, slot = data.action, data.action_slot if keyframes.SLOTTED_ACTIONS else None
    base = captured.name if captured else armature.name
    actions = []
    try:
        for k, r in enumerate(results):
            data.action = captured
            if slot is not None:
                data.action_slot = slot
            action, _, _ = keyframes.activate_copy(armature, f"{base} goal {k + 1}")
            actions.append(action)
            frames = capture.first_frame + np.arange(len(r["aa"]))
            keyframes.key_bone_rotations(armature, frames, capture.names, animation.key_quaternions_from_aa(r["aa"]))
            keyframes.key_bone_locations(armature, frames, capture.names[:1], np.asarray(r["transl"], np.float32)[:, None])
        use_action(armature, actions[0])
    except BaseException:
        data.action = captured
        if slot is not None:
            data.action_slot = slot
        for action in actions:
            bpy.data.actions.remove(action)
        if not had_data:
            armature.animation_data_clear()
        raise
    return actions


def use_action(armature, action):
    data = armature.animation_data
    data.action = action
    if keyframes.SLOTTED_ACTIONS and data.action_slot is None and len(action.slots):
        data.action_slot = action.slots[0]


class HOIKIT_OT_generate_goal(gripping.CheckpointJob, bpy.types.Operator):
    """Walk the active SMPL-X body from its pose at the current frame to the chosen mesh and grasp it
    (GOAL): each sample keyed from the current frame in a new action "<action> goal N". Esc cancels"""
    bl_idname = "hoikit.generate_goal"
    bl_label = "Generate approach and grasp (GOAL)"
    bl_options = {'REGISTER', 'UNDO'}
    ERRORS = ERRORS
    job_name = "GOAL"
    failure = "Generate approach and grasp (GOAL) failed"
    feature = "GOAL"
    settings = "hoikit_generate"
    capture_class = GoalCapture

    def finish(self, capture, result):
        results, report = result
        try:
            actions = key_samples(capture, results)
        except Exception as err:
            return report_failure(self, "Could not key the motion", err)
        for entry, action in zip(report["samples"], actions):
            entry["action"] = action.name
        capture.body[PROP_GOAL] = json.dumps({**report, "object": capture.object.name,
                                              "first_frame": capture.first_frame})
        capture.restore_frame()
        ended = results[0]["ended"]
        for warning in report["warnings"]:
            self.report({'WARNING'}, f"GOAL: {warning}")
        self.report({'INFO'}, f"GOAL: {len(actions)} motion(s) from frame {capture.first_frame}; sample 1: "
                              f"{len(results[0]['aa'])} frames, {ended}; action {actions[0].name}")
        return {'FINISHED'}


class HOIKIT_OT_goal_use_sample(bpy.types.Operator):
    """Make this GOAL sample's action the body's active action"""
    bl_idname = "hoikit.goal_use_sample"
    bl_label = "Use sample"
    bl_options = {'REGISTER', 'UNDO'}
    index: IntProperty(name="Sample", default=0, min=0)

    def execute(self, context):
        armature, _ = rig.find_body(context.active_object)
        report = stored_goal_report(context)
        samples = report["samples"] if report else []
        if armature is None or self.index >= len(samples) or bpy.data.actions.get(samples[self.index]["action"]) is None:
            self.report({'ERROR'}, "no such GOAL sample on the active body (generate again)")
            return {'CANCELLED'}
        use_action(armature, bpy.data.actions[samples[self.index]["action"]])
        return {'FINISHED'}


def stored_goal_report(context):
    return gripping.stored_report(context, PROP_GOAL)


# ---------------------------------------------------------------------------------- panel


class HOIKIT_PT_generate(bpy.types.Panel):
    bl_label = "Generate (GrabNet, GOAL)"
    bl_idname = "HOIKIT_PT_generate"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "hoikit"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        settings = context.scene.hoikit_generate
        layout.prop(settings, "object")
        row = layout.row()
        row.prop(settings, "samples")
        row.prop(settings, "seed")
        layout.prop(settings, "open_body")
        layout.operator("hoikit.generate_grasp", icon='HAND')
        ready, message = gripping.survey(context, "GrabNet")
        if not ready:
            box_lines(layout.box(), f"{message}. Without them: Auto-grasp on the active body.")
        layout.operator("hoikit.generate_goal", icon='ARMATURE_DATA')
        ready, message = gripping.survey(context, "GOAL")
        if not ready:
            box_lines(layout.box(), message)
        report = stored_goal_report(context)
        if report:
            box = layout.box()
            box.label(text=f"GOAL to {report['object']} from frame {report['first_frame']}:")
            armature, _ = rig.find_body(context.active_object)
            active = armature.animation_data.action if armature and armature.animation_data else None
            for k, s in enumerate(report["samples"]):
                row = box.row()
                row.label(text=f"{k + 1}: {s['frames']} frames, {'reached' if s['reached'] else 'not reached'}")
                op = row.operator("hoikit.goal_use_sample", text="Active" if active and active.name == s.get("action")
                                  else "Use", depress=bool(active and active.name == s.get("action")))
                op.index = k
            for line in report["warnings"] + ([report["open_body"]] if report.get("open_body") else []):
                box_lines(box, line)



def box_lines(box, text):
    for line in gripping.message_lines(text):
        box.label(text=line)


CLASSES = (GenerateSettings, HOIKIT_OT_generate_grasp, HOIKIT_OT_generate_goal, HOIKIT_OT_goal_use_sample,
           HOIKIT_PT_generate)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.hoikit_generate = PointerProperty(type=GenerateSettings)


def unregister():
    del bpy.types.Scene.hoikit_generate
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
