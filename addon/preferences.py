"""Add-on preferences: where the user keeps licensed model files and checkpoints."""
import bpy
from bpy.props import StringProperty

ADDON_PACKAGE = __package__

CHECKPOINT_FILES = (
    "GRIP: cnet.pt, rnet.pt, anet.pt (snapshots/); verts_ids_0512.npy, rhand_smplx_ids.npy, lhand_smplx_ids.npy (consts/)",
    "GrabNet: coarsenet.pt, refinenet.pt, bps.npz (and MANO_RIGHT in the MANO folder)",
    "GOAL: gnet.pt, mnet.pt (snapshots/); verts_ids_0512.npy, rhand_smplx_ids.npy (consts/)",
)


class HoikitPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_PACKAGE

    smplx_dir: StringProperty(
        name="SMPL-X folder",
        description="Folder holding SMPLX_NEUTRAL/MALE/FEMALE.npz (directly or in smplx/)",
        subtype='DIR_PATH',
    )
    mano_dir: StringProperty(
        name="MANO folder",
        description="Folder holding MANO_RIGHT/MANO_LEFT model files",
        subtype='DIR_PATH',
    )
    checkpoints_dir: StringProperty(
        name="Checkpoints folder",
        description="Folder holding GrabNet, GOAL and GRIP network checkpoints",
        subtype='DIR_PATH',
    )

    def draw(self, context):
        layout = self.layout
        layout.label(text="Model files are licensed separately and never shipped with hoikit.")
        box = layout.box()
        box.prop(self, "smplx_dir")
        box.label(text="Expects SMPLX_NEUTRAL.npz, SMPLX_MALE.npz, SMPLX_FEMALE.npz here or in smplx/")
        box = layout.box()
        box.prop(self, "mano_dir")
        box.label(text="Expects MANO_RIGHT and MANO_LEFT model files (for hand features)")
        box = layout.box()
        box.prop(self, "checkpoints_dir")
        box.label(text="For the neural features; `hoikit checkpoints DIR` says which are verified:")
        for line in CHECKPOINT_FILES:
            box.label(text=line)


def get_preferences(context=None):
    context = context or bpy.context
    return context.preferences.addons[ADDON_PACKAGE].preferences


def register():
    bpy.utils.register_class(HoikitPreferences)


def unregister():
    bpy.utils.unregister_class(HoikitPreferences)
