"""The View3D sidebar panel (tab "hoikit")."""
import bpy

from . import models, rig


class HOIKIT_PT_body(bpy.types.Panel):
    bl_label = "Body"
    bl_idname = "HOIKIT_PT_body"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "hoikit"

    def draw(self, context):
        layout = self.layout
        row = layout.row(align=True)
        row.operator("hoikit.add_body", text="Open body", icon='ARMATURE_DATA').source = 'OPEN'
        row.operator("hoikit.add_body", text="SMPL-X", icon='ARMATURE_DATA').source = 'SMPLX'
        armature, mesh_obj = rig.find_body(context.active_object)
        if armature is None or mesh_obj is None:
            layout.label(text="Select a hoikit body to edit it")
            return
        draw_body_info(layout.box(), armature, mesh_obj)
        col = layout.column(align=True)
        col.operator("hoikit.set_shape", icon='MOD_ARMATURE')
        col.operator("hoikit.update_correctives", icon='SHAPEKEY_DATA')


def draw_body_info(layout, armature, mesh_obj):
    kind = armature.get(models.PROP_KIND, "?")
    gender = armature.get(models.PROP_GENDER)
    layout.label(text=f"{armature.name}: {kind}" + (f" ({gender.lower()})" if gender else ""))
    path = armature.get(models.PROP_PATH, "")
    if path:
        layout.label(text=bpy.path.basename(path), icon='FILE')
    layout.label(text=f"{len(mesh_obj.data.vertices)} vertices, {len(armature.data.bones)} bones")
    counts = [f"{len(rig.shape_keys_with_prefix(mesh_obj, prefix))} {prefix}"
              for prefix in (rig.SHAPE_PREFIX, rig.EXPRESSION_PREFIX, rig.POSE_PREFIX)]
    layout.label(text="Keys: " + ", ".join(counts))


def register():
    bpy.utils.register_class(HOIKIT_PT_body)


def unregister():
    bpy.utils.unregister_class(HOIKIT_PT_body)
