"""Blender "Generate (GrabNet, GOAL)": *Generate approach and grasp (GOAL)* on the SMPL-X-format
test body with scripted networks in the official layout (GNet: the rest pose 0.9 m ahead, hand
on the box; MNet: 2 cm a frame forward, tests/grip_fixtures.py), so the keyed motion is known:
a walk from the current frame towards the box, one new action per sample at the scene's frame
rate, the captured action kept, the direct `hoikit.goal` run's numbers; the modal path; disabled
with the reason without the files. *Generate grasp*: GrabNet's samples on a new MANO hand (one
a frame) where the direct run puts them, and Auto-grasp when GrabNet's files are missing."""
import hashlib
import json
import types

import numpy as np
import pytest

from bpy_support import add_body, addon, drive_capture_job, preferences, scene  # noqa: F401  (fixtures)
from grip_fixtures import rest_right_hand, scripted_goal_states, write_goal_folder
from test_blender_grasp import sphere_at_palm
from test_blender_swap import StubLayout, keys

bpy = pytest.importorskip("bpy")

BLENDER_AXES = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)  # model → Blender
AHEAD = 0.9


@pytest.fixture(scope="module")
def smplx(tmp_path_factory):
    import hoikit
    from hoikit.testbody import write_test_body

    path = write_test_body(tmp_path_factory.mktemp("goal_body") / "SMPLX_FULL.npz", size="full")
    return path, hoikit.load_model(path)


@pytest.fixture(scope="module")
def goal_folder(smplx, tmp_path_factory):
    model = smplx[1]
    obj = rest_right_hand(model) + [0.0, 0.0, AHEAD]
    states = scripted_goal_states(np.array([0.0, 0.0, AHEAD]) - [obj[0], 0.0, obj[2]])
    return write_goal_folder(tmp_path_factory.mktemp("goal_checkpoints"), model, states=states), obj


def patch_official(monkeypatch, folder):
    from hoikit import checkpoints

    md5 = {p.name: hashlib.md5(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()}
    monkeypatch.setattr(checkpoints, "CONSTANTS", tuple((n, w, f, md5.get(n, m)) for n, w, f, m in checkpoints.CONSTANTS))


@pytest.fixture
def official(addon, goal_folder, monkeypatch):
    addon.gripping._status.clear()
    addon.gripping._assets.clear()  # the add-on's one cache of loaded checkpoints
    patch_official(monkeypatch, goal_folder[0])


def box_mesh(addon, scene, centre_model):
    v = np.array([[x, y, z] for x in (-0.04, 0.04) for y in (-0.06, 0.06) for z in (-0.04, 0.04)])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    box = addon.import_scene.create_rigid_mesh(scene.collection, "box", v, f)
    box.location = (BLENDER_AXES @ centre_model).tolist()
    return box


@pytest.fixture
def goal_setup(addon, scene, smplx, goal_folder):
    """The body in its rest pose keyed on frames 1–30 at 24 fps, the box 0.9 m ahead of its hand."""
    path, model = smplx
    armature, body = add_body(source='SMPLX', filepath=str(path))
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, 30
    armature.animation_data_create().action = bpy.data.actions.new("captured")
    frames = np.arange(1, 31)
    addon.keyframes.key_bone_rotations(armature, frames, model.joint_names, np.tile([1.0, 0, 0, 0], (30, 55, 1)))
    addon.keyframes.key_bone_locations(armature, frames, model.joint_names[:1], np.zeros((30, 1, 3)))
    box = box_mesh(addon, scene, goal_folder[1])
    scene.hoikit_generate.object = box
    scene.frame_set(12)
    bpy.context.view_layer.objects.active = armature
    return armature, body, box


def test_goal_is_disabled_until_its_files_are_verified(addon, goal_setup, preferences, goal_folder, tmp_path):
    addon.gripping._status.clear()
    preferences.checkpoints_dir = ""
    assert not bpy.ops.hoikit.generate_goal.poll()
    preferences.checkpoints_dir = str(tmp_path)
    ready, message = addon.gripping.survey(bpy.context, "GOAL")
    assert not ready and "gnet.pt (missing)" in message and "goal.is.tue.mpg.de" in message
    preferences.checkpoints_dir = str(goal_folder[0])  # the vertex lists are not the official files
    ready, message = addon.gripping.survey(bpy.context, "GOAL")
    assert not ready and "verts_ids_0512.npy (wrong)" in message
    texts = []
    addon.generating.HOIKIT_PT_generate.draw(types.SimpleNamespace(layout=StubLayout(texts)), bpy.context)
    assert "verts_ids_0512.npy (wrong)" in " ".join(texts)


def test_goal_keys_each_sample_in_a_new_action_from_the_current_frame(addon, goal_setup, preferences, goal_folder,
                                                                      official):
    from hoikit import goal

    armature, body, box = goal_setup
    preferences.checkpoints_dir = str(goal_folder[0])
    bpy.context.scene.hoikit_generate.samples = 2
    captured = armature.animation_data.action
    before = keys(captured)
    capture = addon.generating.GoalCapture(bpy.context)
    assert capture.frames == list(range(4, 13))  # 1/3 s at 24 fps before frame 12
    capture.read(len(capture.frames))
    capture.restore_frame()
    expected, _ = goal.generate_take(capture.take(), capture.assets, model=capture.model, samples=2, seed=0)
    assert bpy.ops.hoikit.generate_goal() == {'FINISHED'}
    assert keys(captured) == before and bpy.data.actions.get("captured") is captured
    assert armature.animation_data.action.name == "captured goal 1" and "captured goal 2" in bpy.data.actions
    report = json.loads(body[addon.generating.PROP_GOAL])
    assert report["first_frame"] == 12 and [s["action"] for s in report["samples"]] == ["captured goal 1",
                                                                                        "captured goal 2"]
    assert all(s["reached"] for s in report["samples"]) and report["framerate"] == 24.0
    # the keys: from frame 12 at the scene's 24 fps, the direct run's motion (read back evaluated)
    root = capture.names[0]
    n = len(expected[0]["aa"])
    assert n == report["samples"][0]["frames"]
    for k in (0, n // 2, n - 1):
        bpy.context.scene.frame_set(12 + k)
        loc = np.array(armature.pose.bones[root].location)
        np.testing.assert_allclose(loc, expected[0]["transl"][k], atol=1e-5)
    bpy.context.scene.frame_set(12 + 8)  # 8 frames at 24 fps = 10 at 30: the walk's 20 cm along the body's +z
    assert abs(armature.pose.bones[root].location[2] - 0.2) < 1e-4
    # choosing the other sample
    assert bpy.ops.hoikit.goal_use_sample(index=1) == {'FINISHED'}
    assert armature.animation_data.action.name == "captured goal 2"
    texts = []

    class Stub(StubLayout):
        def operator(self, *args, **kwargs):
            texts.append(kwargs.get("text", ""))
            return types.SimpleNamespace()

    addon.generating.HOIKIT_PT_generate.draw(types.SimpleNamespace(layout=Stub(texts)), bpy.context)
    assert "Active" in texts and "Use" in texts and any("reached" in t for t in texts)


def test_goal_modal_run_reports_progress_and_escape_changes_nothing(addon, goal_setup, preferences, goal_folder,
                                                                    official):
    armature, _, _ = goal_setup
    preferences.checkpoints_dir = str(goal_folder[0])
    op = addon.generating.HOIKIT_OT_generate_goal
    fake, result = drive_capture_job(op, addon.generating.GoalCapture(bpy.context), bpy.context, ['ESC'])
    assert result == {'CANCELLED'} and armature.animation_data.action.name == "captured"
    assert not any("goal" in a.name for a in bpy.data.actions)
    fake, result = drive_capture_job(op, addon.generating.GoalCapture(bpy.context), bpy.context)
    assert result == {'FINISHED'}, fake.reports
    fractions = [f for _, f in fake.progress]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0


def test_goal_refuses_the_open_body_unless_run_through_smplx(addon, scene, preferences, goal_folder, official):
    armature, _ = add_body()
    scene.hoikit_generate.object = box_mesh(addon, scene, goal_folder[1])
    bpy.context.view_layer.objects.active = armature
    preferences.checkpoints_dir = str(goal_folder[0])
    scene.hoikit_generate.open_body = False
    with pytest.raises(RuntimeError, match="needs an SMPL-X body"):
        bpy.ops.hoikit.generate_goal()
    assert not any("goal" in a.name for a in bpy.data.actions)


# -------------------------------------------------------------------------------- GrabNet


@pytest.fixture(scope="module")
def grabnet_folder(tmp_path_factory):
    import grabnet_goal_reference as ref
    import torch_format as tf
    from hoikit import nets
    from hoikit.testbody import write_test_mano

    root = tmp_path_factory.mktemp("grabnet")
    tf.write_pt_zip(root / "coarsenet.pt", ref.random_state("grabnet_coarsenet", seed=1))
    tf.write_pt_zip(root / "refinenet.pt", ref.random_state("grabnet_refinenet", seed=2))
    np.savez(root / "bps.npz", basis=nets.bps_sphere(4096, 0.15, seed=7).astype(np.float64))
    mano_dir = tmp_path_factory.mktemp("mano")
    write_test_mano(mano_dir / "MANO_RIGHT.npz")
    return root, mano_dir


def test_generate_grasp_puts_grabnet_samples_on_a_new_hand(addon, scene, preferences, grabnet_folder, monkeypatch):
    import hoikit
    from hoikit import grabnet

    from test_blender_swap import world_vertices

    folder, mano_dir = grabnet_folder
    addon.gripping._status.clear()
    addon.gripping._assets.clear()  # the add-on's one cache of loaded checkpoints
    patch_official(monkeypatch, folder)
    preferences.checkpoints_dir, preferences.mano_dir = str(folder), str(mano_dir)
    box = box_mesh(addon, scene, np.array([0.3, 1.0, 0.2]))
    box.rotation_euler = (0.3, 0.0, 0.5)
    bpy.context.view_layer.update()
    scene.hoikit_generate.object, scene.hoikit_generate.samples = box, 3
    scene.frame_set(5)
    assert bpy.ops.hoikit.generate_grasp() == {'FINISHED'}
    hand = bpy.data.objects["box_grabnet_hand"]
    mesh_obj = next(o for o in hand.children if o.type == 'MESH')
    report = json.loads(hand[addon.generating.PROP_GRABNET])
    assert report["first_frame"] == 5 and report["samples"] == 3
    mano = hoikit.load_model(mano_dir / "MANO_RIGHT.npz")
    vertices, faces = addon.generating.object_metres(box)
    g = grabnet.grasps(vertices, faces, grabnet.load_assets(folder, mano), samples=3, seed=0)
    to_world = np.array(box.matrix_world)
    for k in range(3):
        scene.frame_set(5 + k)
        bpy.context.view_layer.update()
        evaluated = mesh_obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
        co = np.empty(3 * len(evaluated.vertices), np.float32)
        evaluated.vertices.foreach_get("co", co)
        world = co.reshape(-1, 3) @ np.array(mesh_obj.matrix_world)[:3, :3].T + np.array(mesh_obj.matrix_world)[:3, 3]
        want = (g["vertices"][k] * g["object_scale"] + g["object_centre"]) @ BLENDER_AXES.T @ to_world[:3, :3].T \
            + to_world[:3, 3]
        np.testing.assert_allclose(world, want, atol=2e-4)
    assert len(world_vertices(box)) == 8


def test_generate_grasp_falls_back_to_auto_grasp(addon, scene, preferences, tmp_path):
    addon.gripping._status.clear()
    preferences.checkpoints_dir = str(tmp_path)  # no GrabNet files
    armature, body = add_body()
    armature.animation_data_create().action = bpy.data.actions.new("captured")
    ball, _ = sphere_at_palm(armature)
    scene.hoikit_generate.object = ball
    bpy.context.view_layer.objects.active = armature
    assert bpy.ops.hoikit.generate_grasp.poll()
    assert bpy.ops.hoikit.generate_grasp() == {'FINISHED'}
    assert armature.animation_data.action.name == "captured grasp"
    assert json.loads(body["hoikit_grasp_report"])["holds"]
    bpy.context.view_layer.objects.active = ball  # no body and no GrabNet: nothing to do
    assert not bpy.ops.hoikit.generate_grasp.poll()
