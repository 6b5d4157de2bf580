"""Contacts: "Compute contacts" between a hoikit body and a mesh object over the scene's frame
range (GRAB's annotation and the interaction metrics, `hoikit.contact`), shown as colour
attributes (a heatmap over all frames, and the current frame's contact while scrubbing),
timeline markers at grasp start and release, and the metrics in the panel; export to JSON/CSV.

The add-on only reads the scene (pose-bone quaternions, the pelvis location, world matrices,
mesh data) and writes results. Frames are read on the main thread, a few per timer tick; the
annotation runs on a Rust thread the modal operator polls (ESC cancels). Headless runs block.
Per-frame results live in custom properties of the two objects, so scrubbing works after
reopening the file.
"""
import json

import bpy
import numpy as np
from bpy.props import EnumProperty, PointerProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from . import models, rig
from .importers import PROP_TEMPLATE
from .operators import end_modal_job, report_failure, start_modal_job

HEATMAP = "hoikit_contact_heatmap"
FRAME = "hoikit_contact_frame"
PROP_REPORT = "hoikit_contacts_report"   # JSON report (body mesh object)
PROP_OFFSETS = "hoikit_contacts_offsets"  # per-frame CSR of contact vertices (both objects)
PROP_INDICES = "hoikit_contacts_indices"
PROP_FRAME_START = "hoikit_contacts_frame_start"
PROP_OBJECT = "hoikit_contacts_object"
MARKER_PREFIX = "hoikit: "
FRAMES_PER_TICK = 8
TIMER_SECONDS = 0.05
ERRORS = (ValueError, OSError, models.BodyModelError)  # hoikit.ModelError is a ValueError


def contact_module():
    models.hoikit_package()
    import hoikit.contact

    return hoikit.contact


def is_plain_mesh(_settings, obj):
    return obj.type == 'MESH' and models.PROP_KIND not in obj


class ContactSettings(bpy.types.PropertyGroup):
    object: PointerProperty(name="Object", type=bpy.types.Object, poll=is_plain_mesh,
                            description="The mesh the body handles")
    display: EnumProperty(
        name="Show",
        items=(('HEATMAP', "Heatmap", "Frames in contact per vertex, over the whole range"),
               ('FRAME', "Current frame", "Contact at the current frame (updates while scrubbing)")),
        default='HEATMAP',
        update=lambda self, context: show_attribute(context.scene),
    )


# ------------------------------------------------------------------------------ reading

class Capture:
    """What the annotation needs, read frame by frame from the scene."""

    def __init__(self, context, obj=None):
        """`obj`: the object to read (default: the Contacts panel's)."""
        scene = context.scene
        self.scene = scene
        self.armature, self.body = rig.find_body(context.active_object)
        self.object = obj if obj is not None else scene.hoikit_contacts.object
        if self.armature is None or self.body is None:
            raise ValueError("select a hoikit body")
        if self.object is None or self.object.type != 'MESH':
            raise ValueError("choose the object (a mesh) in the Contacts panel")
        self.model = models.model_of(self.armature)
        template = self.armature.get(PROP_TEMPLATE)
        if template:
            self.model = self.model.with_template(template)
        self.names = self.model.joint_names
        self.frames = list(range(scene.frame_start, scene.frame_end + 1))
        self.frame_before = scene.frame_current
        self.vertices, self.faces = mesh_arrays(self.object.data)
        self.quaternions, self.locations, self.armature_world, self.object_world = [], [], [], []

    def read(self, count):
        """Reads the next `count` frames; True when all are read."""
        global _reading
        _reading = True
        try:
            for frame in self.frames[len(self.quaternions):len(self.quaternions) + count]:
                self.scene.frame_set(frame)
                self.quaternions.append(rig.pose_quaternions(self.armature, self.names))
                self.locations.append(self.armature.pose.bones[self.names[0]].location[:])
                self.armature_world.append(np.array(self.armature.matrix_world, dtype=np.float32))
                self.object_world.append(np.array(self.object.matrix_world, dtype=np.float32))
        finally:
            _reading = False
        return len(self.quaternions) == len(self.frames)

    def restore_frame(self):
        self.scene.frame_set(self.frame_before)

    def take(self):
        hoikit = models.hoikit_package()
        render = self.scene.render
        return contact_module().take_from_world(
            model="open" if self.model.kind == "open" else (self.model.path or self.model.kind),
            poses=hoikit.rotations.quat_to_aa(np.array(self.quaternions, dtype=np.float32)),
            trans=np.array(self.locations, dtype=np.float32), armature_world=np.array(self.armature_world),
            object_vertices=self.vertices, object_faces=self.faces, object_world=np.array(self.object_world),
            framerate=render.fps / render.fps_base, betas=rig.shape_key_values(self.body, rig.SHAPE_PREFIX),
            name=f"{self.armature.name} + {self.object.name}", object_name=self.object.name)

    def options(self):
        return {"correctives": bool(rig.shape_keys_with_prefix(self.body, rig.POSE_PREFIX))}


def mesh_arrays(mesh):
    """(V, 3) vertex coordinates and (T, 3) triangles of a mesh, in the object's own axes."""
    vertices = np.empty(3 * len(mesh.vertices), dtype=np.float32)
    mesh.vertices.foreach_get("co", vertices)
    mesh.calc_loop_triangles()
    triangles = np.empty(3 * len(mesh.loop_triangles), dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", triangles)
    return vertices.reshape(-1, 3), triangles.reshape(-1, 3)


# ------------------------------------------------------------------------------ writing

def write_results(capture, result):
    """Colour attributes, per-frame lists, the report and timeline markers; on any failure
    everything this wrote is taken back."""
    scene = capture.scene
    saved = [(obj, {k: obj.get(k) for k in (PROP_REPORT, PROP_OFFSETS, PROP_INDICES, PROP_FRAME_START, PROP_OBJECT)})
             for obj in (capture.body, capture.object)]
    created, markers = [], []
    try:
        body_lists = (result.body_offsets, result.body_indices)
        object_lists = (result.object_offsets, result.object_indices)
        for obj, (offsets, indices), heat in ((capture.body, body_lists, result.body_heatmap),
                                              (capture.object, object_lists, result.object_heatmap)):
            created += set_color(obj.data, HEATMAP, contact_module().heatmap_colors(heat))
            created += set_color(obj.data, FRAME, contact_module().mask_colors(np.zeros(len(heat), bool)))
            obj[PROP_OFFSETS], obj[PROP_INDICES] = offsets.tolist(), indices.tolist()
            obj[PROP_FRAME_START] = capture.frames[0]
        capture.body[PROP_OBJECT] = capture.object.name
        capture.body[PROP_REPORT] = json.dumps(result.report())
        for name, offset in grasp_markers(result):
            markers.append(scene.timeline_markers.new(MARKER_PREFIX + name, frame=capture.frames[0] + offset))
    except BaseException:
        for marker in markers:
            scene.timeline_markers.remove(marker)
        for mesh, name in created:
            mesh.color_attributes.remove(mesh.color_attributes[name])
        for obj, props in saved:
            for key, value in props.items():
                if value is None:
                    obj.pop(key, None)
                else:
                    obj[key] = value
        raise
    for old in [m for m in scene.timeline_markers if m.name.startswith(MARKER_PREFIX) and m not in markers]:
        scene.timeline_markers.remove(old)
    _cache.clear()
    show_attribute(scene)
    update_frame_colors(scene)


def set_color(mesh, name, colors):
    """Writes (V, 4) colours into a POINT colour attribute; returns [(mesh, name)] if it was new."""
    attribute = mesh.color_attributes.get(name)
    new = attribute is None
    if new:
        attribute = mesh.color_attributes.new(name, 'FLOAT_COLOR', 'POINT')
    attribute.data.foreach_set("color", np.ascontiguousarray(colors, dtype=np.float32).ravel())
    mesh.update_tag()
    return [(mesh, name)] if new else []


def grasp_markers(result):
    named = []
    for start, end in result.grasps:
        named += [("grasp start", start), ("release", end)]
    return named


def show_attribute(scene):
    """Makes the heatmap or the current-frame attribute the one viewports and Workbench show."""
    name = HEATMAP if scene.hoikit_contacts.display == 'HEATMAP' else FRAME
    for obj in scene.objects:
        attribute = obj.data.color_attributes.get(name) if obj.type == 'MESH' else None
        if attribute is not None and PROP_OFFSETS in obj:
            obj.data.color_attributes.active_color = attribute
            obj.data.color_attributes.render_color_index = obj.data.color_attributes.active_color_index


# Per object name: (frame start, offsets, indices) as numpy, read from the custom properties once.
_cache = {}
# Set while frames are being read, so scrubbing colours are not rewritten for every frame read.
_reading = False


def contact_lists(obj):
    if obj.name not in _cache:
        _cache[obj.name] = (int(obj[PROP_FRAME_START]), np.asarray(obj[PROP_OFFSETS], dtype=np.int64),
                            np.asarray(obj[PROP_INDICES], dtype=np.int64))
    return _cache[obj.name]


@bpy.app.handlers.persistent
def frame_changed(scene, _depsgraph=None):
    if not _reading:
        update_frame_colors(scene)


@bpy.app.handlers.persistent
def forget_lists(*_args):
    """After loading a file, undo or redo the stored lists may be other ones."""
    _cache.clear()


HANDLERS = (("frame_change_post", frame_changed), ("load_post", forget_lists), ("undo_post", forget_lists),
            ("redo_post", forget_lists))


def update_frame_colors(scene):
    """Writes the stored contact of the current frame into each object's FRAME attribute."""
    for obj in scene.objects:
        if obj.type != 'MESH' or PROP_OFFSETS not in obj or FRAME not in obj.data.color_attributes:
            continue
        start, offsets, indices = contact_lists(obj)
        f = scene.frame_current - start
        mask = np.zeros(len(obj.data.vertices), dtype=bool)
        if 0 <= f < len(offsets) - 1:
            mask[indices[offsets[f]:offsets[f + 1]]] = True
        obj.data.color_attributes[FRAME].data.foreach_set("color", contact_module().mask_colors(mask).ravel())
        obj.data.update_tag()


# ---------------------------------------------------------------------------- operators

class HOIKIT_OT_compute_contacts(bpy.types.Operator):
    """Annotate contact between the active hoikit body and the chosen object over the scene's
    frame range (GRAB: 4.5 mm proximity, intersection rings), with the interaction metrics.
    Results: heatmap and current-frame colour attributes, grasp timeline markers, the panel"""
    bl_idname = "hoikit.compute_contacts"
    bl_label = "Compute contacts"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        armature, mesh_obj = rig.find_body(context.active_object)
        return armature is not None and mesh_obj is not None and context.scene.hoikit_contacts.object is not None

    def execute(self, context):
        """Blocking: headless, or when called without invoke."""
        try:
            capture = Capture(context)
            try:
                capture.read(len(capture.frames))
            finally:
                capture.restore_frame()
            result = contact_module().annotate(capture.take(), model=capture.model, **capture.options())
        except ERRORS as err:
            self.report({'ERROR'}, f"Could not compute contacts: {err}")
            return {'CANCELLED'}
        return self.finish(capture, result)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        try:
            self.capture = Capture(context)
        except ERRORS as err:
            self.report({'ERROR'}, f"Could not compute contacts: {err}")
            return {'CANCELLED'}
        return start_modal_job(self, context, 2 * len(self.capture.frames), TIMER_SECONDS)

    def modal(self, context, event):
        if event.type == 'ESC':
            if self.job is not None:
                self.job.cancel()
            self.stop(context)
            self.report({'WARNING'}, "Contacts cancelled; nothing was changed")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        try:
            return self.step(context)
        except ERRORS as err:
            self.stop(context)
            self.report({'ERROR'}, f"Could not compute contacts: {err}")
            return {'CANCELLED'}
        except Exception as err:  # a bug: still end the modal state cleanly
            self.stop(context)
            return report_failure(self, "Could not compute contacts", err)

    def step(self, context):
        capture, n = self.capture, len(self.capture.frames)
        if self.job is None:
            done = capture.read(FRAMES_PER_TICK)
            self.show_progress(context, "Reading frames", len(capture.quaternions))
            if done:
                capture.restore_frame()
                self.job = contact_module().start(capture.take(), model=capture.model, **capture.options())
            return {'RUNNING_MODAL'}
        frames_done, _ = self.job.progress()
        self.show_progress(context, "Annotating", n + frames_done)
        if not self.job.finished():
            return {'RUNNING_MODAL'}
        result = self.job.result()
        self.stop(context)
        return self.finish(capture, result)

    def show_progress(self, context, what, steps):
        """`steps` of 2 × frames: reading, then annotating."""
        n = len(self.capture.frames)
        context.window_manager.progress_update(steps)
        if context.workspace is not None:
            context.workspace.status_text_set(f"hoikit contacts: {what} {steps % n or n}/{n} (Esc cancels)")

    def stop(self, context):
        end_modal_job(self, context)

    def finish(self, capture, result):
        try:
            write_results(capture, result)
        except Exception as err:  # taken back by write_results
            return report_failure(self, "Could not store the contacts", err)
        for warning in result.warnings:
            self.report({'WARNING'}, warning)
        self.report({'INFO'}, f"Contacts over {result.num_frames} frames: {int(result.contact_frames.sum())} contact "
                              f"frames, {len(result.grasps)} grasps")
        return {'FINISHED'}


class HOIKIT_OT_export_contacts(bpy.types.Operator, ExportHelper):
    """Write the active body's contact report: JSON (settings, grasps, metrics, per-frame series)
    or CSV (one row per frame)"""
    bl_idname = "hoikit.export_contacts"
    bl_label = "Export contacts"
    filename_ext = ".json"

    filter_glob: StringProperty(default="*.json;*.csv", options={'HIDDEN'})
    format: EnumProperty(name="Format", items=(('JSON', "JSON", "The whole report"),
                                               ('CSV', "CSV", "One row per frame")), default='JSON')

    @classmethod
    def poll(cls, context):
        return stored_report(context) is not None

    def check(self, context):
        self.filename_ext = ".csv" if self.format == 'CSV' else ".json"
        return super().check(context)

    def execute(self, context):
        report = stored_report(context)
        try:
            if self.format == 'CSV':
                contact_module().write_report_csv(report, self.filepath)
            else:
                with open(self.filepath, "w") as fh:
                    json.dump(report, fh, indent=1)
        except OSError as err:
            self.report({'ERROR'}, f"Could not write {self.filepath}: {err}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Wrote {self.filepath}")
        return {'FINISHED'}


def stored_report(context):
    _, mesh_obj = rig.find_body(context.active_object)
    text = mesh_obj.get(PROP_REPORT) if mesh_obj is not None else None
    return json.loads(text) if text else None


# ------------------------------------------------------------------------------- panel

METRIC_LINES = (
    ("penetration_depth_max_m", "Penetration max", 1000, "mm"),
    ("penetration_depth_mean_m", "Penetration mean", 1000, "mm"),
    ("penetration_depth_median_m", "Penetration median", 1000, "mm"),
    ("penetration_volume_max_cm3", "Penetration volume max", 1, "cm³"),
    ("foot_sliding", "Foot sliding", 100, "% of frames"),
    ("contact_ratio", "Contact ratio", 1, ""),
    ("contact_consistency_m", "Contact consistency", 1000, "mm"),
)


class HOIKIT_PT_contacts(bpy.types.Panel):
    bl_label = "Contacts"
    bl_idname = "HOIKIT_PT_contacts"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "hoikit"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.hoikit_contacts
        layout.prop(settings, "object")
        layout.operator("hoikit.compute_contacts", icon='SNAP_FACE')
        report = stored_report(context)
        if report is None:
            return
        box = layout.box()
        start = context.scene.frame_start
        box.label(text=f"{report['contact_frame_count']} contact frames of {report['frames']}")
        for grasp in report["grasps"][:5]:
            box.label(text=f"Grasp {grasp['start'] + start} – release {grasp['end'] + start}")
        for key, label, scale, unit in METRIC_LINES:
            value = report["metrics"].get(key)
            if value is not None:
                box.label(text=f"{label}: {value * scale:.2f} {unit}".strip())
        if report["warnings"]:
            box.label(text=f"{len(report['warnings'])} warnings (see the export)", icon='ERROR')
        layout.prop(settings, "display", expand=True)
        row = layout.row(align=True)
        row.operator("hoikit.export_contacts", text="JSON").format = 'JSON'
        row.operator("hoikit.export_contacts", text="CSV").format = 'CSV'


CLASSES = (ContactSettings, HOIKIT_OT_compute_contacts, HOIKIT_OT_export_contacts, HOIKIT_PT_contacts)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.hoikit_contacts = PointerProperty(type=ContactSettings)
    for name, handler in HANDLERS:
        getattr(bpy.app.handlers, name).append(handler)


def unregister():
    for name, handler in HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if handler in handlers:
            handlers.remove(handler)
    del bpy.types.Scene.hoikit_contacts
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
