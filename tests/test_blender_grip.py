"""Blender "Generate hands (GRIP)": the synthetic pick-and-carry keyed on the SMPL-X-format test
body with its box, GRIP run from a checkpoints folder of random weights (and the open body
through SMPL-X). Checked: disabled with
the reason while the folder is not set or not verified; a new active action "<action> grip" with
the 30 hand bones keyed on every frame, the captured action unchanged; the hands those of a
direct `hoikit.grip` run on the same take; the modal path (progress, Esc); the open body run
through SMPL-X, or refused when that is not asked for."""
import hashlib
import json
import types

import numpy as np
import pytest

from bpy_support import add_body, addon, drive_capture_job, preferences, scene  # noqa: F401  (fixtures)
from grip_fixtures import write_assets_folder
from test_blender_swap import StubLayout, keys

bpy = pytest.importorskip("bpy")

BLENDER_AXES = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)  # model → Blender


@pytest.fixture(scope="module")
def smplx(tmp_path_factory):
    import hoikit
    from hoikit.testbody import write_test_body

    path = write_test_body(tmp_path_factory.mktemp("grip_body") / "SMPLX_FULL.npz", size="full")
    return path, hoikit.load_model(path)


@pytest.fixture(scope="module")
def folder(smplx, tmp_path_factory):
    return write_assets_folder(tmp_path_factory.mktemp("grip_checkpoints"), smplx[1])


@pytest.fixture
def official(addon, folder, monkeypatch):
    """The folder's constant files taken as the official ones (their md5s patched in; the add-on's
    cached survey, made with the real md5s, dropped)."""
    from hoikit import checkpoints

    addon.gripping._status.clear()

    md5 = {p.name: hashlib.md5(p.read_bytes()).hexdigest() for p in (folder / "consts").iterdir()}
    monkeypatch.setattr(checkpoints, "CONSTANTS", tuple((n, w, f, md5.get(n, m)) for n, w, f, m in checkpoints.CONSTANTS))


def key_take(addon, scene, model, path, carry):
    from hoikit import animation

    armature, body = add_body(source='SMPLX', filepath=str(path)) if path else add_body()
    names = model.joint_names
    frames = np.arange(len(carry["poses"])) + 1
    scene.render.fps, scene.render.fps_base = 30, 1.0
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])
    armature.animation_data_create().action = bpy.data.actions.new("captured")
    addon.keyframes.key_bone_rotations(armature, frames, names, animation.key_quaternions_from_aa(carry["poses"]))
    addon.keyframes.key_bone_locations(armature, frames, names[:1], carry["trans"][:, None])
    box = addon.import_scene.create_rigid_mesh(scene.collection, "box", carry["object_vertices"], carry["object_faces"])
    rotations = BLENDER_AXES @ carry["object_rotations"]
    addon.import_scene.key_object_motion(box, frames, animation.key_quaternions_from_matrices(rotations[:, None])[:, 0],
                                         carry["object_translations"] @ BLENDER_AXES.T)
    scene.hoikit_grip.object = box
    scene.frame_set(1)
    return armature, body, box


@pytest.fixture
def setup(addon, scene, smplx):
    from hoikit import synthetic

    path, model = smplx
    carry = synthetic.pick_and_carry(model, carry_s=0.5)
    return key_take(addon, scene, model, path, carry)


def test_disabled_until_the_checkpoints_are_verified(addon, setup, preferences, folder, tmp_path):
    preferences.checkpoints_dir = ""
    assert not bpy.ops.hoikit.grip_hands.poll()
    ready, message = addon.gripping.survey(bpy.context)
    assert not ready and "Checkpoints folder" in message
    preferences.checkpoints_dir = str(tmp_path)  # an empty folder
    ready, message = addon.gripping.survey(bpy.context)
    assert not ready and "cnet.pt (missing)" in message
    preferences.checkpoints_dir = str(folder)  # the constants are not the official files
    ready, message = addon.gripping.survey(bpy.context)
    assert not ready and "verts_ids_0512.npy (wrong)" in message
    texts = []
    addon.gripping.HOIKIT_PT_grip.draw(types.SimpleNamespace(layout=StubLayout(texts)), bpy.context)
    assert "verts_ids_0512.npy (wrong)" in " ".join(texts)  # the panel says what to fix


def test_generate_hands_keys_a_new_action(addon, setup, preferences, folder, official):
    from hoikit import grip

    armature, body, box = setup
    preferences.checkpoints_dir = str(folder)
    assert bpy.ops.hoikit.grip_hands.poll()
    captured = armature.animation_data.action
    before = keys(captured)
    capture = addon.gripping.GripCapture(bpy.context)
    capture.read(len(capture.frames))
    capture.restore_frame()
    expected, _ = grip.generate_take(capture.take(), capture.assets, model=capture.model)
    assert bpy.ops.hoikit.grip_hands() == {'FINISHED'}
    action = armature.animation_data.action
    assert action.name == "captured grip" and bpy.data.actions.get("captured") is captured
    assert keys(captured) == before  # the captured action is untouched
    hands = {p for p in keys(action) if any(f'"{n}"' in p[0] for n in capture.model.joint_names[25:55])}
    assert len(hands) == 30 * 4
    arms = {p for p in keys(action) if any(f'"{n}"' in p[0] for n in capture.model.joint_names[16:20])}
    assert any(keys(action)[p] != before[p] for p in arms)  # ANet's corrected shoulders and elbows
    report = json.loads(body[addon.gripping.PROP_REPORT])
    assert report["frames"] == len(capture.frames) and report["action"] == "captured grip"
    # the keyed hands are the direct run's (read back through Blender's evaluation)
    from hoikit import rotations

    names = capture.model.joint_names
    for frame in (1, len(capture.frames) // 2, len(capture.frames)):
        bpy.context.scene.frame_set(frame)
        for j in (16, 19, 25, 40, 54):
            q = np.array(armature.pose.bones[names[j]].rotation_quaternion)
            want = rotations.aa_to_quat(expected[frame - 1, j][None].astype(np.float32))[0]
            assert min(np.abs(q - want).max(), np.abs(q + want).max()) < 1e-3, (frame, names[j])


def test_modal_run_reports_progress_and_escape_changes_nothing(addon, setup, preferences, folder, official):
    armature, _, _ = setup
    preferences.checkpoints_dir = str(folder)
    op = addon.gripping.HOIKIT_OT_grip_hands
    fake, result = drive_capture_job(op, addon.gripping.GripCapture(bpy.context), bpy.context, ['ESC'])
    assert result == {'CANCELLED'} and armature.animation_data.action.name == "captured"
    assert "grip" not in " ".join(a.name for a in bpy.data.actions)
    fake, result = drive_capture_job(op, addon.gripping.GripCapture(bpy.context), bpy.context)
    assert result == {'FINISHED'}, fake.reports
    fractions = [f for _, f in fake.progress]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


def test_the_open_body_runs_through_smplx_or_is_refused(addon, scene, preferences, folder, official, smplx, tmp_path):
    import shutil

    from hoikit import synthetic

    import hoikit

    carry = synthetic.pick_and_carry(carry_s=0.5)
    armature, body, _ = key_take(addon, scene, hoikit.open_body(), None, carry)
    preferences.checkpoints_dir = str(folder)
    scene.hoikit_grip.open_body = False
    with pytest.raises(RuntimeError, match="needs an SMPL-X body"):
        bpy.ops.hoikit.grip_hands()
    scene.hoikit_grip.open_body = True
    preferences.smplx_dir = str(tmp_path)
    with pytest.raises(RuntimeError, match="SMPLX_NEUTRAL.npz"):
        bpy.ops.hoikit.grip_hands()
    shutil.copy(smplx[0], tmp_path / "SMPLX_NEUTRAL.npz")
    assert bpy.ops.hoikit.grip_hands() == {'FINISHED'}
    report = json.loads(body[addon.gripping.PROP_REPORT])
    assert "approximate" in report["open_body"] and armature.animation_data.action.name == "captured grip"
