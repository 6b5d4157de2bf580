"""Fitting on imported mocap: "Fit body to markers", "Fit object to markers" and "Save layout
from selection" on a C3D marker armature, "Fit body to skeleton" on a BVH armature, and the
sidebar section showing per-marker (per-joint) errors.

The markers are read back from the marker armature's own keys (what the user sees, edits
included), in its space: Z-up metres, as the C3D importer keys them. All maths happens in the
`hoikit` package (Rust): body fits run on a Rust thread polled by a modal operator (progress in
the status bar, Esc cancels; headless runs block); rigid fits take milliseconds and block.
Results are NEW objects with NEW actions, parented to the marker armature so they stay on the
markers wherever it is moved; nothing of the user's is changed, and nothing is left on cancel
or failure.
"""
from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from . import import_scene, importers, keyframes, models, rig
from .operators import report_failure
from .preferences import get_preferences

PROP_FIT_OF = "hoikit_fit_of"  # on a result: the marker armature it was fitted to
PROP_FIT_LABELS = "hoikit_fit_labels"
PROP_RESIDUAL = "hoikit_residual_mm"  # per-frame, per-marker residual (animated array)
PROP_STATS = "hoikit_residual_stats_mm"  # label -> [median, p95, max]
PROP_FLAGGED = "hoikit_frames_flagged"
FIT_ERRORS = importers.READ_ERRORS + (RuntimeError,)
TIMER_S = 0.1


# ------------------------------------------------------------------------------ the markers

def is_marker_armature(obj):
    return (obj is not None and obj.type == 'ARMATURE' and models.PROP_KIND not in obj
            and str(obj.get(import_scene.PROP_SOURCE_FILE, "")).lower().endswith(".c3d"))


def action_fcurves(obj):
    """The F-curves animating `obj` (its slot's channelbag from 4.4, the action's list before)."""
    animation_data = obj.animation_data
    if animation_data is None or animation_data.action is None:
        return []
    action = animation_data.action
    if not keyframes.SLOTTED_ACTIONS:
        return list(action.fcurves)
    if animation_data.action_slot is None:
        return []
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(animation_data.action_slot)
            if bag is not None:
                return list(bag.fcurves)
    return []


def _keys(fcurve):
    co = np.empty(2 * len(fcurve.keyframe_points), dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co[0::2], co[1::2]


def marker_samples(armature):
    """(frames (N,), labels, subjects, positions (N, P, 3)) from the marker bones' location keys,
    NaN where a marker has no key (the importer keys a location only where it was seen)."""
    curves = {(fc.data_path, fc.array_index): fc for fc in action_fcurves(armature)}
    labels = [bone.name for bone in armature.data.bones]
    keyed = {}
    for label in labels:
        path = keyframes.pose_bone_path(label, "location")
        if all((path, i) in curves for i in range(3)):
            keyed[label] = [_keys(curves[path, i]) for i in range(3)]
    if not keyed:
        raise ValueError(f"{armature.name}: no marker has location keys (import a C3D file first)")
    frames = np.unique(np.concatenate([axes[0][0] for axes in keyed.values()]))
    positions = np.full((len(frames), len(labels), 3), np.nan, dtype=np.float32)
    for p, label in enumerate(labels):
        for i, (times, values) in enumerate(keyed.get(label, ())):
            positions[np.searchsorted(frames, times), p, i] = values
    subjects = [armature.pose.bones[label].get(import_scene.PROP_SUBJECT, "") for label in labels]
    return frames, labels, subjects, positions


def marker_rate(context, armature):
    scene_rate = context.scene.render.fps / context.scene.render.fps_base
    return float(armature.get(import_scene.PROP_SOURCE_RATE, scene_rate))


# Blender keeps no reference to dynamic enum items: hold them here, or their strings go stale.
_ENUM_ITEMS = {}


def _items(key, items):
    _ENUM_ITEMS[key] = items
    return items


def layout_items(self, context):
    names = importers.hoikit_module("layouts").available() if _hoikit_ok() else []
    return _items("layouts", [(n, n, f"Shipped layout {n}") for n in names] + [('FILE', "File…", "A layout .json file")])


def _hoikit_ok():
    try:
        models.hoikit_package()
        return True
    except models.BodyModelError:
        return False


def subject_items(self, context):
    obj = context.active_object
    subjects = list(obj.get(import_scene.PROP_SUBJECTS, [])) if obj is not None else []
    return _items("subjects", [('AUTO', "Best match", "The subject whose labels the layout knows best")] + [
        (s, s, f"Markers of subject {s}") for s in subjects])


def attach_result(result, markers):
    """Parent a result to the marker armature (its keys are in that space) and tag its source."""
    result.parent = markers
    result[PROP_FIT_OF] = markers.name


def store_residuals(obj, frames, labels, residuals_m, stats, flagged):
    """Per-marker statistics as properties, per-frame residuals as an animated array (mm)."""
    obj[PROP_FIT_LABELS] = list(labels)
    obj[PROP_STATS] = {label: [s["median"] or 0.0, s["p95"] or 0.0, s["max"] or 0.0] for label, s in stats.items()}
    obj[PROP_FLAGGED] = int(flagged)
    values = np.nan_to_num(np.asarray(residuals_m, dtype=np.float32) * 1000.0, nan=-1.0)
    obj[PROP_RESIDUAL] = values[0].tolist() if len(values) else [0.0] * len(labels)
    channels = [keyframes.Channel(f'["{PROP_RESIDUAL}"]', k, values[:, k], "Residuals (mm)")
                for k in range(len(labels))]
    keyframes.write_channels(obj, frames, channels, interpolation='CONSTANT')


# ----------------------------------------------------------------------------- body fits

def new_fitted_body(context, model, model_path, name, betas):
    """Armature + mesh of `model` with the fitted shape (shape keys and rest joints)."""
    armature, mesh_obj = rig.build_body(context, model, name, len(betas), 0, False)
    if len(betas):
        rig.set_shape_key_values(mesh_obj, rig.SHAPE_PREFIX, betas)
        rig.set_rest_joints(context, armature, model.joint_names, model.joints_rest(betas))
    for obj in (armature, mesh_obj):
        for key, value in models.source_props(model, model_path).items():
            obj[key] = value
    return armature


def key_fitted_motion(armature, model, frames, poses, trans, action_name):
    timing = importers.Timing(1.0, 1.0, False, 0)
    motion = importers.body_motion(timing, poses.reshape(len(frames), -1, 3), trans, False)
    keyframes.key_bone_rotations(armature, frames, model.joint_names, motion.quaternions, action_name)
    keyframes.key_bone_locations(armature, frames, model.joint_names[:1], motion.root_locations[:, None])


class FitJobModal:
    """A body fit on a Rust thread: `prepare` starts `self.job`, then a modal timer polls it
    (progress in the status bar, Esc cancels) or, headless, `collect` blocks; `finish` bakes the
    result. Also the body choice both body fits offer."""

    body: EnumProperty(name="Body", items=importers.BODY_SOURCES, default='OPEN')
    gender: EnumProperty(name="Gender", items=models.SMPLX_GENDER_ITEMS, default='NEUTRAL')

    def draw_body(self, layout):
        layout.prop(self, "body")
        if self.body == 'SMPLX':
            layout.prop(self, "gender")

    def load_model(self, context):
        """(model, file): the open body, or SMPL-X from the preferences folder."""
        if self.body == 'OPEN':
            return models.load_model("open"), ""
        path = models.smplx_file(get_preferences(context).smplx_dir, self.gender)
        return models.load_model("smplx", str(path)), str(path)

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        try:
            self.prepare(context)
        except FIT_ERRORS as err:
            self.report({'ERROR'}, f"Could not fit {context.active_object.name}: {err}")
            return {'CANCELLED'}
        if bpy.app.background or context.window is None:
            return self.collect(context)
        self.start_modal(context)
        return {'RUNNING_MODAL'}

    def start_modal(self, context):
        wm = context.window_manager
        self.timer = wm.event_timer_add(TIMER_S, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)

    def modal(self, context, event):
        if event.type == 'ESC':
            self.job.cancel()
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'}  # the scene stays as it is while the fit runs
        done, total = self.job.progress()
        context.window_manager.progress_update(int(1000 * done / max(total, 1)))
        context.workspace.status_text_set(f"hoikit: fitting {self.fitting_what()} {done}/{total} (Esc cancels)")
        if not self.job.done():
            return {'RUNNING_MODAL'}
        self.end_modal(context)
        return self.collect(context)

    def collect(self, context):
        """The finished job's result, baked; or the reason there is none."""
        try:
            result = self.job.result()
        except importers.hoikit_module("fit").FitCancelled:
            self.report({'WARNING'}, "Fit cancelled: nothing was created")
            return {'CANCELLED'}
        except FIT_ERRORS as err:
            self.report({'ERROR'}, f"Could not fit {self.armature.name}: {err}")
            return {'CANCELLED'}
        return self.finish(context, result)

    def end_modal(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self.timer)
        wm.progress_end()
        context.workspace.status_text_set(None)

    def cancel(self, context):
        self.job.cancel()
        self.end_modal(context)


class HOIKIT_OT_fit_body(FitJobModal, bpy.types.Operator):
    """Fit a new body to the active C3D marker armature with a marker layout (MoSh++-style, Rust).
    The body gets a new action keyed at the markers' frames; residuals per marker are stored on it.
    Runs in the background with a progress bar; Esc cancels and leaves nothing behind"""
    bl_idname = "hoikit.fit_body"
    bl_label = "Fit body to markers"
    bl_options = {'REGISTER', 'UNDO'}

    layout_name: EnumProperty(name="Layout", items=layout_items)
    layout_file: StringProperty(name="Layout file", subtype='FILE_PATH')
    subject: EnumProperty(name="Subject", items=subject_items)

    @classmethod
    def poll(cls, context):
        return is_marker_armature(context.active_object)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "layout_name")
        if self.layout_name == 'FILE':
            layout.prop(self, "layout_file")
        layout.prop(self, "subject")
        self.draw_body(layout)

    def fitting_what(self):
        return self.picked.subject or "markers"

    def prepare(self, context):
        """Read the markers, load model and layout, start the fit on a Rust thread."""
        layouts, fit = importers.hoikit_module("layouts"), importers.hoikit_module("fit")
        self.armature = context.active_object
        self.frames, labels, subjects, positions = marker_samples(self.armature)
        self.model, self.model_path = self.load_model(context)
        path = bpy.path.abspath(self.layout_file) if self.layout_name == 'FILE' else self.layout_name
        self.marker_layout = layouts.load(path)
        self.marker_layout.check(self.model)
        subject = None if self.subject == 'AUTO' else self.subject
        self.picked = layouts.body_markers(labels, subjects, positions, self.marker_layout, subject=subject,
                                           source=self.armature.name)
        resolved = self.marker_layout.resolve(self.model, self.picked.marker_indices)
        self.job = fit.start_fit_body(self.model, self.picked.markers, self.picked.labels, resolved)

    def finish(self, context, result):
        layouts = importers.hoikit_module("layouts")
        try:
            with import_scene.rollback_on_error(context):
                armature, report = self.create_body(context, result, layouts)
        except Exception as err:  # rolled back
            return report_failure(self, f"Could not build the fitted body on {self.armature.name}", err)
        rig.select_only(context, armature)
        overall = report["residual_mm"]["overall"]
        unknown = f"; ignored labels: {', '.join(self.picked.match.unknown)}" if self.picked.match.unknown else ""
        self.report({'INFO'}, f"Fitted {armature.name}: {len(self.frames)} frames, residual median "
                              f"{overall['median']:.1f} mm, p95 {overall['p95']:.1f} mm{unknown}")
        return {'FINISHED'}

    def create_body(self, context, result, layouts):
        model, markers = self.model, self.armature
        arrays = layouts.amass_arrays(result, model, rate=marker_rate(context, markers))
        betas = arrays["betas"][:model.num_betas]
        name = f"{markers.name}_{self.picked.subject or 'body'}_fit"
        armature = new_fitted_body(context, model, self.model_path, name, betas)
        armature.rotation_euler = importers.Z_UP_OBJECT_ROTATION  # AMASS convention: Z-up world
        attach_result(armature, markers)
        key_fitted_motion(armature, model, self.frames, arrays["poses"], arrays["trans"], f"{name}Action")
        report = layouts.body_fit_report(result, self.picked, self.marker_layout, model, rate=marker_rate(context, markers),
                                         seconds=result.timings.get("stage1_s", 0) + result.timings.get("stage2_s", 0),
                                         source=markers.name)
        store_residuals(armature, self.frames, self.picked.labels, result.residuals,
                        report["residual_mm"]["per_marker"], report["frames_flagged"]["count"])
        return armature, report


# ------------------------------------------------------------------------- skeleton fits

def is_skeleton_armature(obj):
    return (obj is not None and obj.type == 'ARMATURE' and models.PROP_KIND not in obj
            and str(obj.get(import_scene.PROP_SOURCE_FILE, "")).lower().endswith(".bvh"))


def skeleton_items(self, context):
    names = importers.hoikit_module("skeletons").shipped() if _hoikit_ok() else []
    return _items("skeletons", [(n, n, f"Shipped skeleton profile {n}") for n in names]
                  + [('FILE', "File…", "A skeleton profile .json file")])


def skeleton_key_frames(armature):
    """Frames of the keys on the root joint's rotation (the BVH importer keys every joint)."""
    root = armature.data.bones[0].name
    path = keyframes.pose_bone_path(root, "rotation_quaternion")
    curve = next((fc for fc in action_fcurves(armature) if fc.data_path == path), None)
    if curve is None:
        raise ValueError(f"{armature.name}: its root joint {root} has no rotation keys (import a BVH file first)")
    return _keys(curve)[0]


class HOIKIT_OT_fit_skeleton(FitJobModal, bpy.types.Operator):
    """Fit a new body to the joints of the active BVH armature (read from the file it was imported
    from) with a skeleton profile mapping its joints to the body's. The body follows the armature
    and is keyed at its key frames; per-joint errors are stored on it. Esc cancels"""
    bl_idname = "hoikit.fit_skeleton"
    bl_label = "Fit body to skeleton"
    bl_options = {'REGISTER', 'UNDO'}

    skeleton: EnumProperty(name="Skeleton", items=skeleton_items)
    skeleton_file: StringProperty(name="Skeleton file", subtype='FILE_PATH')
    keep_shape: BoolProperty(name="Keep shape", description="Keep the body's proportions (no bone-length fit)")

    @classmethod
    def poll(cls, context):
        return is_skeleton_armature(context.active_object)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "skeleton")
        if self.skeleton == 'FILE':
            layout.prop(self, "skeleton_file")
        self.draw_body(layout)
        layout.prop(self, "keep_shape")

    def fitting_what(self):
        return self.armature.name

    def prepare(self, context):
        """Read the BVH file's joints at the armature's key times and start the fit."""
        fit, layouts, motion = (importers.hoikit_module(m) for m in ("fit", "layouts", "motion"))
        self.armature = context.active_object
        path = bpy.path.abspath(self.skeleton_file) if self.skeleton == 'FILE' else self.skeleton
        self.profile = importers.hoikit_module("skeletons").load(path)
        bvh = importers.hoikit_module("bvh").read_bvh(self.armature[import_scene.PROP_SOURCE_FILE])
        self.frames = skeleton_key_frames(self.armature)
        targets = bvh.world_positions() * self.profile.scale_m
        if len(self.frames) != len(targets):  # imported resampled: sample the joints the same way
            key_rate = context.scene.render.fps / context.scene.render.fps_base
            targets = motion.resample_linear(targets, bvh.rate, key_rate)[:len(self.frames)]
            self.frames = self.frames[:len(targets)]
        self.model, self.model_path = self.load_model(context)
        self.job = fit.start_fit_joints(self.model, layouts.world_to_model(targets, self.profile.up),
                                        list(bvh.joint_names), self.profile.joints, fit_shape=not self.keep_shape)

    def finish(self, context, result):
        try:
            with import_scene.rollback_on_error(context):
                armature = self.create_body(context, result)
        except Exception as err:  # rolled back
            return report_failure(self, f"Could not build the fitted body on {self.armature.name}", err)
        rig.select_only(context, armature)
        errors = result.errors[np.isfinite(result.errors)] * 1000.0
        self.report({'INFO'}, f"Fitted {armature.name}: {len(self.frames)} frames, {len(result.names)} joints, "
                              f"error median {np.median(errors):.1f} mm, max {errors.max():.1f} mm")
        return {'FINISHED'}

    def create_body(self, context, result):
        model, skeleton = self.model, self.armature
        arrays = importers.hoikit_module("layouts").amass_arrays(result, model, rate=1.0, up="y")
        name = f"{skeleton.name}_fit"
        armature = new_fitted_body(context, model, self.model_path, name, arrays["betas"][:model.num_betas])
        # The BVH armature is the file's joints × its import scale, in Blender axes; the body is
        # in metres, model axes: scale it, and turn it for Z-up profiles (model → file axes).
        k = float(skeleton.get(importers.PROP_BVH_SCALE, 1.0)) / self.profile.scale_m
        armature.scale = (k, k, k)
        armature.rotation_euler = (np.pi / 2, 0.0, 0.0) if self.profile.up == "z" else (0.0, 0.0, 0.0)
        attach_result(armature, skeleton)
        key_fitted_motion(armature, model, self.frames, arrays["poses"], arrays["trans"], f"{name}Action")
        store_residuals(armature, self.frames, result.names, result.errors, result.joint_stats(),
                        int(np.count_nonzero(result.flags)))
        return armature


# --------------------------------------------------------------------------- object fits

OBJECT_SOURCES = (
    ('SUBJECT', "Subject", "All markers of one C3D subject (label prefix)"),
    ('SELECTED', "Selected bones", "The marker bones selected in pose mode"),
    ('ART', "ART body", "An ART 6-DOF body: markers NAME, NAMEY, NAMEZ"),
)


def art_items(self, context):
    obj = context.active_object
    if not is_marker_armature(obj) or not _hoikit_ok():
        return [('NONE', "None", "")]
    names = sorted(importers.hoikit_module("rigid").art_bodies([b.name for b in obj.data.bones]))
    return [(n, n, f"ART body {n}") for n in names] or [('NONE', "None", "No NAME/NAMEY/NAMEZ triples")]


def bone_selected(pose_bone):
    """Selection lives on pose bones from Blender 5.0, on bones before."""
    return pose_bone.select if hasattr(pose_bone, "select") else pose_bone.bone.select


class HOIKIT_OT_fit_object(bpy.types.Operator):
    """Fit a rigid object to its markers on the active C3D marker armature (weighted Kabsch per
    frame, gaps slerped and flagged): a new empty, or a linked copy of a mesh placed by a marker
    correspondence, keyed with a new action"""
    bl_idname = "hoikit.fit_object"
    bl_label = "Fit object to markers"
    bl_options = {'REGISTER', 'UNDO'}

    source: EnumProperty(name="Markers", items=OBJECT_SOURCES, default='SUBJECT')
    subject: StringProperty(name="Subject", description="C3D subject (label prefix) of the object")
    art_body: EnumProperty(name="ART body", items=art_items)
    mesh_name: StringProperty(name="Mesh", description="A mesh object to place on the markers (optional)")
    correspondence: StringProperty(name="Correspondence", subtype='FILE_PATH',
                                   description="Layout file placing each marker on the mesh's vertices")
    outlier_mm: FloatProperty(name="Outlier distance (mm)", default=20.0, min=0.0,
                              description="Leave out markers this far from their fitted place (0 keeps all)")

    @classmethod
    def poll(cls, context):
        return is_marker_armature(context.active_object)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "source")
        if self.source == 'SUBJECT':
            layout.prop(self, "subject")
        elif self.source == 'ART':
            layout.prop(self, "art_body")
        layout.prop_search(self, "mesh_name", bpy.data, "objects")
        if self.mesh_name:
            layout.prop(self, "correspondence")
        layout.prop(self, "outlier_mm")

    def invoke(self, context, event):
        if not self.subject:
            subjects = list(context.active_object.get(import_scene.PROP_SUBJECTS, []))
            self.subject = subjects[0] if subjects else ""
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        markers = context.active_object
        try:
            prepared = self.prepare(context, markers)
        except FIT_ERRORS as err:
            self.report({'ERROR'}, f"Could not fit an object on {markers.name}: {err}")
            return {'CANCELLED'}
        try:
            with import_scene.rollback_on_error(context):
                obj = self.create(context, markers, *prepared)
        except Exception as err:  # rolled back
            return report_failure(self, f"Could not create the fitted object on {markers.name}", err)
        rig.select_only(context, obj)
        fit, labels = prepared[1], prepared[2]
        flagged = int(np.count_nonzero(fit.flags))
        rms = np.nanmedian(fit.rms[fit.fitted]) * 1000 if fit.fitted.any() else float("nan")
        self.report({'INFO'}, f"Fitted {obj.name} to {len(labels)} markers: per-frame RMS median {rms:.2f} mm, "
                              f"{flagged} frames flagged")
        return {'FINISHED'}

    def prepare(self, context, markers):
        rigid = importers.hoikit_module("rigid")
        frames, labels, subjects, positions = marker_samples(markers)
        selected = None
        if self.source == 'SELECTED':
            selected = [b.name for b in markers.pose.bones if bone_selected(b)]
            if not selected:
                raise ValueError(f"{markers.name}: no marker bones selected (select the object's markers in pose mode)")
        ids, axes = rigid.select_markers(
            labels, subjects, subject=self.subject if self.source == 'SUBJECT' else None, names=selected,
            art_body=self.art_body if self.source == 'ART' else None, source=markers.name)
        reference = None
        if self.mesh_name:
            ids, reference = self.mesh_reference(labels, ids)
            axes = None
        fit = rigid.fit_rigid(positions[:, ids], reference, axes=axes,
                              outlier_distance=self.outlier_mm / 1000 if self.outlier_mm > 0 else None)
        return frames, fit, [labels[i] for i in ids]

    def mesh_reference(self, labels, ids):
        """Marker places on the mesh (its own coordinates) from the correspondence layout."""
        if not self.correspondence:
            raise ValueError("a mesh needs a correspondence file (a layout on the mesh's vertices)")
        layouts = importers.hoikit_module("layouts")
        correspondence = layouts.load(bpy.path.abspath(self.correspondence))
        match = correspondence.match([labels[i] for i in ids])
        if len(match.capture_indices) < 3:
            raise ValueError(f"{Path(self.correspondence).name}: {match.report()}")
        mesh = self.mesh_source().data
        vertices = np.empty(3 * len(mesh.vertices), dtype=np.float32)
        mesh.vertices.foreach_get("co", vertices)
        mesh.calc_loop_triangles()
        faces = np.empty(3 * len(mesh.loop_triangles), dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", faces)
        points = correspondence.surface_points(vertices.reshape(-1, 3), faces.reshape(-1, 3), match.marker_indices)
        return [ids[k] for k in match.capture_indices], points

    def mesh_source(self):
        obj = bpy.data.objects.get(self.mesh_name)
        if obj is None or obj.type != 'MESH':
            raise ValueError(f"no mesh object named '{self.mesh_name}'")
        return obj

    def create(self, context, markers, frames, fit, labels):
        animation = importers.hoikit_module("animation")
        name = f"{markers.name}_{self.subject or self.art_body or 'object'}_rigid"
        if self.mesh_name:
            obj = self.mesh_source().copy()  # shares the mesh data; the original keeps its animation
            obj.animation_data_clear()
            obj.name = name
        else:
            obj = bpy.data.objects.new(name, None)
            obj.empty_display_type = 'ARROWS'
            obj.empty_display_size = max(float(np.ptp(fit.reference, axis=0).max()) / 2, 0.02)
        import_scene.target_collection(context).objects.link(obj)
        obj.rotation_mode = 'QUATERNION'
        attach_result(obj, markers)
        quaternions = animation.key_quaternions_from_matrices(fit.rotations[:, None])[:, 0]
        import_scene.key_object_motion(obj, frames, quaternions, fit.translations)
        obj.animation_data.action.name = f"{name}Action"
        rigid = importers.hoikit_module("rigid")
        stats = {label: rigid.residual_stats_mm(fit.residuals[:, k]) for k, label in enumerate(labels)}
        store_residuals(obj, frames, labels, fit.residuals, stats, np.count_nonzero(fit.flags))
        return obj


# ------------------------------------------------------------------------ layouts in Blender

SAVE_MODES = (
    ('GROUPS', "Vertex groups", "One vertex group per marker, named by its label, holding its vertex"),
    ('ORDER', "Selection order", "Vertices clicked in edit mode, in the order of the marker armature's labels"),
)


class HOIKIT_OT_save_layout(bpy.types.Operator):
    """Save a marker layout from the active hoikit body: a vertex per label, from vertex groups named
    by the labels or from the vertices clicked (in order) for the labels of a marker armature"""
    bl_idname = "hoikit.save_layout"
    bl_label = "Save layout from selection"
    bl_options = {'REGISTER'}

    filepath: StringProperty(subtype='FILE_PATH', default="layout.json")
    mode: EnumProperty(name="Markers from", items=SAVE_MODES, default='GROUPS')
    markers_name: StringProperty(name="Marker armature",
                                 description="Its bone names are the labels, in order (selection-order mode)")
    offset_mm: FloatProperty(name="Offset (mm)", default=9.5, min=-100.0, max=100.0,
                             description="Marker distance from the skin (9.5 for suit markers, 0 if glued)")

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == 'MESH'

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        mesh_obj = context.active_object
        try:
            picks = self.picks(context, mesh_obj)
            layouts = importers.hoikit_module("layouts")
            model = (mesh_obj.get(models.PROP_KIND, "mesh"), len(mesh_obj.data.vertices))
            markers = [{"label": label, "vertex": vertex} for label, vertex in picks]
            layout = layouts.new(Path(self.filepath).stem, model, markers, default_offset_m=self.offset_mm / 1000)
            path = layout.save(bpy.path.abspath(self.filepath))
        except FIT_ERRORS as err:
            self.report({'ERROR'}, f"Could not save the layout: {err}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Saved {len(picks)} markers to {path}")
        return {'FINISHED'}

    def picks(self, context, mesh_obj):
        """(label, vertex) pairs."""
        if self.mode == 'GROUPS':
            body = rig.find_body(mesh_obj)[0]
            joints = set(body.data.bones.keys()) if body is not None else set()  # skinning groups
            weights = {g.index: [] for g in mesh_obj.vertex_groups if g.name not in joints}
            for v in mesh_obj.data.vertices:
                for g in v.groups:
                    if g.group in weights and g.weight > 0:
                        weights[g.group].append((g.weight, v.index))
            picks = [(mesh_obj.vertex_groups[i].name, max(found)[1]) for i, found in weights.items() if found]
            if not picks:
                raise ValueError(f"{mesh_obj.name} has no marker vertex groups (a group per label, one vertex each)")
            return picks
        markers = bpy.data.objects.get(self.markers_name)
        if not is_marker_armature(markers):
            raise ValueError("choose the C3D marker armature whose labels the clicked vertices follow")
        import bmesh

        if mesh_obj.mode != 'EDIT':
            raise ValueError("click the vertices in edit mode, in label order")
        history = [e.index for e in bmesh.from_edit_mesh(mesh_obj.data).select_history if isinstance(e, bmesh.types.BMVert)]
        labels = [b.name for b in markers.data.bones]
        if not history:
            raise ValueError("no vertex selected (click one per label, in order)")
        if len(history) > len(labels):
            raise ValueError(f"{len(history)} vertices selected for {len(labels)} labels")
        return list(zip(labels, history))


# ------------------------------------------------------------------------------------ panel

class HOIKIT_PT_fitting(bpy.types.Panel):
    bl_label = "Fitting"
    bl_idname = "HOIKIT_PT_fitting"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "hoikit"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        col = layout.column(align=True)
        col.operator("hoikit.fit_body", icon='ARMATURE_DATA')
        col.operator("hoikit.fit_skeleton", icon='BONE_DATA')
        col.operator("hoikit.fit_object", icon='EMPTY_ARROWS')
        col.operator("hoikit.save_layout", icon='EXPORT')
        if obj is None:
            return
        result = obj if PROP_STATS in obj else (obj.parent if obj.parent is not None and PROP_STATS in obj.parent else None)
        if result is None:
            if is_marker_armature(obj):
                layout.label(text=f"{len(obj.data.bones)} markers: {', '.join(obj.get(import_scene.PROP_SUBJECTS, [])) or 'no subjects'}")
            return
        draw_residuals(layout.box(), result)


def draw_residuals(layout, result):
    """Per-marker residuals of a fit, worst first: median / p95 / max (mm) and the current frame."""
    stats = result[PROP_STATS]
    labels = list(result.get(PROP_FIT_LABELS, []))
    now = list(result.get(PROP_RESIDUAL, []))
    layout.label(text=f"Residuals on {result.get(PROP_FIT_OF, '?')} (mm), {result.get(PROP_FLAGGED, 0)} frames flagged")
    row = layout.row()
    for text in ("marker", "now", "median", "p95", "max"):
        row.label(text=text)
    for label in sorted(stats.keys(), key=lambda k: -stats[k][1]):
        median, p95, peak = stats[label]
        current = now[labels.index(label)] if label in labels and labels.index(label) < len(now) else -1
        row = layout.row()
        row.alert = p95 > 30.0
        for text in (label, "—" if current < 0 else f"{current:.1f}", f"{median:.1f}", f"{p95:.1f}", f"{peak:.1f}"):
            row.label(text=text)


CLASSES = (HOIKIT_OT_fit_body, HOIKIT_OT_fit_skeleton, HOIKIT_OT_fit_object, HOIKIT_OT_save_layout, HOIKIT_PT_fitting)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
