"""File > Import operators: C3D markers, AMASS / SMPL-X motion, GRAB sequences, BVH.

Playback is checked against references computed here with numpy (quaternion slerp from its
published formula, linear interpolation), never with the add-on's own helpers.
"""
import numpy as np
import pytest

from bpy_support import (  # noqa: F401  (fixtures)
    addon, datablock_counts, evaluated_vertices, model_to_blender, preferences, scene,
)

bpy = pytest.importorskip("bpy")

CMU_C3D = "c3d/cmu_02_05.c3d"
SAMPLE02_C3D = "c3d/c3dorg_sample02_pc_real.c3d"
NEXGEN_C3D = "c3d/c3dorg_nexgen_plugingait_metres.c3d"
CMU_BVH = "bvh/cmu_01_01.bvh"
MAKEHUMAN_BVH = "bvh/makehuman_default163_pose.bvh"
CMU_BVH_SCALE = 0.056444  # CMU skeleton units → metres
ROTATION_TOLERANCE = 1e-4  # rad
POSITION_TOLERANCE = 1e-5  # m (or scaled file units)


# ------------------------------------------------------------------------------- helpers

def fcurves(obj):
    """The F-curves of an object's action (slotted actions from 4.4, the plain list before)."""
    animation_data = obj.animation_data
    action = animation_data.action
    if hasattr(action, "layers") and action.layers:
        return list(action.layers[0].strips[0].channelbag(animation_data.action_slot).fcurves)
    return list(action.fcurves)


def key_frames(obj, data_path, index=0):
    curve = next(fc for fc in fcurves(obj) if fc.data_path == data_path and fc.array_index == index)
    frames = np.empty(2 * len(curve.keyframe_points), dtype=np.float32)
    curve.keyframe_points.foreach_get("co", frames)
    return frames[0::2]


def world_heads(obj, names):
    """(B, 3) world positions of pose-bone heads at the current frame."""
    matrix = np.asarray(obj.matrix_world, dtype=np.float64)
    heads = np.array([obj.pose.bones[name].head[:] for name in names], dtype=np.float64)
    return heads @ matrix[:3, :3].T + matrix[:3, 3]


def set_time(scene, frame):
    """Go to a fractional frame."""
    whole = int(np.floor(frame))
    scene.frame_set(whole, subframe=float(frame - whole))


def imported(operator, path, **options):
    assert operator(filepath=str(path), **options) == {'FINISHED'}
    return bpy.context.active_object


# ------------------------------------------------------------------------------- C3D

def test_c3d_markers_in_metres(scene, data_dir):
    import hoikit.c3d

    c3d = hoikit.c3d.read_c3d(data_dir / CMU_C3D)
    obj = imported(bpy.ops.hoikit.import_c3d, data_dir / CMU_C3D)
    assert obj.type == 'ARMATURE' and len(obj.data.bones) == 41
    assert [b.name for b in obj.data.bones] == c3d.labels
    assert obj.data.show_names
    assert obj.pose.bones["RBWT"]["hoikit_subject"] == "TakeoMonday"
    assert obj["hoikit_source_rate"] == 120.0
    assert (scene.render.fps, scene.render.fps_base) == (120, 1.0)
    assert (scene.frame_start, scene.frame_end) == (1, c3d.num_frames)
    for index in (0, 917, c3d.num_frames - 1):
        scene.frame_set(1 + index)
        expected = c3d.points(index, index + 1)[0].astype(np.float64) * 1e-3
        seen = ~np.isnan(expected[:, 0])
        np.testing.assert_allclose(world_heads(obj, c3d.labels)[seen], expected[seen], atol=POSITION_TOLERANCE)
    scene.frame_set(1)
    np.testing.assert_allclose(world_heads(obj, ["RBWT"])[0], [-0.158742, 0.532915, 0.999431], atol=1e-6)
    assert tuple(obj.pose.bones["RSHN"].scale) == (0, 0, 0)  # missing in the file's frames 0-2
    scene.frame_set(4)
    assert tuple(obj.pose.bones["RSHN"].scale) == (1, 1, 1)


def test_c3d_missing_samples_are_hidden_not_zero(scene, data_dir):
    import hoikit.c3d

    c3d = hoikit.c3d.read_c3d(data_dir / SAMPLE02_C3D)
    valid = ~np.isnan(c3d.points()[..., 0])
    marker = c3d.labels[0]  # RFT1: missing in frames 0-9 and 71-88 of the file
    missing = np.flatnonzero(~valid[:, 0])
    assert 0 in missing and 50 not in missing
    obj = imported(bpy.ops.hoikit.import_c3d, data_dir / SAMPLE02_C3D)
    location_frames = key_frames(obj, f'pose.bones["{marker}"].location')
    np.testing.assert_array_equal(location_frames, 1 + np.flatnonzero(valid[:, 0]))
    for index in range(c3d.num_frames):
        scene.frame_set(1 + index)
        scales = np.array([obj.pose.bones[label].scale[:] for label in c3d.labels])
        np.testing.assert_array_equal(scales, np.repeat(valid[index].astype(float)[:, None], 3, axis=1))
    scene.frame_set(51)
    expected = c3d.points(50, 51)[0, 0] * 1e-3
    np.testing.assert_allclose(world_heads(obj, [marker])[0], expected, atol=POSITION_TOLERANCE)


def test_c3d_events_become_timeline_markers(scene, data_dir):
    import hoikit.c3d

    events = hoikit.c3d.read_c3d(data_dir / SAMPLE02_C3D).events  # 50 Hz, first frame 1
    imported(bpy.ops.hoikit.import_c3d, data_dir / SAMPLE02_C3D, frame_start=10)
    markers = sorted((m.frame, m.name) for m in scene.timeline_markers)
    expected = sorted((10 + round(e["time"] * 50), e["label"]) for e in events)
    assert markers == expected and len(markers) == 9


def test_c3d_y_up_in_metres(scene, data_dir):
    import hoikit.c3d

    c3d = hoikit.c3d.read_c3d(data_dir / NEXGEN_C3D)
    assert c3d.units == "m"
    obj = imported(bpy.ops.hoikit.import_c3d, data_dir / NEXGEN_C3D, up_axis='Y')
    assert (scene.render.fps, scene.render.fps_base) == (128, 1.0)
    index = c3d.num_frames // 2
    scene.frame_set(1 + index)
    expected = model_to_blender(c3d.points(index, index + 1)[0])
    np.testing.assert_allclose(world_heads(obj, c3d.labels), expected, atol=POSITION_TOLERANCE)
    assert 1.3 < world_heads(obj, c3d.labels)[:, 2].max() < 2.0


def test_c3d_resampled_to_scene_rate(scene, data_dir):
    import hoikit.c3d

    c3d = hoikit.c3d.read_c3d(data_dir / CMU_C3D)
    scene.render.fps, scene.render.fps_base = 24, 1.0
    obj = imported(bpy.ops.hoikit.import_c3d, data_dir / CMU_C3D, fps_mode='RESAMPLE')
    assert (scene.render.fps, scene.render.fps_base) == (24, 1.0)
    assert obj["hoikit_source_rate"] == 120.0
    for frame in (1, 2, 100, 370):  # 120 Hz → 24 fps: scene frame k is source frame 5k
        scene.frame_set(frame)
        index = 5 * (frame - 1)
        expected = c3d.points(index, index + 1)[0].astype(np.float64) * 1e-3
        seen = ~np.isnan(expected[:, 0])
        np.testing.assert_allclose(world_heads(obj, c3d.labels)[seen], expected[seen], atol=POSITION_TOLERANCE)
        scales = np.array([obj.pose.bones[label].scale[0] for label in c3d.labels])
        np.testing.assert_array_equal(scales, seen.astype(float))


def test_c3d_subject_prefixes_are_kept(scene, data_dir):
    obj = imported(bpy.ops.hoikit.import_c3d, data_dir / "c3d/ezc3d_vicon_nexus_box_prop.c3d")
    assert list(obj["hoikit_subjects"]) == ["Daphnee", "boite"]
    subjects = {bone.get("hoikit_subject") for bone in obj.pose.bones}
    assert subjects == {"Daphnee", "boite"}
    assert obj.pose.bones["gauche_ext"]["hoikit_subject"] == "boite"


def test_truncated_c3d_reports_error_and_leaves_scene_unchanged(scene, data_dir, tmp_path):
    data = (data_dir / CMU_C3D).read_bytes()
    truncated = tmp_path / "truncated.c3d"
    truncated.write_bytes(data[: len(data) // 2])
    before = datablock_counts()
    timing = (scene.render.fps, scene.frame_start, scene.frame_end)
    with pytest.raises(RuntimeError, match="truncated.c3d"):
        bpy.ops.hoikit.import_c3d(filepath=str(truncated))
    assert datablock_counts() == before
    assert (scene.render.fps, scene.frame_start, scene.frame_end) == timing
    assert len(scene.timeline_markers) == 0


# ------------------------------------------------------------------------------- BVH

@pytest.mark.parametrize("file, scale", [(CMU_BVH, CMU_BVH_SCALE), (MAKEHUMAN_BVH, 0.1)],
                         ids=["cmu", "makehuman-6-channel-joints"])
def test_bvh_world_joints_match_reader(scene, data_dir, file, scale):
    import hoikit.bvh

    bvh = hoikit.bvh.read_bvh(data_dir / file)
    obj = imported(bpy.ops.hoikit.import_bvh, data_dir / file, scale=scale)
    assert [b.name for b in obj.data.bones] == bvh.joint_names
    assert obj["hoikit_source_rate"] == pytest.approx(bvh.rate)
    for index in sorted({0, bvh.num_frames // 2, bvh.num_frames - 1}):
        scene.frame_set(1 + index)
        expected = model_to_blender(bvh.world_positions(index, index + 1)[0] * scale)
        np.testing.assert_allclose(world_heads(obj, bvh.joint_names), expected, atol=POSITION_TOLERANCE)


def test_bvh_resampled_to_scene_rate(scene, data_dir):
    import hoikit.bvh

    bvh = hoikit.bvh.read_bvh(data_dir / CMU_BVH)
    scene.render.fps = 30
    obj = imported(bpy.ops.hoikit.import_bvh, data_dir / CMU_BVH, scale=CMU_BVH_SCALE, fps_mode='RESAMPLE')
    assert scene.render.fps == 30 and scene.frame_end == 1 + (bvh.num_frames - 1) // 4
    for frame in (1, 2, 300, 688):  # 120 Hz → 30 fps: scene frame k is source frame 4k (to 4e-6 s)
        scene.frame_set(frame)
        index = 4 * (frame - 1)
        expected = model_to_blender(bvh.world_positions(index, index + 1)[0] * CMU_BVH_SCALE)
        np.testing.assert_allclose(world_heads(obj, bvh.joint_names), expected, atol=1e-4)


def test_bvh_sets_scene_rate(scene, data_dir):
    imported(bpy.ops.hoikit.import_bvh, data_dir / CMU_BVH)  # Frame Time .0083333
    assert (scene.render.fps, scene.render.fps_base) == (120, 1.0)
    assert scene.frame_end == 2752


# ------------------------------------------------------------------------------- AMASS

AMASS_SECONDS = 1.0


def smooth_motion(rate, seconds=AMASS_SECONDS, num_joints=55, seed=0):
    """(N, J, 3) axis-angle and (N, 3) trans: sinusoids per joint; the root turns 1.5 turns about
    a tilted axis, stored wrapped to angles ≤ π (as AMASS does), so quaternion signs jump."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(seconds * rate)) + 1) / rate
    amplitude = rng.normal(scale=0.4, size=(num_joints, 3))
    speed = rng.uniform(2.0, 9.0, size=(num_joints, 1))
    phase = rng.uniform(0, 2 * np.pi, size=(num_joints, 1))
    poses = amplitude * np.sin(speed * t[:, None, None] + phase)
    axis = np.array([0.3, 0.2, 0.93]) / np.linalg.norm([0.3, 0.2, 0.93])
    angle = 3 * np.pi * t / seconds
    wrapped = (angle + np.pi) % (2 * np.pi) - np.pi
    poses[:, 0] = wrapped[:, None] * axis
    trans = np.stack([0.3 * t, 0.1 * np.sin(4 * t), 0.9 + 0.05 * np.cos(6 * t)], axis=-1)
    return poses.astype(np.float32), trans.astype(np.float32)


def write_amass(path, rate, layout="smplx", gender="male", seconds=AMASS_SECONDS):
    """An AMASS-format .npz: poses N×165 (SMPL-X) or N×156 (SMPL-H), trans, betas, gender, rate."""
    poses, trans = smooth_motion(rate, seconds)
    if layout == "smplh":  # 52 joints: no jaw or eyes
        poses[:, 22:25] = 0
        stored = np.concatenate([poses[:, :22], poses[:, 25:]], axis=1)
    else:
        stored = poses
    np.savez(path, poses=stored.reshape(len(poses), -1).astype(np.float64), trans=trans.astype(np.float64),
             betas=np.linspace(-1, 1, 16), gender=np.array(gender), mocap_framerate=np.array(float(rate)))
    return poses, trans


def quaternions(axis_angle):
    """Unit quaternions (w, x, y, z) from axis-angle, numpy only."""
    angle = np.linalg.norm(axis_angle, axis=-1, keepdims=True)
    axis = np.divide(axis_angle, angle, out=np.zeros_like(axis_angle), where=angle > 1e-12)
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis], axis=-1)


def slerp(q0, q1, u):
    """Shoemake's slerp on the shorter arc: sin((1−u)Ω)/sin Ω · q0 + sin(uΩ)/sin Ω · q1."""
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    omega = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    sin_omega = np.sin(omega)
    safe = np.where(sin_omega > 1e-9, sin_omega, 1.0)
    w0 = np.where(sin_omega > 1e-9, np.sin((1 - u) * omega) / safe, 1 - u)
    w1 = np.where(sin_omega > 1e-9, np.sin(u * omega) / safe, u)
    return w0 * q0 + w1 * q1


def source_pose_at(poses, trans, rate, seconds):
    """The source's (J, 4) quaternions and (3,) trans at a time, between the bracketing frames."""
    position = seconds * rate
    i = min(int(np.floor(position)), len(poses) - 2)
    u = position - i
    q = slerp(quaternions(poses[i].astype(np.float64)), quaternions(poses[i + 1].astype(np.float64)), u)
    return q, (1 - u) * trans[i] + u * trans[i + 1]


def rotation_errors(blender_quaternions, reference):
    """Angle (rad) between each Blender pose (through hoikit's axis-angle) and the reference."""
    import hoikit.rotations

    axis_angle = hoikit.rotations.quat_to_aa(np.asarray(blender_quaternions, dtype=np.float32))
    dot = np.abs(np.sum(quaternions(axis_angle.astype(np.float64)) * reference, axis=-1))
    return 2 * np.arccos(np.clip(dot, 0.0, 1.0))


def pose_at(armature, names, frame):
    set_time(bpy.context.scene, frame)
    bones = armature.pose.bones
    return (np.array([bones[n].rotation_quaternion[:] for n in names]), np.array(bones[names[0]].location[:]))


PLAYBACK_CASES = [  # (source rate, poses layout, fps option, scene rate kept by RESAMPLE)
    (120, "smplx", 'SOURCE', None),
    (100, "smplh", 'SOURCE', None),
    (120, "smplh", 'RESAMPLE', (30, 1.0)),
    (100, "smplx", 'RESAMPLE', (24, 1.0)),
    (100, "smplx", 'RESAMPLE', (30, 1.001)),
    (59.94, "smplx", 'SOURCE', None),  # scene becomes 60 / 1.001
]


@pytest.mark.parametrize("rate, layout, fps_mode, scene_fps", PLAYBACK_CASES,
                         ids=[f"{c[0]}Hz-{c[1]}-{c[2]}-{c[3]}" for c in PLAYBACK_CASES])
def test_amass_playback_matches_source_in_time(scene, tmp_path, rate, layout, fps_mode, scene_fps):
    import hoikit

    path = tmp_path / f"motion_{rate}.npz"
    poses, trans = write_amass(path, rate, layout)
    if scene_fps:
        scene.render.fps, scene.render.fps_base = scene_fps
    armature = imported(bpy.ops.hoikit.import_amass, path, fps_mode=fps_mode, up_axis='Y')
    names = hoikit.open_body().joint_names
    assert armature["hoikit_source_rate"] == rate
    key_rate = rate if fps_mode == 'SOURCE' else scene_fps[0] / scene_fps[1]
    assert scene.render.fps / scene.render.fps_base == pytest.approx(key_rate, rel=1e-6)
    assert isinstance(scene.render.fps, int) and scene.render.fps == round(key_rate)
    duration = (len(poses) - 1) / rate
    if fps_mode == 'SOURCE':  # one time inside each source interval: Blender interpolates the keys
        frames = 1 + np.arange(len(poses) - 1) + np.random.default_rng(1).uniform(0, 1, size=len(poses) - 1)
    else:  # the keys themselves: resampled in Rust
        frames = 1 + np.arange(int(duration * key_rate) + 1)
        assert scene.frame_end == frames[-1]
    worst_rotation = worst_location = 0.0
    for frame in frames:
        blender_quaternions, pelvis_location = pose_at(armature, names, frame)
        reference, reference_trans = source_pose_at(poses, trans, rate, (frame - 1) / key_rate)
        worst_rotation = max(worst_rotation, rotation_errors(blender_quaternions, reference).max())
        worst_location = max(worst_location, np.abs(pelvis_location - reference_trans).max())
    print(f"{rate} Hz {layout} {fps_mode} {scene_fps}: max rotation error {worst_rotation:.2e} rad, "
          f"pelvis {worst_location:.2e} m")
    assert worst_rotation < ROTATION_TOLERANCE
    assert worst_location < POSITION_TOLERANCE


@pytest.fixture
def smplx_preferences(preferences, tmp_path, test_body_path):
    """Preferences whose SMPL-X folder holds the synthetic test body as SMPLX_MALE.npz."""
    folder = tmp_path / "smplx_models"
    folder.mkdir()
    (folder / "SMPLX_MALE.npz").symlink_to(test_body_path)
    preferences.smplx_dir = str(folder)
    return preferences


@pytest.mark.parametrize("correctives", [False, True], ids=["lbs", "correctives"])
def test_amass_on_smplx_deforms_like_rust(scene, smplx_preferences, tmp_path, test_body_path, correctives):
    """Pelvis offset, trans, betas and the Z-up object rotation together: Blender's world is AMASS's."""
    import hoikit

    path = tmp_path / "walk.npz"
    poses, trans = write_amass(path, 30, gender="male", seconds=0.2)
    armature = imported(bpy.ops.hoikit.import_amass, path, body='SMPLX', correctives=correctives)
    mesh_obj = next(child for child in armature.children if child.type == 'MESH')
    model = hoikit.load_model(str(test_body_path))
    betas = np.linspace(-1, 1, 16).astype(np.float32)[: model.num_betas]
    assert armature["hoikit_gender"] == 'MALE' and armature["hoikit_kind"] == "smplx"
    keys = mesh_obj.data.shape_keys.key_blocks
    np.testing.assert_allclose([keys[f"Shape{k:03d}"].value for k in range(len(betas))], betas, atol=1e-6)
    assert any(k.name.startswith("Pose") for k in keys) == correctives
    for index in (0, 4):
        scene.frame_set(1 + index)
        verts, _ = model.forward(poses[index], betas=betas, transl=trans[index], correctives=correctives)
        error = np.abs(evaluated_vertices(mesh_obj) - verts).max()
        assert error < (1e-3 if correctives else 0.5e-3), f"frame {index}: {error * 1e3:.3f} mm"


# ------------------------------------------------------------------------------- GRAB

@pytest.fixture
def grab_sequence(tmp_path, test_body_path):
    """A GRAB-format sequence (tests/grab_format.py) with the test body's template and MANO hands."""
    import hoikit
    from grab_format import write_grab_sequence
    from hoikit.testbody import write_test_mano

    mano_dir = tmp_path / "mano_models"
    mano = {side: write_test_mano(mano_dir / f"MANO_{side.upper()}.npz", side=side) for side in ("left", "right")}
    hands = {side: hoikit.load_model(str(path)).v_template for side, path in mano.items()}
    body = hoikit.load_model(str(test_body_path)).v_template * 1.02
    written = write_grab_sequence(tmp_path / "GRAB", body, hands, frames=5)
    written.update(mano_dir=mano_dir, mano=mano)
    return written


def mesh_children(armature):
    return next(child for child in armature.children if child.type == 'MESH')


def test_grab_imports_body_hands_object_and_table(scene, smplx_preferences, grab_sequence, test_body_path):
    import hoikit
    import hoikit.motion

    smplx_preferences.mano_dir = str(grab_sequence["mano_dir"])
    sequence = hoikit.motion.read_grab(grab_sequence["path"])
    armature = imported(bpy.ops.hoikit.import_grab, grab_sequence["path"], body='SMPLX')
    collection = bpy.data.collections["s1_cube_lift_1"]
    assert sorted(o.name for o in collection.objects) == sorted([
        "s1_cube_lift_1_body", "s1_cube_lift_1_body_mesh", "s1_cube_lift_1_left_hand",
        "s1_cube_lift_1_left_hand_mesh", "s1_cube_lift_1_right_hand", "s1_cube_lift_1_right_hand_mesh",
        "cube", "table"])
    assert (scene.render.fps, scene.frame_end) == (120, 5)
    body_model = sequence.body_model(str(test_body_path))
    hands = {side: bpy.data.objects[f"s1_cube_lift_1_{side}_hand"] for side in ("left", "right")}
    params = sequence.body.params
    face = np.asarray(body_model.weights)[:, 22:25].sum(axis=1) > 0  # jaw and eyes
    for index in (0, 3):
        scene.frame_set(1 + index)
        verts, _ = body_model.forward(sequence.body_full_pose(body_model, frames=index), correctives=False,
                                      expression=params["expression"][[index]], transl=params["transl"][[index]])
        err = np.abs(evaluated_vertices(mesh_children(armature)) - verts[0]).max(1)
        error = np.abs(evaluated_vertices(mesh_children(armature)) - verts[0]).max(axis=1)
        # SMPL-X regresses the jaw and eye joints from the expression-shaped face; a rig's rest
        # joints cannot follow per frame, so only those vertices may differ (by millimetres).
        assert error[~face].max() < 0.5e-3 and error[face].max() < 3e-3
        for side, hand in hands.items():
            mano = sequence.hand_model(side, str(grab_sequence["mano"][side]))
            transl = getattr(sequence, side[0] + "hand").params["transl"][[index]]
            verts, _ = mano.forward(sequence.hand_full_pose(side, mano, frames=index), transl=transl,
                                    correctives=False)
            assert np.abs(evaluated_vertices(mesh_children(hand)) - verts[0]).max() < 0.5e-3
        np.testing.assert_allclose(evaluated_vertices(bpy.data.objects["cube"]),
                                   sequence.object_vertices(frames=index)[0], atol=POSITION_TOLERANCE)
        np.testing.assert_allclose(evaluated_vertices(bpy.data.objects["table"]),
                                   sequence.table_vertices(frames=index)[0], atol=POSITION_TOLERANCE)
    assert bpy.data.objects["cube"]["hoikit_source_rate"] == 120.0


def test_grab_without_mano_keeps_the_body_hands(scene, preferences, grab_sequence):
    preferences.mano_dir = ""
    before = len(bpy.data.objects)
    armature = imported(bpy.ops.hoikit.import_grab, grab_sequence["path"])
    assert armature["hoikit_kind"] == "open"
    assert len(bpy.data.objects) == before + 4  # body armature + mesh, object, table


def test_grab_resampled_to_scene_rate(scene, preferences, grab_sequence):
    import hoikit.motion

    preferences.mano_dir = ""
    sequence = hoikit.motion.read_grab(grab_sequence["path"])
    scene.render.fps = 60
    imported(bpy.ops.hoikit.import_grab, grab_sequence["path"], fps_mode='RESAMPLE')
    assert scene.render.fps == 60 and scene.frame_end == 3
    for frame in (1, 2, 3):  # 120 Hz → 60 fps: scene frame k is source frame 2k
        scene.frame_set(frame)
        np.testing.assert_allclose(evaluated_vertices(bpy.data.objects["cube"]),
                                   sequence.object_vertices(frames=2 * (frame - 1))[0], atol=POSITION_TOLERANCE)


def test_grab_with_missing_mesh_reports_error_and_leaves_scene_unchanged(scene, grab_sequence):
    (grab_sequence["root"] / grab_sequence["rel"]["object"]).unlink()
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="cube.ply"):
        bpy.ops.hoikit.import_grab(filepath=str(grab_sequence["path"]))
    assert datablock_counts() == before
    assert len(bpy.data.collections) == 0


# ------------------------------------------------------------------------------- failures, undo, UI

def test_amass_file_without_poses_reports_error(scene, tmp_path):
    path = tmp_path / "no_poses.npz"
    np.savez(path, trans=np.zeros((3, 3)), betas=np.zeros(16), gender="male", mocap_framerate=120.0)
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="no_poses.npz"):
        bpy.ops.hoikit.import_amass(filepath=str(path))
    assert datablock_counts() == before


def test_failure_while_creating_rolls_back_everything(addon, scene, data_dir, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(addon.import_scene, "add_timeline_markers", broken)  # after the keys
    scene.render.fps, scene.frame_end = 30, 77
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="simulated failure"):
        bpy.ops.hoikit.import_c3d(filepath=str(data_dir / SAMPLE02_C3D))
    assert datablock_counts() == before
    assert (scene.render.fps, scene.frame_start, scene.frame_end) == (30, 1, 77)
    assert bpy.context.mode == 'OBJECT'


def test_undo_removes_the_import(scene, tmp_path):
    path = tmp_path / "motion.npz"
    write_amass(path, 30, seconds=0.2)
    bpy.ops.ed.undo_push(message="before import")
    before = datablock_counts()
    bpy.ops.hoikit.import_amass('EXEC_DEFAULT', True, filepath=str(path))
    assert len(bpy.data.objects) == before["objects"] + 2
    bpy.ops.ed.undo()
    assert datablock_counts() == before


def test_importers_are_registered_in_the_file_menu(addon):
    importers = addon.importers.IMPORTERS
    assert sorted(cls.bl_idname for cls in importers) == [
        "hoikit.import_amass", "hoikit.import_bvh", "hoikit.import_c3d", "hoikit.import_grab", "hoikit.import_take"]
    for cls in importers:
        assert hasattr(bpy.ops.hoikit, cls.bl_idname.split(".")[1])
        assert {'REGISTER', 'UNDO'} <= cls.bl_options
    assert addon.importers.menu_import in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
    assert "panel" in bpy.types.UILayout.bl_rna.functions  # the option panels' sections
