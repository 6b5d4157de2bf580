"""File > Export > hoikit: presets of Blender's own exporters for hoikit scenes.

FBX for Unity and for Unreal bake every frame of the active actions with no key simplification
and no leaf bones; glTF (GLB) samples every frame with all influences; USD exports the animation
(off in Blender's default). Without a selection the hoikit bodies (armature and mesh) and the
meshes beside them are exported; with one, the selection. The scene's frame rate is the file's.
A failed export reports the reason and leaves no file behind.
"""
import os

import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from . import rig
from .operators import report_failure

FBX_COMMON = dict(add_leaf_bones=False, bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                  bake_anim_simplify_factor=0.0, bake_anim_force_startend_keying=True, apply_scale_options='FBX_SCALE_ALL',
                  use_armature_deform_only=True, object_types={'ARMATURE', 'MESH'})
PRESETS = {
    'FBX_UNITY': (".fbx", "FBX (Unity)", lambda path: bpy.ops.export_scene.fbx(
        filepath=path, use_selection=True, axis_forward='-Z', axis_up='Y', **FBX_COMMON)),
    'FBX_UNREAL': (".fbx", "FBX (Unreal)", lambda path: bpy.ops.export_scene.fbx(
        filepath=path, use_selection=True, axis_forward='-Y', axis_up='Z', **FBX_COMMON)),
    'GLB': (".glb", "glTF binary", lambda path: bpy.ops.export_scene.gltf(
        filepath=path, use_selection=True, export_format='GLB', export_force_sampling=True, export_frame_step=1,
        export_all_influences=True, export_def_bones=True, export_leaf_bone=False, export_yup=True)),
    'USD': (".usdc", "USD", lambda path: bpy.ops.wm.usd_export(
        filepath=path, selected_objects_only=True, export_animation=True, export_armatures=True,
        export_shapekeys=True)),
}
# What each preset sets, as its tooltip and in the guide's picture of the options
PRESET_HELP = {
    'FBX_UNITY': "Y up, -Z forward, every frame baked, no key reduction, no leaf bones",
    'FBX_UNREAL': "Z up, -Y forward, every frame baked, no key reduction, no leaf bones",
    'GLB': "every frame sampled, all skin influences, deforming bones only, Y up",
    'USD': ".usdc with the animation, armatures and shape keys",
}
PRESET_ITEMS = tuple((key, label, PRESET_HELP[key]) for key, (_, label, _) in PRESETS.items())


def export_objects(context):
    """The selection, else every hoikit body (armature and mesh) and the other meshes."""
    if context.selected_objects:
        return list(context.selected_objects)
    chosen = []
    for obj in context.scene.objects:
        armature, body = rig.find_body(obj)
        if armature is not None:
            chosen += [o for o in (armature, body) if o is not None and o not in chosen]
        elif obj.type == 'MESH' and obj not in chosen:
            chosen.append(obj)
    return chosen


def run_preset(context, preset, path):
    """Exports `export_objects` with `preset` to `path` (through a temporary name, renamed when
    the exporter finished); the selection and active object are restored."""
    suffix, _, call = PRESETS[preset]
    objects = export_objects(context)
    if not objects:
        raise ValueError("nothing to export: the scene has no hoikit body or mesh")
    selected, active = list(context.selected_objects), context.view_layer.objects.active
    tmp = os.path.join(os.path.dirname(path), f".{os.path.basename(path)}.part{suffix}")
    try:
        for obj in context.scene.objects:
            obj.select_set(obj in objects)
        context.view_layer.objects.active = objects[0]
        call(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
        for obj in context.scene.objects:
            obj.select_set(obj in selected)
        context.view_layer.objects.active = active
    return objects


class HOIKIT_OT_export_scene(bpy.types.Operator, ExportHelper):
    """Export the hoikit scene (or the selection) with an engine preset: every frame baked, no key simplification"""
    bl_idname = "hoikit.export_scene"
    bl_label = "Export hoikit scene"
    bl_options = {'REGISTER'}
    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx;*.glb;*.usdc;*.usd", options={'HIDDEN'})
    preset: EnumProperty(name="Preset", items=PRESET_ITEMS, default='FBX_UNITY')

    def check(self, context):
        self.filename_ext = PRESETS[self.preset][0]
        return super().check(context)

    def execute(self, context):
        path = bpy.path.ensure_ext(self.filepath, PRESETS[self.preset][0])
        folder = os.path.dirname(path) or "."
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            self.report({'ERROR'}, f"{folder}: not a writable folder")
            return {'CANCELLED'}
        try:
            objects = run_preset(context, self.preset, path)
        except (ValueError, OSError) as err:
            self.report({'ERROR'}, f"Export to {path}: {err}")
            return {'CANCELLED'}
        except Exception as err:
            return report_failure(self, "Export failed", err)
        self.report({'INFO'}, f"Exported {len(objects)} objects ({PRESETS[self.preset][1]}) to {path}")
        return {'FINISHED'}


def menu_export(self, context):
    for key, (_, label, _) in PRESETS.items():
        self.layout.operator(HOIKIT_OT_export_scene.bl_idname, text=f"hoikit: {label}").preset = key


def register():
    bpy.utils.register_class(HOIKIT_OT_export_scene)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
    bpy.utils.unregister_class(HOIKIT_OT_export_scene)
