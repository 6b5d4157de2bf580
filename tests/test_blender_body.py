"""The Blender body: armature-deformed mesh vs. the Rust LBS, model checks, errors, undo, keys."""
import numpy as np
import pytest

from bpy_support import (  # noqa: F401  (fixtures)
    DEV_ADDON, add_body, addon, datablock_counts, evaluated_vertices, model_to_blender,
    pose_armature, preferences, scene, set_shape_values,
)

bpy = pytest.importorskip("bpy")

POSES_PER_CASE = 3
POSE_SCALE = 0.35  # radians per axis: clearly bent joints, no self-crossing needed
TOLERANCE_M = {False: 0.5e-3, True: 1e-3}


def body_model(which, test_body_path):
    import hoikit

    if which == "open":
        return hoikit.open_body(), {}
    return hoikit.load_model(str(test_body_path)), {"source": 'SMPLX', "filepath": str(test_body_path)}


@pytest.mark.parametrize("correctives", [False, True], ids=["lbs", "correctives"])
@pytest.mark.parametrize("which", ["test", "open"])
def test_deformed_mesh_matches_rust(scene, which, correctives, request):
    test_body_path = request.getfixturevalue("test_body_path") if which == "test" else None
    model, options = body_model(which, test_body_path)
    armature, mesh_obj = add_body(correctives=correctives, **options)
    rng = np.random.default_rng(7)
    betas = rng.normal(scale=1.0, size=min(10, model.num_betas)).astype(np.float32)
    if len(betas):
        set_shape_values(mesh_obj, "Shape", betas)
        bpy.ops.hoikit.set_shape()
    errors = []
    for _ in range(POSES_PER_CASE):
        pose = rng.normal(scale=POSE_SCALE, size=(model.num_joints, 3)).astype(np.float32)
        pose_armature(armature, model.joint_names, pose)
        if correctives and model.num_pose_correctives:
            bpy.ops.hoikit.update_correctives()
        verts, _ = model.forward(pose, betas=betas if len(betas) else None, correctives=correctives)
        errors.append(np.abs(evaluated_vertices(mesh_obj) - model_to_blender(verts)).max())
    print(f"{which} correctives={correctives}: max |Blender - Rust| = {max(errors) * 1e3:.4f} mm")
    assert max(errors) < TOLERANCE_M[correctives]


def test_set_shape_moves_rest_joints_and_keeps_pose(scene, test_body_path):
    import hoikit

    model = hoikit.load_model(str(test_body_path))
    armature, mesh_obj = add_body(source='SMPLX', filepath=str(test_body_path))
    pose = np.full((model.num_joints, 3), 0.2, dtype=np.float32)
    pose_armature(armature, model.joint_names, pose)
    before = [tuple(b.rotation_quaternion) for b in armature.pose.bones]
    betas = np.linspace(-2, 2, 10, dtype=np.float32)
    set_shape_values(mesh_obj, "Shape", betas)
    bpy.ops.hoikit.set_shape()
    heads = np.array([armature.data.bones[name].head_local for name in model.joint_names])
    np.testing.assert_allclose(heads, model_to_blender(model.joints_rest(betas)), atol=1e-5)
    assert [tuple(b.rotation_quaternion) for b in armature.pose.bones] == before
    assert armature.mode == 'OBJECT'


def test_rig_convention(scene):
    import hoikit

    model = hoikit.open_body()
    armature, mesh_obj = add_body()
    bones = armature.data.bones
    assert sorted(b.name for b in bones) == sorted(model.joint_names)
    for name, parent in zip(model.joint_names, model.parents.tolist()):
        expected = None if parent < 0 else model.joint_names[parent]
        assert (bones[name].parent.name if bones[name].parent else None) == expected
        direction = np.array(bones[name].tail_local) - np.array(bones[name].head_local)
        assert direction[:2] == pytest.approx([0, 0]) and direction[2] > 0
    assert {b.rotation_mode for b in armature.pose.bones} == {'QUATERNION'}
    modifier = mesh_obj.modifiers["Armature"]
    assert modifier.object == armature and not modifier.use_deform_preserve_volume
    assert all(p.use_smooth for p in mesh_obj.data.polygons)
    assert armature["hoikit_kind"] == mesh_obj["hoikit_kind"] == "open"


def test_shape_key_layout(scene, test_body_path):
    import hoikit

    model = hoikit.load_model(str(test_body_path))
    _, mesh_obj = add_body(source='SMPLX', filepath=str(test_body_path), correctives=True)
    keys = mesh_obj.data.shape_keys.key_blocks
    names = [k.name for k in keys]
    assert names[0] == "Basis"
    assert sum(n.startswith("Shape") for n in names) == min(10, model.num_betas)
    assert sum(n.startswith("Exp") for n in names) == min(10, model.num_expression)
    assert sum(n.startswith("Pose") for n in names) == model.num_pose_correctives
    assert (keys["Shape000"].slider_min, keys["Shape000"].slider_max) == (-5, 5)
    assert (keys["Pose000"].slider_min, keys["Pose000"].slider_max) == (-10, 10)
    assert mesh_obj["hoikit_path"] == str(test_body_path)


def test_open_body_is_fully_weighted_and_human_sized(scene):
    _, mesh_obj = add_body()
    vertices = mesh_obj.data.vertices
    sums = np.zeros(len(vertices))
    counts = np.zeros(len(vertices), dtype=int)
    for v in vertices:
        counts[v.index] = len(v.groups)
        sums[v.index] = sum(g.weight for g in v.groups)
    assert counts.min() >= 1
    np.testing.assert_allclose(sums, 1.0, atol=1e-4)
    z = np.array([v.co.z for v in vertices])
    assert 1.5 <= z.max() - z.min() <= 2.0


def test_bad_smplx_file_reports_error_and_leaves_scene_unchanged(scene, preferences, tmp_path):
    (tmp_path / "SMPLX_NEUTRAL.npz").write_bytes(b"this is not an npz file")
    preferences.smplx_dir = str(tmp_path)
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="SMPLX_NEUTRAL.npz"):
        bpy.ops.hoikit.add_body(source='SMPLX', gender='NEUTRAL')
    assert datablock_counts() == before


def test_missing_smplx_file_reports_error(scene, preferences, tmp_path):
    preferences.smplx_dir = str(tmp_path)
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="SMPLX_FEMALE.npz"):
        bpy.ops.hoikit.add_body(source='SMPLX', gender='FEMALE')
    assert datablock_counts() == before


def test_smplx_file_found_in_smplx_subfolder(scene, preferences, tmp_path, test_body_path):
    (tmp_path / "smplx").mkdir()
    (tmp_path / "smplx" / "SMPLX_MALE.npz").symlink_to(test_body_path)
    preferences.smplx_dir = str(tmp_path)
    armature, _ = add_body(source='SMPLX', gender='MALE')
    assert armature["hoikit_gender"] == 'MALE'
    assert armature["hoikit_path"].endswith("SMPLX_MALE.npz")


def test_failure_while_building_rolls_back(addon, scene, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(addon.rig, "add_blend_shapes", broken)
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="simulated failure"):
        bpy.ops.hoikit.add_body()
    assert datablock_counts() == before
    assert bpy.context.mode == 'OBJECT'


def test_undo_removes_the_body(scene):
    bpy.ops.ed.undo_push(message="before add_body")
    before = datablock_counts()
    bpy.ops.hoikit.add_body('EXEC_DEFAULT', True)  # True: push an undo step, as the UI does
    assert len(bpy.data.objects) == before["objects"] + 2
    bpy.ops.ed.undo()
    assert datablock_counts() == before


def test_operators_need_a_body(scene):
    assert not bpy.ops.hoikit.set_shape.poll()
    assert not bpy.ops.hoikit.update_correctives.poll()
    add_body()
    assert bpy.ops.hoikit.set_shape.poll()


def test_update_correctives_without_pose_keys_warns(scene, capsys):
    add_body(correctives=False)
    assert bpy.ops.hoikit.update_correctives() == {'CANCELLED'}
    assert "no Pose### keys" in capsys.readouterr().out


def test_registration(addon):
    assert DEV_ADDON in bpy.context.preferences.addons
    assert hasattr(bpy.types, "HOIKIT_PT_body")
    for op in ("add_body", "set_shape", "update_correctives"):
        assert hasattr(bpy.ops.hoikit, op)


def test_keyframe_helper_on_plain_armature(addon, scene):
    keyframes = addon.keyframes
    data = bpy.data.armatures.new("Plain")
    armature = bpy.data.objects.new("Plain", data)
    scene.collection.objects.link(armature)
    bpy.context.view_layer.objects.active = armature
    bpy.ops.object.mode_set(mode='EDIT')
    for name, z in (("a", 0.0), ("b", 1.0)):
        bone = data.edit_bones.new(name)
        bone.head, bone.tail = (0, 0, z), (0, 0, z + 0.5)
    bpy.ops.object.mode_set(mode='OBJECT')
    for bone in armature.pose.bones:
        bone.rotation_mode = 'QUATERNION'
    frames = np.array([1, 11, 21], dtype=np.float32)
    quats = np.zeros((3, 2, 4), dtype=np.float32)
    quats[..., 0] = 1.0
    quats[:, 1, 0] = [1.0, 0.0, 1.0]  # bone b: w goes 1 → 0 → 1
    locations = np.zeros((3, 1, 3), dtype=np.float32)
    locations[:, 0, 2] = [0.0, 2.0, 4.0]
    keyframes.key_bone_rotations(armature, frames, ["a", "b"], quats)
    action = keyframes.key_bone_locations(armature, frames, ["a"], locations)
    fcurves = fcurves_of(action, armature)
    assert len(fcurves) == 2 * 4 + 3
    assert all(len(fc.keyframe_points) == 3 for fc in fcurves)
    assert {kp.interpolation for fc in fcurves for kp in fc.keyframe_points} == {'LINEAR'}
    assert all(fc.data_path.startswith(f'pose.bones["{fc.group.name}"]') for fc in fcurves)
    scene.frame_set(6)
    assert armature.pose.bones["b"].rotation_quaternion[0] == pytest.approx(0.5)
    assert armature.pose.bones["a"].location[2] == pytest.approx(1.0)
    # Writing again replaces the keys instead of adding to them.
    keyframes.key_bone_rotations(armature, frames[:2], ["a", "b"], quats[:2])
    counts = {(fc.data_path, fc.array_index): len(fc.keyframe_points) for fc in fcurves_of(action, armature)}
    assert counts[('pose.bones["b"].rotation_quaternion', 0)] == 2
    assert counts[('pose.bones["a"].location', 2)] == 3


def test_keyframe_helper_shape_keys(addon, scene, test_body_path):
    keyframes = addon.keyframes
    _, mesh_obj = add_body(source='SMPLX', filepath=str(test_body_path), num_betas=2, num_expressions=0)
    values = np.array([[0.0, 1.0], [2.0, -1.0]], dtype=np.float32)
    keyframes.key_shape_keys(mesh_obj, [1, 3], ["Shape000", "Shape001"], values)
    scene.frame_set(2)
    keys = mesh_obj.data.shape_keys.key_blocks
    assert (keys["Shape000"].value, keys["Shape001"].value) == pytest.approx((1.0, 0.0))


def fcurves_of(action, id_data):
    if hasattr(action, "layers") and action.layers:  # slotted actions (4.4+)
        return list(action.layers[0].strips[0].channelbag(id_data.animation_data.action_slot).fcurves)
    return list(action.fcurves)
