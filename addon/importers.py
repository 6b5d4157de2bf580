"""File > Import operators: C3D markers, AMASS / SMPL-X motion, GRAB sequences, BVH.

Each import runs in two steps: `prepare` reads the file and computes every array to key through
the `hoikit` package (Rust: readers, rotations, slerp resampling), touching no Blender data;
`create` then makes the objects and writes all keys in bulk (keyframes.py). A failure in the
first step is an ERROR report; in the second, everything created is removed again. Imports are
fast enough (10,000 frames in about a second) to run blocking, in the UI and headless alike.

Frame rate: SOURCE sets the scene to the file's rate exactly (fps / fps_base, e.g. 59.94 Hz →
60 / 1.001) and writes one key per source frame; RESAMPLE keeps the scene rate and resamples
the motion to it in Rust. The source rate is stored on each animated object (hoikit_source_rate).
"""
import importlib
import math
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from . import import_scene, keyframes, models, rig
from .operators import report_failure
from .preferences import get_preferences

READ_ERRORS = (ValueError, OSError, KeyError, models.BodyModelError)  # hoikit.ModelError is a ValueError
MARKER_BONE_LENGTH = 0.03
# The body rig shows Y-up model axes Z-up (rig.to_blender, +90° about X). Motion whose world is
# Z-up already (AMASS, GRAB) is shown as is by rotating the armature object back: the official
# SMPL-X add-on keys the same −90° X rotation on its root bone for AMASS.
Z_UP_OBJECT_ROTATION = (-math.pi / 2, 0.0, 0.0)
# Display length of BVH bones, as a fraction of the skeleton's rest-pose extent.
SKELETON_BONE_FRACTION = 0.03

FPS_MODES = (
    ('SOURCE', "Source rate",
     "Set the scene frame rate to the file's rate exactly (fps / fps base); one key per source frame"),
    ('RESAMPLE', "Scene rate",
     "Keep the scene frame rate and resample the motion to it (slerp for rotations, linear for positions)"),
)
BODY_SOURCES = (
    ('OPEN', "Open body", "CC0 MakeHuman-based body with the SMPL-X skeleton; no licence needed"),
    ('SMPLX', "SMPL-X", "SMPL-X model from the folder set in the preferences"),
)
GENDERS = [('FILE', "From file", "The gender stored in the motion file (neutral when it has none)")] + \
    models.SMPLX_GENDER_ITEMS


def hoikit_module(name):
    """A `hoikit` submodule (motion, c3d, bvh, animation, rotations)."""
    models.hoikit_package()
    try:
        return importlib.import_module(f"hoikit.{name}")
    except ImportError as err:
        raise models.BodyModelError(f"hoikit.{name} is not available ({err}); reinstall the extension") from err


@dataclass
class Timing:
    """When the keys go: one per sample at `key_rate` from `frame_start`."""
    source_rate: float
    key_rate: float
    resample: bool
    frame_start: int

    def frames(self, count):
        return self.frame_start + np.arange(count, dtype=np.float32)

    def frame_of(self, seconds):
        """The nearest frame to a time after the first sample (timeline markers are whole frames)."""
        return round(self.frame_start + seconds * self.key_rate)


class MotionImport(ImportHelper):
    """Shared by the importers: file browser, frame-rate options, prepare/create with rollback."""
    bl_options = {'REGISTER', 'UNDO'}

    fps_mode: EnumProperty(name="Frame rate", items=FPS_MODES, default='SOURCE')
    frame_start: IntProperty(name="Start frame", description="Frame of the first sample", default=1)
    set_frame_range: BoolProperty(name="Set frame range", description="Set the scene's start/end to the motion",
                                  default=True)

    def execute(self, context):
        path = Path(bpy.path.abspath(self.filepath))
        try:
            prepared = self.prepare(context, path)
        except READ_ERRORS as err:
            message = str(err) if path.name in str(err) else f"{path.name}: {err}"
            self.report({'ERROR'}, f"Could not import {message}")
            return {'CANCELLED'}
        try:
            with import_scene.rollback_on_error(context):
                obj, summary = self.create(context, path, prepared)
                self.apply_timing(context, prepared.timing, prepared.num_keys)
        except Exception as err:  # rolled back
            return report_failure(self, f"Could not import {path.name}", err)
        rig.select_only(context, obj)
        self.report({'INFO'}, summary)
        return {'FINISHED'}

    def timing(self, context, source_rate):
        if not source_rate > 0:
            raise ValueError(f"the frame rate is {source_rate}")
        if self.fps_mode == 'SOURCE':
            return Timing(source_rate, source_rate, False, self.frame_start)
        scene_rate = context.scene.render.fps / context.scene.render.fps_base
        resample = not math.isclose(scene_rate, source_rate, rel_tol=hoikit_module("animation").RATE_TOLERANCE)
        return Timing(source_rate, scene_rate, resample, self.frame_start)

    def apply_timing(self, context, timing, num_keys):
        scene = context.scene
        if self.fps_mode == 'SOURCE':
            scene.render.fps, scene.render.fps_base = hoikit_module("animation").scene_fps(timing.source_rate)
        if self.set_frame_range:
            scene.frame_start, scene.frame_end = self.frame_start, self.frame_start + max(num_keys, 1) - 1

    def draw(self, context):
        self.draw_options(self.layout)
        header, body = self.layout.panel(f"{self.bl_idname}.timing")
        header.label(text="Frame rate")
        if body:
            body.prop(self, "fps_mode", text="")
            body.prop(self, "frame_start")
            body.prop(self, "set_frame_range")



def resampled(timing, kind, array):
    """`array` at the key rate: kind "aa" (slerp), "linear", or "points" (linear, NaN = missing)."""
    if not timing.resample:
        return array
    motion = hoikit_module("motion")
    resample = {"aa": motion.resample_aa, "linear": motion.resample_linear,
                "points": hoikit_module("animation").resample_points}[kind]
    return resample(array, timing.source_rate, timing.key_rate)


# --------------------------------------------------------------------------------------- C3D

@dataclass
class PreparedMarkers:
    timing: Timing
    labels: list
    subjects: list
    positions: np.ndarray  # (N, P, 3) metres, Blender axes, NaN where missing
    visibility: list  # per marker: (sample indices, 1/0 values) of its CONSTANT visibility keys
    events: list  # (name, frame)

    @property
    def num_keys(self):
        return len(self.positions)


UP_AXES_MARKERS = (
    ('Z', "Z up", "The file is Z-up (most labs): coordinates are used as they are"),
    ('Y', "Y up", "The file is Y-up: (x, y, z) is shown as (x, −z, y)"),
)


class HOIKIT_OT_import_c3d(MotionImport, bpy.types.Operator):
    """Import C3D markers as one armature with a bone per marker (bone names = labels).
    Locations are keyed in metres where a marker was seen; missing samples get no location key, and
    the bone's scale is keyed 0 (CONSTANT) while missing and 1 while seen, so gaps show as gaps.
    Subject prefixes are kept as a custom property per bone; events become timeline markers"""
    bl_idname = "hoikit.import_c3d"
    bl_label = "Import C3D markers"
    menu_text = "C3D markers (.c3d)"
    filename_ext = ".c3d"

    filter_glob: StringProperty(default="*.c3d", options={'HIDDEN'})
    up_axis: EnumProperty(name="Up axis", items=UP_AXES_MARKERS, default='Z')

    def draw_options(self, layout):
        layout.prop(self, "up_axis")

    def prepare(self, context, path):
        animation = hoikit_module("animation")
        c3d = hoikit_module("c3d").read_c3d(path)
        timing = self.timing(context, c3d.rate)
        positions = animation.c3d_points_m(c3d)
        if self.up_axis == 'Y':
            positions = rig.to_blender(positions)
        positions = resampled(timing, "points", positions)
        labels = [label or f"Point{p:03d}" for p, label in enumerate(c3d.labels)]
        seen = ~np.isnan(positions[..., 0])
        visibility = [animation.visibility_keys(seen[:, p]) for p in range(len(labels))]
        events = [(name, timing.frame_of(seconds)) for name, seconds in animation.c3d_event_seconds(c3d)]
        return PreparedMarkers(timing, labels, list(c3d.subjects), positions, visibility, events)

    def create(self, context, path, prepared):
        obj, bone_names = import_scene.create_marker_armature(
            context, path.stem, prepared.labels, MARKER_BONE_LENGTH)
        import_scene.key_markers(obj, bone_names, prepared.timing.frames(prepared.num_keys),
                                 prepared.positions, prepared.visibility)
        for name, subject in zip(bone_names, prepared.subjects):
            if subject:
                obj.pose.bones[name][import_scene.PROP_SUBJECT] = subject
        obj[import_scene.PROP_SUBJECTS] = sorted(set(filter(None, prepared.subjects)))
        import_scene.set_source(obj, path, prepared.timing.source_rate)
        import_scene.add_timeline_markers(context.scene, prepared.events)
        return obj, (f"Imported {len(bone_names)} markers × {prepared.num_keys} frames"
                     f" and {len(prepared.events)} events from {path.name}")


# --------------------------------------------------------------------------------------- BVH

@dataclass
class PreparedSkeleton:
    timing: Timing
    names: list
    parents: list
    heads: np.ndarray  # (J, 3) rest joints, Blender axes
    quaternions: np.ndarray  # (N, J, 4)
    moving: list  # joints with position channels
    locations: np.ndarray  # (N, len(moving), 3) bone-local

    @property
    def num_keys(self):
        return len(self.quaternions)


PROP_BVH_SCALE = "hoikit_bvh_scale"  # Blender units per file unit, as imported

UP_AXES_RIG = (
    ('Y', "Y up", "The file is Y-up (the BVH convention): shown Z-up as (x, −z, y)"),
    ('Z', "Z up", "The file is Z-up: the armature object is rotated −90° about X"),
)


class HOIKIT_OT_import_bvh(MotionImport, bpy.types.Operator):
    """Import a BVH motion onto a new armature built from its hierarchy: every joint's rotation
    as a quaternion, plus location keys for joints with position channels (root and 6-channel joints)"""
    bl_idname = "hoikit.import_bvh"
    bl_label = "Import BVH"
    menu_text = "BVH motion (.bvh)"
    filename_ext = ".bvh"

    filter_glob: StringProperty(default="*.bvh", options={'HIDDEN'})
    scale: FloatProperty(name="Scale", description="Blender units per file unit (BVH has no unit)",
                         default=1.0, min=1e-6, soft_min=0.001, soft_max=100.0)
    up_axis: EnumProperty(name="Up axis", items=UP_AXES_RIG, default='Y')

    def draw_options(self, layout):
        layout.prop(self, "scale")
        layout.prop(self, "up_axis")

    def prepare(self, context, path):
        animation, rotations = hoikit_module("animation"), hoikit_module("rotations")
        bvh = hoikit_module("bvh").read_bvh(path)
        timing = self.timing(context, bvh.rate)
        parents = np.asarray(bvh.parents).tolist()
        moving = [j for j, channels in enumerate(bvh.channels) if any(c.endswith("position") for c in channels)]
        rest = animation.rest_positions(bvh.offsets, parents, self.scale)
        axis_angle = resampled(timing, "aa", rotations.matrix_to_aa(bvh.local_rotations()))
        locations = resampled(timing, "linear", animation.bvh_pose_locations(bvh, scale=self.scale)[:, moving])
        return PreparedSkeleton(timing, list(bvh.joint_names), parents, rig.to_blender(rest),
                                animation.key_quaternions_from_aa(axis_angle), moving, locations)

    def create(self, context, path, prepared):
        heads = prepared.heads
        bone_length = max(float(np.ptp(heads, axis=0).max()) * SKELETON_BONE_FRACTION, 1e-3)
        obj = import_scene.create_skeleton_armature(
            context, path.stem, prepared.names, prepared.parents, heads, bone_length)
        if self.up_axis == 'Z':
            obj.rotation_euler = Z_UP_OBJECT_ROTATION
        frames = prepared.timing.frames(prepared.num_keys)
        keyframes.key_bone_rotations(obj, frames, prepared.names, prepared.quaternions)
        keyframes.key_bone_locations(obj, frames, [prepared.names[j] for j in prepared.moving], prepared.locations)
        import_scene.set_source(obj, path, prepared.timing.source_rate)
        obj[PROP_BVH_SCALE] = float(self.scale)  # "Fit body to skeleton" places the body with it
        return obj, f"Imported {len(prepared.names)} joints × {prepared.num_keys} frames from {path.name}"


# ------------------------------------------------------------------------------ bodies (AMASS)

@dataclass
class BodyMotion:
    """One body's keys: quaternions (N, J, 4) in joint order, root location (N, 3), correctives."""
    quaternions: np.ndarray
    root_locations: np.ndarray
    pose_features: np.ndarray = None  # (N, P) Pose### values, or None


def body_motion(timing, full_pose, trans, correctives):
    """Keys for a body from (N, J, 3) axis-angle and (N, 3) translation, resampled as needed.

    SMPL-X rotates about the rest pelvis J_0 and adds trans after skinning; the pelvis bone's
    pose location moves its head (the rotation pivot) by the same amount, so trans goes straight in.
    """
    animation, rotations = hoikit_module("animation"), hoikit_module("rotations")
    full_pose = resampled(timing, "aa", np.asarray(full_pose, dtype=np.float32))
    trans = resampled(timing, "linear", np.asarray(trans, dtype=np.float32))
    features = rotations.pose_features(rotations.aa_to_matrix(full_pose)) if correctives else None
    return BodyMotion(animation.key_quaternions_from_aa(full_pose), trans, features)


class BodyImport(MotionImport):
    """Options and body building for imports onto a hoikit body (rig.py)."""
    body: EnumProperty(name="Body", items=BODY_SOURCES, default='OPEN')
    gender: EnumProperty(name="Gender", items=GENDERS, default='FILE')
    correctives: BoolProperty(
        name="Pose correctives",
        description="Add the Pose### corrective shape keys and key them every frame "
                    "(slow: multiplies playback and export cost)",
        default=False,
    )

    def draw_body_options(self, layout):
        layout.prop(self, "body")
        if self.body == 'SMPLX':
            layout.prop(self, "gender")
        layout.prop(self, "correctives")

    def load_body_model(self, context, file_gender):
        """(model, path, gender or None) for the chosen body."""
        if self.body == 'OPEN':
            return models.load_model("open"), "", None
        gender = self.gender
        if gender == 'FILE':
            gender = str(file_gender).upper() if str(file_gender).upper() in models.SMPLX_GENDERS else 'NEUTRAL'
        path = models.smplx_file(get_preferences(context).smplx_dir, gender)
        return models.load_model("smplx", str(path)), str(path), gender

    def keys_correctives(self, model):
        return self.correctives and model.num_pose_correctives > 0

    def build_body(self, context, name, model, model_path, gender, betas=None, num_expressions=0):
        """A new body (armature, mesh) shaped by `betas` where the model has a shape space."""
        correctives = self.keys_correctives(model)
        if self.correctives and not correctives:
            self.report({'WARNING'}, f"{name}: the {model.kind} body has no pose correctives")
        num_betas = min(len(betas), model.num_betas) if betas is not None else 0
        armature, mesh_obj = rig.build_body(context, model, name, num_betas, num_expressions, correctives)
        if num_betas:
            rig.set_shape_key_values(mesh_obj, rig.SHAPE_PREFIX, betas[:num_betas])
            rig.set_rest_joints(context, armature, model.joint_names, model.joints_rest(betas[:num_betas]))
        for obj in (armature, mesh_obj):
            for key, value in models.source_props(model, model_path).items():
                obj[key] = value
            if gender:
                obj[models.PROP_GENDER] = gender
        return armature, mesh_obj


def key_body(armature, mesh_obj, names, frames, motion):
    keyframes.key_bone_rotations(armature, frames, names, motion.quaternions)
    keyframes.key_bone_locations(armature, frames, names[:1], motion.root_locations[:, None])
    if motion.pose_features is not None:
        keys = [key.name for key in rig.shape_keys_with_prefix(mesh_obj, rig.POSE_PREFIX)]
        keyframes.key_shape_keys(mesh_obj, frames, keys, motion.pose_features[:, :len(keys)])


@dataclass
class PreparedBody:
    timing: Timing
    model: object
    model_path: str
    gender: str
    betas: np.ndarray
    motion: BodyMotion

    @property
    def num_keys(self):
        return len(self.motion.quaternions)


UP_AXES_BODY = (
    ('Z', "Z up (AMASS)", "The motion's world is Z-up, as in AMASS: the armature object is rotated "
                          "−90° about X (the official SMPL-X add-on's AMASS root rotation)"),
    ('Y', "Y up", "The motion is in the SMPL-X model's own Y-up axes: no extra rotation"),
)


class HOIKIT_OT_import_amass(BodyImport, bpy.types.Operator):
    """Import an AMASS / SMPL-X .npz motion (poses N×165 or SMPL-H N×156, trans, betas) onto a new
    hoikit body: pose-bone quaternions from the poses, the pelvis location from trans, the shape
    from betas (SMPL-X). AMASS is Z-up: by default the armature object is rotated −90° about X"""
    bl_idname = "hoikit.import_amass"
    bl_label = "Import AMASS / SMPL-X motion"
    menu_text = "AMASS / SMPL-X motion (.npz)"
    filename_ext = ".npz"

    filter_glob: StringProperty(default="*.npz", options={'HIDDEN'})
    up_axis: EnumProperty(name="Up axis", items=UP_AXES_BODY, default='Z')

    def draw_options(self, layout):
        self.draw_body_options(layout)
        layout.prop(self, "up_axis")

    def prepare(self, context, path):
        sequence = hoikit_module("motion").read_amass(path)
        model, model_path, gender = self.load_body_model(context, sequence.gender)
        if sequence.full_pose.shape[1] != model.num_joints:
            raise ValueError(f"{path.name}: {sequence.full_pose.shape[1]} joints, the body has {model.num_joints}")
        timing = self.timing(context, sequence.rate)
        motion = body_motion(timing, sequence.full_pose, sequence.trans, self.keys_correctives(model))
        betas = np.asarray(sequence.betas, dtype=np.float32)
        if model.kind == "open" and sequence.body_kind != "open":
            # SMPL(-X/-H) betas mean nothing in the open body's own shape space.
            betas = np.zeros(0, dtype=np.float32)
        return PreparedBody(timing, model, model_path, gender, betas, motion)

    def create(self, context, path, prepared):
        model = prepared.model
        armature, mesh_obj = self.build_body(context, path.stem, model, prepared.model_path, prepared.gender,
                                             prepared.betas)
        if model.num_betas == 0 and np.any(prepared.betas):
            self.report({'WARNING'}, f"{path.name}: the {model.kind} body has no shape space; betas ignored")
        if self.up_axis == 'Z':
            armature.rotation_euler = Z_UP_OBJECT_ROTATION
        key_body(armature, mesh_obj, model.joint_names, prepared.timing.frames(prepared.num_keys), prepared.motion)
        import_scene.set_source(armature, path, prepared.timing.source_rate)
        return armature, f"Imported {prepared.num_keys} frames of {path.name} onto {armature.name}"


# --------------------------------------------------------------------------------------- GRAB

MANO_SIDES = {"left": "LEFT", "right": "RIGHT"}
PROP_TEMPLATE = "hoikit_template"


def mano_file(mano_dir, side):
    """MANO_LEFT/RIGHT(.npz or .pkl) in the preferences folder (or its mano/ subfolder), or None."""
    if not mano_dir:
        return None
    root = Path(bpy.path.abspath(mano_dir))
    for folder in (root, root / "mano"):
        for ext in (".npz", ".pkl"):
            candidate = folder / f"MANO_{MANO_SIDES[side]}{ext}"
            if candidate.is_file():
                return candidate
    return None


@dataclass
class PreparedHand:
    side: str
    model: object
    model_path: str
    motion: BodyMotion


@dataclass
class PreparedRigid:
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    quaternions: np.ndarray  # (N, 4)
    locations: np.ndarray  # (N, 3)


@dataclass
class PreparedGrab:
    timing: Timing
    name: str
    body: PreparedBody
    template_path: str  # the subject's personal template, on SMPL-X
    expression: np.ndarray  # (N, E)
    hands: list
    rigids: list

    @property
    def num_keys(self):
        return self.body.num_keys


def rigid_motion(timing, rotation_matrices, transl):
    """(N, 4) key quaternions and (N, 3) locations of a rigid object, resampled as needed."""
    animation, rotations = hoikit_module("animation"), hoikit_module("rotations")
    axis_angle = resampled(timing, "aa", rotations.matrix_to_aa(rotation_matrices)[:, None])
    return animation.key_quaternions_from_aa(axis_angle)[:, 0], resampled(timing, "linear", transl)


class HOIKIT_OT_import_grab(BodyImport, bpy.types.Operator):
    """Import a GRAB sequence in one go, into a new collection: the body (the subject's personal
    template on SMPL-X), both MANO hands when the preferences' MANO folder has them (otherwise the
    body's own hands carry the finger motion), and the object and table meshes with their rigid
    motion. GRAB's world is Z-up and shown as is"""
    bl_idname = "hoikit.import_grab"
    bl_label = "Import GRAB sequence"
    menu_text = "GRAB sequence (.npz)"
    filename_ext = ".npz"

    filter_glob: StringProperty(default="*.npz", options={'HIDDEN'})

    def draw_options(self, layout):
        self.draw_body_options(layout)

    def prepare(self, context, path):
        sequence = hoikit_module("motion").read_grab(path)
        timing = self.timing(context, sequence.rate)
        model, model_path, gender = self.load_body_model(context, sequence.gender)
        params = sequence.body.params
        template_path = ""
        if model.kind == "smplx":  # GRAB's own reconstruction: personal template, hand PCA
            model = sequence.body_model(model)
            full_pose = sequence.body_full_pose(model)
            template_path = str(sequence.body.vtemp_path)
        else:  # no hand PCA basis: the stored full pose (hand mean included)
            full_pose = params["fullpose"].reshape(-1, 55, 3)
        body = PreparedBody(timing, model, model_path, gender, None,
                            body_motion(timing, full_pose, params["transl"], self.keys_correctives(model)))
        expression = resampled(timing, "linear", params["expression"])
        rigids = [
            PreparedRigid(sequence.obj_name, sequence.object.vertices, sequence.object.faces,
                          *rigid_motion(timing, sequence.object_rotations(), sequence.object.params["transl"])),
            PreparedRigid("table", sequence.table.vertices, sequence.table.faces,
                          *rigid_motion(timing, sequence.table_rotations(), sequence.table.params["transl"])),
        ]
        name = f"{sequence.sbj_id}_{path.stem}"
        hands = self.prepare_hands(context, sequence, timing)
        return PreparedGrab(timing, name, body, template_path, expression, hands, rigids)

    def prepare_hands(self, context, sequence, timing):
        hands = []
        for side in MANO_SIDES:
            path = mano_file(get_preferences(context).mano_dir, side)
            if path is None:
                continue
            mano = models.load_model("mano", str(path))
            transl = (sequence.lhand if side == "left" else sequence.rhand).params["transl"]
            motion = body_motion(timing, sequence.hand_full_pose(side, mano), transl, False)
            hands.append(PreparedHand(side, sequence.hand_model(side, mano), str(path), motion))
        return hands

    def create(self, context, path, prepared):
        collection = import_scene.new_collection(context, prepared.name)
        frames = prepared.timing.frames(prepared.num_keys)
        armature, mesh_obj = self.create_body(context, prepared, frames)
        bodies = [(armature, mesh_obj)] + [self.create_hand(context, prepared.name, hand, frames)
                                           for hand in prepared.hands]
        rigids = [import_scene.create_rigid_mesh(collection, rigid.name, rigid.vertices, rigid.faces)
                  for rigid in prepared.rigids]
        for obj, rigid in zip(rigids, prepared.rigids):
            import_scene.key_object_motion(obj, frames, rigid.quaternions, rigid.locations)
        for body_armature, body_mesh in bodies:
            body_armature.rotation_euler = Z_UP_OBJECT_ROTATION
            import_scene.move_to_collection(collection, (body_armature, body_mesh))
        for obj in [a for a, _ in bodies] + rigids:
            import_scene.set_source(obj, path, prepared.timing.source_rate)
        hands = "MANO hands" if prepared.hands else "the body's own hands (no MANO files in the preferences)"
        return armature, (f"Imported {prepared.num_keys} frames of {path.name}: body, {hands}, "
                          f"{prepared.rigids[0].name} and table")

    def create_body(self, context, prepared, frames):
        body = prepared.body
        armature, mesh_obj = self.build_body(context, f"{prepared.name}_body", body.model, body.model_path,
                                             body.gender, num_expressions=prepared.expression.shape[1])
        key_body(armature, mesh_obj, body.model.joint_names, frames, body.motion)
        if prepared.template_path:
            armature[PROP_TEMPLATE] = prepared.template_path
        expressions = [key.name for key in rig.shape_keys_with_prefix(mesh_obj, rig.EXPRESSION_PREFIX)]
        if expressions:
            keyframes.key_shape_keys(mesh_obj, frames, expressions, prepared.expression[:, :len(expressions)])
        return armature, mesh_obj

    @staticmethod
    def create_hand(context, name, hand, frames):
        armature, mesh_obj = rig.build_body(context, hand.model, f"{name}_{hand.side}_hand", 0, 0, False)
        for obj in (armature, mesh_obj):
            for key, value in models.source_props(hand.model, hand.model_path).items():
                obj[key] = value
        key_body(armature, mesh_obj, hand.model.joint_names, frames, hand.motion)
        return armature, mesh_obj


@dataclass
class PreparedTake:
    timing: Timing
    name: str
    body: PreparedBody
    rigid: PreparedRigid
    up: str

    @property
    def num_keys(self):
        return self.body.num_keys


class HOIKIT_OT_import_take(BodyImport, bpy.types.Operator):
    """Import a hoikit take (what hoikit swap, grip, goal and take write): the body on the model the
    take names (the open body, or SMPL-X from the preferences when the file is not found) and the
    object with its motion, into a new collection"""
    bl_idname = "hoikit.import_take"
    bl_label = "Import hoikit take"
    menu_text = "hoikit take (.npz)"
    filename_ext = ".npz"

    filter_glob: StringProperty(default="*.npz", options={'HIDDEN'})

    def draw_options(self, layout):
        layout.prop(self, "correctives")

    def prepare(self, context, path):
        take = hoikit_module("contact").read_take(path)
        timing = self.timing(context, take.framerate)
        model, model_path = self.take_model(context, take)
        betas = None if model.kind == "open" else np.asarray(take.betas, np.float32)
        poses, trans = np.asarray(take.poses, np.float32), np.asarray(take.trans, np.float32)
        body = PreparedBody(timing, model, model_path, None, betas,
                            body_motion(timing, poses, trans, self.keys_correctives(model)))
        rotations = np.asarray(take.object_rotations, np.float32)
        translations = np.asarray(take.object_translations, np.float32)
        if take.up_axis == "y":  # model axes → Blender's: the rig does it for the body, here for the object
            axes = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], np.float32)
            rotations, translations = axes @ rotations, translations @ axes.T
        rigid = PreparedRigid(take.object_name or "object", np.asarray(take.object_vertices),
                              np.asarray(take.object_faces), *rigid_motion(timing, rotations, translations))
        return PreparedTake(timing, path.stem, body, rigid, take.up_axis)

    def take_model(self, context, take):
        ref = take.model
        if ref == "open":
            return models.load_model("open"), ""
        if isinstance(ref, tuple) or not Path(str(ref)).is_file():
            gender = ref[1] if isinstance(ref, tuple) else "NEUTRAL"
            path = models.smplx_file(get_preferences(context).smplx_dir, str(gender).upper() or "NEUTRAL")
            return models.load_model("smplx", str(path)), str(path)
        return models.load_model("smplx", str(ref)), str(ref)

    def create(self, context, path, prepared):
        collection = import_scene.new_collection(context, prepared.name)
        frames = prepared.timing.frames(prepared.num_keys)
        body = prepared.body
        armature, mesh_obj = self.build_body(context, prepared.name, body.model, body.model_path, None, body.betas)
        key_body(armature, mesh_obj, body.model.joint_names, frames, body.motion)
        rigid = import_scene.create_rigid_mesh(collection, prepared.rigid.name, prepared.rigid.vertices,
                                               prepared.rigid.faces)
        import_scene.key_object_motion(rigid, frames, prepared.rigid.quaternions, prepared.rigid.locations)
        if prepared.up == "z":
            armature.rotation_euler = Z_UP_OBJECT_ROTATION
        import_scene.move_to_collection(collection, (armature, mesh_obj))
        for obj in (armature, rigid):
            import_scene.set_source(obj, path, prepared.timing.source_rate)
        return armature, f"Imported {prepared.num_keys} frames of {path.name}: body and {prepared.rigid.name}"


IMPORTERS = (HOIKIT_OT_import_c3d, HOIKIT_OT_import_amass, HOIKIT_OT_import_grab, HOIKIT_OT_import_bvh,
             HOIKIT_OT_import_take)


def menu_import(self, context):
    for cls in IMPORTERS:
        self.layout.operator(cls.bl_idname, text=f"hoikit: {cls.menu_text}")


def register():
    for cls in IMPORTERS:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    for cls in reversed(IMPORTERS):
        bpy.utils.unregister_class(cls)
