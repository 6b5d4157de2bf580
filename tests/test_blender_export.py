"""Exports read back by Blender (issue 14): hoikit's own GLB (Rust) re-imported by Blender's glTF
importer; the File > Export presets (FBX for Unity and Unreal, glTF, USD) of a keyed hoikit scene
re-imported by Blender's importers. Each round trip must give the joints' world positions of the
original within 0.1 mm at every checked frame."""
import numpy as np
import pytest

from bpy_support import add_body, addon, scene  # noqa: F401  (fixtures)

bpy = pytest.importorskip("bpy")

BLENDER_AXES = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)  # model → Blender
TOLERANCE_M = 1e-4


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    from hoikit import contact, synthetic

    path = tmp_path_factory.mktemp("export") / "carry.npz"
    contact.write_take(path, **synthetic.pick_and_carry(carry_s=0.4))
    return path


def heads(armature, names):
    m = np.array(armature.matrix_world)
    return np.array([(m @ np.append(np.array(armature.pose.bones[n].head), 1.0))[:3] for n in names])


def test_hoikits_glb_reimported_by_blender_keeps_every_joint(addon, scene, take, tmp_path):
    import hoikit
    from hoikit import contact, export

    t = contact.read_take(take)
    path = export.export(take, tmp_path / "carry.glb")
    scene.render.fps = int(t.framerate)
    bpy.ops.import_scene.gltf(filepath=str(path))
    armature = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    model = hoikit.open_body()
    _, joints = model.forward(t.poses, transl=t.trans)
    first = int(armature.animation_data.action.frame_range[0])
    for f in range(0, t.num_frames, 7):
        scene.frame_set(first + f)
        assert np.abs(heads(armature, model.joint_names) - joints[f] @ BLENDER_AXES.T).max() < TOLERANCE_M, f


def keyed_scene(addon, scene, take):
    """The take on the open body in Blender: every joint keyed, the box keyed."""
    from hoikit import animation, contact

    t = contact.read_take(take)
    armature, body = add_body()
    names = armature.data.bones.keys()
    model_names = [n for n in names]
    scene.render.fps, scene.render.fps_base = int(t.framerate), 1.0
    frames = np.arange(t.num_frames) + 1
    scene.frame_start, scene.frame_end = 1, t.num_frames
    armature.animation_data_create().action = bpy.data.actions.new("carry")
    from hoikit import open_body

    joint_names = open_body().joint_names
    addon.keyframes.key_bone_rotations(armature, frames, joint_names, animation.key_quaternions_from_aa(t.poses))
    addon.keyframes.key_bone_locations(armature, frames, joint_names[:1], t.trans[:, None])
    box = addon.import_scene.create_rigid_mesh(scene.collection, "box", t.object_vertices, t.object_faces)
    rotations = BLENDER_AXES @ t.object_rotations
    addon.import_scene.key_object_motion(box, frames, animation.key_quaternions_from_matrices(rotations[:, None])[:, 0],
                                         t.object_translations @ BLENDER_AXES.T)
    assert set(joint_names) <= set(model_names)
    return armature, joint_names, frames


def clear_objects():
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)


IMPORTERS = {
    'FBX_UNITY': lambda path: bpy.ops.import_scene.fbx(filepath=path),
    'FBX_UNREAL': lambda path: bpy.ops.import_scene.fbx(filepath=path),
    'GLB': lambda path: bpy.ops.import_scene.gltf(filepath=path),
    'USD': lambda path: bpy.ops.wm.usd_import(filepath=path),
}


@pytest.mark.parametrize("preset", list(IMPORTERS))
def test_export_presets_round_trip_through_blender(addon, scene, take, tmp_path, preset):
    armature, names, frames = keyed_scene(addon, scene, take)
    checked = frames[::9]
    want = {}
    for f in checked:
        scene.frame_set(int(f))
        want[int(f)] = heads(armature, names)
    path = tmp_path / f"scene{addon.exporting.PRESETS[preset][0]}"
    bpy.ops.object.select_all(action='DESELECT')
    assert bpy.ops.hoikit.export_scene(filepath=str(path), preset=preset) == {'FINISHED'}
    assert path.is_file() and not list(tmp_path.glob(".*part*"))
    clear_objects()
    IMPORTERS[preset](str(path))
    imported = next(o for o in bpy.data.objects if o.type == 'ARMATURE')
    action = imported.animation_data.action
    offset = int(round(action.frame_range[0])) - int(frames[0])
    for f in checked:
        scene.frame_set(int(f) + offset)
        got = heads(imported, names)
        assert np.abs(got - want[int(f)]).max() < TOLERANCE_M, (preset, int(f), np.abs(got - want[int(f)]).max())


def test_export_to_an_unwritable_folder_is_refused(addon, scene, take, tmp_path):
    keyed_scene(addon, scene, take)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RuntimeError, match="not a writable folder"):
        bpy.ops.hoikit.export_scene(filepath=str(blocker / "x.fbx"), preset='FBX_UNITY')
    clear_objects()
    with pytest.raises(RuntimeError, match="nothing to export"):
        bpy.ops.hoikit.export_scene(filepath=str(tmp_path / "x.fbx"), preset='FBX_UNITY')
    assert not (tmp_path / "x.fbx").exists()
