"""Generate hands (GRIP, `hoikit.grip`): both hands' motion for the active SMPL-X body and a
moving object over the scene's frame range (ANet's shoulders and elbows too), from the GRIP
checkpoints in the add-on preferences' *Checkpoints folder*.

The body's and the object's motion are read frame by frame as *Compute contacts* reads them;
the networks run as a `jobs.CaptureJob` (Esc cancels; headless runs block). On success the 30
hand bones and the 4 arm bones are keyed on every frame in a new action "<action> grip" (the captured one kept) and
the report is stored on the body. Without verified checkpoints the operator is disabled and the
panel says which files to put where.
"""
import functools
import json
import os

import bpy
from bpy.props import BoolProperty, PointerProperty

from . import contacts, jobs, keyframes, models, preferences, rig
from .operators import report_failure

PROP_REPORT = "hoikit_grip_report"  # JSON of the last run (body mesh object)
ERRORS = (ValueError, OSError, models.BodyModelError)  # hoikit.grip.GripError is a ValueError
_status = {}  # folder → (stamp, items): the survey loads the networks, so it runs once per change
_assets = {}  # (feature, folder) → (stamp, assets)


def hoikit_modules():
    models.hoikit_package()
    import hoikit.animation
    import hoikit.checkpoints
    import hoikit.grip

    return hoikit.grip, hoikit.checkpoints, hoikit.animation


class GripSettings(bpy.types.PropertyGroup):
    object: PointerProperty(name="Object", type=bpy.types.Object, poll=contacts.is_plain_mesh,
                            description="The moving object the hands interact with (keyed over the frame range)")
    open_body: BoolProperty(
        name="Open body through SMPL-X", default=True,
        description="For an open body: run GRIP on SMPL-X (SMPLX_NEUTRAL.npz from the preferences' SMPL-X folder, "
                    "mean shape) and apply its finger rotations to the open body, which has the same skeleton but "
                    "other hand proportions (the fingers' contact is approximate)")
    denoise_arms: BoolProperty(name="Denoise arms (ANet)", default=True,
                               description="Let ANet correct the shoulders and elbows before the hands are made")


def checkpoints_folder(context):
    folder = preferences.get_preferences(context).checkpoints_dir
    return bpy.path.abspath(folder) if folder else ""


def _stamp(folder):
    """What the folder holds, by name, size and time: a changed file means a new survey."""
    stamp = []
    for root, _, files in os.walk(folder):
        for name in sorted(files):
            st = os.stat(os.path.join(root, name))
            stamp.append((root, name, st.st_size, st.st_mtime_ns))
    return tuple(stamp)


FEATURE_FILES = {"GRIP": "cnet.pt, rnet.pt, anet.pt + consts", "GOAL": "gnet.pt, mnet.pt + consts",
                 "GrabNet": "coarsenet.pt, refinenet.pt, bps.npz"}


def survey(context, feature="GRIP"):
    """(ready, one-line message) for `feature`'s files in the preferences' checkpoints folder."""
    _, checkpoints, _ = hoikit_modules()
    folder = checkpoints_folder(context)
    if not folder or not os.path.isdir(folder):
        return False, f"Set the Checkpoints folder in the add-on preferences ({feature}: {FEATURE_FILES[feature]})"
    stamp = _stamp(folder)
    if folder not in _status or _status[folder][0] != stamp:
        _status[folder] = (stamp, checkpoints.survey(folder))
    items = _status[folder][1]
    return checkpoints.ready(items, feature), checkpoints.missing_message(items, feature)


def cached_assets(context, feature, load):
    """`load(folder)` for the preferences' checkpoints folder, kept until a file there changes."""
    folder = checkpoints_folder(context)
    if not folder:
        raise ValueError(f"set the Checkpoints folder in the add-on preferences (the {feature} files)")
    stamp = _stamp(folder)
    key = (feature, folder)
    if key not in _assets or _assets[key][0] != stamp:
        _assets[key] = (stamp, load(folder))
    return _assets[key][1]


def assets(context):
    grip, _, _ = hoikit_modules()
    return cached_assets(context, "GRIP", grip.load_assets)


class GripCapture(contacts.Capture):
    def __init__(self, context):
        settings = context.scene.hoikit_grip
        if settings.object is None or settings.object.type != 'MESH':
            raise ValueError("choose the object (a mesh) in the GRIP panel")
        super().__init__(context, settings.object)
        self.grip_model, self.denoise_arms = self.model, settings.denoise_arms
        if self.model.kind == "open" and settings.open_body:
            smplx_dir = preferences.get_preferences(context).smplx_dir
            self.grip_model = models.load_model("smplx", str(models.smplx_file(smplx_dir, "NEUTRAL")))
        elif self.model.kind != "smplx":
            raise ValueError(f"GRIP needs an SMPL-X body; {self.armature.name} is the {self.model.kind} body "
                             "(for the open body, tick 'Open body through SMPL-X')")
        self.assets = assets(context)

    def call(self):
        grip, _, _ = hoikit_modules()
        return functools.partial(grip.generate_take, self.take(), self.assets, model=self.grip_model,
                                 denoise_arms=self.denoise_arms)


def key_hands(capture, poses):
    """The 30 hand bones and ANet's shoulders and elbows keyed on every frame in a copy of the
    captured action; returns it."""
    _, _, animation = hoikit_modules()
    armature = capture.armature
    had_data = armature.animation_data is not None
    base = armature.animation_data.action.name if had_data and armature.animation_data.action else armature.name
    action, captured, slot = keyframes.activate_copy(armature, f"{base} grip")
    try:
        changed = [*range(16, 20), *range(25, 55)]
        bones = [capture.names[j] for j in changed]
        keyframes.key_bone_rotations(armature, capture.frames, bones,
                                     animation.key_quaternions_from_aa(poses[:, changed]))
    except BaseException:
        keyframes.restore_action(armature, action, captured, slot, had_data)
        raise
    return action


class CheckpointJob(jobs.CaptureJob):
    """A `jobs.CaptureJob` of a neural feature: enabled with the active body, the object chosen in
    the scene settings `settings` and `feature`'s files verified; `capture_class(context)` reads
    the scene and its `call()` is the job."""
    feature = "GRIP"
    settings = "hoikit_grip"
    capture_class = None

    @classmethod
    def poll(cls, context):
        armature, body = rig.find_body(context.active_object)
        if armature is None or body is None or getattr(context.scene, cls.settings).object is None:
            return False
        ready, message = survey(context, cls.feature)
        if not ready:
            cls.poll_message_set(message)
        return ready

    def make_capture(self, context):
        return self.capture_class(context)

    def make_call(self, capture):
        return capture.call()

    def fail(self, context, err):
        self.report({'ERROR'}, f"{self.job_name} could not run: {err}")
        return {'CANCELLED'}


class HOIKIT_OT_grip_hands(CheckpointJob, bpy.types.Operator):
    """Make both hands' motion with GRIP for the active SMPL-X body and the chosen object over the
    scene's frame range: keyed in a new action "<action> grip" (the captured one kept). Esc cancels"""
    bl_idname = "hoikit.grip_hands"
    bl_label = "Generate hands (GRIP)"
    bl_options = {'REGISTER', 'UNDO'}
    ERRORS = ERRORS
    job_name = "GRIP"
    failure = "Generate hands (GRIP) failed"
    capture_class = GripCapture

    def finish(self, capture, result):
        poses, report = result
        try:
            action = key_hands(capture, poses)
        except Exception as err:
            return report_failure(self, "Could not key the hands", err)
        capture.body[PROP_REPORT] = json.dumps({**report, "object": capture.object.name, "action": action.name})
        capture.restore_frame()
        self.report({'INFO'}, f"GRIP: hands for {report['frames']} frames in {report['seconds']:.1f} s "
                              f"({report['grip_frames_per_second']:.0f} frames/s), action {action.name}")
        return {'FINISHED'}


def stored_report(context, prop=PROP_REPORT):
    """The JSON report `prop` the last run stored on the active body, or None."""
    _, body = rig.find_body(context.active_object)
    text = body.get(prop) if body is not None else None
    return json.loads(text) if text else None


class HOIKIT_PT_grip(bpy.types.Panel):
    bl_label = "Generate hands (GRIP)"
    bl_idname = "HOIKIT_PT_grip"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "hoikit"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        settings = context.scene.hoikit_grip
        layout.prop(settings, "object")
        layout.prop(settings, "denoise_arms")
        layout.prop(settings, "open_body")
        ready, message = survey(context)
        layout.operator("hoikit.grip_hands", icon='HAND')
        if not ready:
            box = layout.box()
            for line in message_lines(message):
                box.label(text=line)
        report = stored_report(context)
        if report:
            box = layout.box()
            box.label(text=f"{report['object']}: {report['frames']} frames → {report['action']}")
            box.label(text=f"{report['grip_frames_per_second']:.0f} frames/s; ANet: {report['anet']}")
            if report.get("open_body"):
                for line in message_lines(report["open_body"]):
                    box.label(text=line)


def message_lines(message, width=60):
    words, lines = message.split(), [""]
    for w in words:
        if len(lines[-1]) + len(w) + 1 > width:
            lines.append("")
        lines[-1] = f"{lines[-1]} {w}".strip()
    return lines


CLASSES = (GripSettings, HOIKIT_OT_grip_hands, HOIKIT_PT_grip)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.hoikit_grip = PointerProperty(type=GripSettings)


def unregister():
    del bpy.types.Scene.hoikit_grip
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
