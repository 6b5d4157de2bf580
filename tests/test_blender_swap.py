"""Blender "Swap prop": the synthetic pick-and-carry take keyed on the open body and a (scaled)
dummy box, swapped for a cylinder placed on the box. Checked: a new active action beside the
unchanged captured one, the replacement following the hidden dummy, the hands changed only near
the grasp, the numbers those of a direct `hoikit.swap.swap` on the take itself, the modal path
(progress, Esc), and bad input that reports an error and changes nothing."""
import json
import math
import types

import numpy as np
import pytest

from bpy_support import add_body, addon, datablock_counts, drive_capture_job, preferences, scene  # noqa: F401  (fixtures)

bpy = pytest.importorskip("bpy")

FRAME_START = 1
DUMMY_SCALE = 2.0  # the dummy's mesh is half size, scaled back by its object: the take applies it
BLENDER_AXES = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)  # model → Blender
TURN_Z_TO_Y = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)  # the cylinder along the box


def cylinder(radius=0.04, height=0.14, n=32, closed=True):
    """A triangulated cylinder along z (outward winding); `closed=False` leaves the top open."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[radius * np.cos(a), radius * np.sin(a)]
    v = np.vstack([np.c_[ring, np.full(n, -height / 2)], np.c_[ring, np.full(n, height / 2)],
                   [[0, 0, -height / 2], [0, 0, height / 2]]])
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + j], [i, n + j, n + i], [2 * n, j, i]] + ([[2 * n + 1, n + i, n + j]] if closed else [])
    return v, np.array(faces, dtype=np.int32)


@pytest.fixture(scope="module")
def carry():
    from hoikit import synthetic

    return synthetic.pick_and_carry()


@pytest.fixture(scope="module")
def direct(carry, tmp_path_factory):
    """The core's swap on the take file itself, with the cylinder in the box's frame."""
    from hoikit import contact, swap

    path = contact.write_take(tmp_path_factory.mktemp("swap") / "carry.npz", **carry)
    v, f = cylinder()
    return swap.swap(path, v @ TURN_Z_TO_Y.T, f, align_how="as_is", physics=False)


@pytest.fixture
def setup(addon, scene, carry):
    """The take keyed in the scene (frames 1..F), the cylinder placed on the box at frame 1."""
    import hoikit
    from hoikit import animation

    armature, body = add_body()
    names = hoikit.open_body().joint_names
    frames = np.arange(len(carry["poses"])) + FRAME_START
    scene.render.fps, scene.render.fps_base = 30, 1.0
    scene.frame_start, scene.frame_end = int(frames[0]), int(frames[-1])
    armature.animation_data_create().action = bpy.data.actions.new("captured")
    addon.keyframes.key_bone_rotations(armature, frames, names, animation.key_quaternions_from_aa(carry["poses"]))
    addon.keyframes.key_bone_locations(armature, frames, names[:1], carry["trans"][:, None])
    dummy = addon.import_scene.create_rigid_mesh(scene.collection, "dummy", carry["object_vertices"] / DUMMY_SCALE,
                                                 carry["object_faces"])
    dummy.scale = (DUMMY_SCALE,) * 3
    rotations = BLENDER_AXES @ carry["object_rotations"]
    addon.import_scene.key_object_motion(dummy, frames, animation.key_quaternions_from_matrices(rotations[:, None])[:, 0],
                                         carry["object_translations"] @ BLENDER_AXES.T)
    v, f = cylinder()
    replacement = addon.import_scene.create_rigid_mesh(scene.collection, "cylinder", v, f)
    placed = np.eye(4)
    placed[:3, :3], placed[:3, 3] = rotations[0] @ TURN_Z_TO_Y, BLENDER_AXES @ carry["object_translations"][0]
    replacement.matrix_world = placed.T.tolist()  # mathutils takes rows
    settings = scene.hoikit_swap
    settings.dummy, settings.replacement, settings.align, settings.physics = dummy, replacement, 'AS_IS', False
    scene.frame_set(FRAME_START)
    bpy.context.view_layer.objects.active = armature
    return types.SimpleNamespace(armature=armature, body=body, dummy=dummy, replacement=replacement, names=names)


def fcurves(action):
    bag = action.layers[0].strips[0].channelbags[0] if hasattr(action, "layers") else action
    return bag.fcurves


def keys(action):
    out = {}
    for curve in fcurves(action):
        co = np.empty(2 * len(curve.keyframe_points), dtype=np.float32)
        curve.keyframe_points.foreach_get("co", co)
        out[(curve.data_path, curve.array_index)] = co.tobytes()
    return out


def world_vertices(obj):
    m = np.asarray(obj.matrix_world, dtype=np.float64)
    co = np.empty(3 * len(obj.data.vertices), dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]


def hand_turn_deg(armature, bones, axis_angle):
    """Largest angle (degrees) between the bones' quaternions and (B, 3) axis-angle."""
    from hoikit import rotations

    now = np.array([armature.pose.bones[b].rotation_quaternion[:] for b in bones])
    dots = np.abs(np.sum(now * rotations.aa_to_quat(axis_angle.astype(np.float32)), axis=1))
    return float(np.degrees(2 * np.arccos(np.clip(dots, -1, 1))).max())


def state(s):
    """What a failed or cancelled swap must leave as it was."""
    return {"counts": datablock_counts(), "actions": sorted(a.name for a in bpy.data.actions),
            "active": s.armature.animation_data.action.name, "captured": keys(bpy.data.actions["captured"]),
            "dummy": (s.dummy.name in bpy.data.objects, s.dummy.hide_viewport, s.dummy.hide_render),
            "replacement": (s.replacement.data.name, len(s.replacement.constraints)) if s.replacement.type == 'MESH' else None,
            "report": "hoikit_swap_report" in s.body, "frame": bpy.context.scene.frame_current}


def test_swap_keys_the_hands_in_a_new_action_and_the_replacement_follows_the_dummy(setup, carry, direct):
    from hoikit import grasp

    s = setup
    captured = keys(bpy.data.actions["captured"])
    placed = world_vertices(s.replacement)
    bpy.ops.ed.undo_push(message="before the swap")
    assert bpy.ops.hoikit.swap_prop('EXEC_DEFAULT', True) == {'FINISHED'}  # True: an undo step, as from the UI
    assert s.armature.animation_data.action.name == "captured swap"
    assert keys(bpy.data.actions["captured"]) == captured
    swapped = keys(s.armature.animation_data.action)
    hands = [p for p in captured if any(f'"{b}"' in p[0] for b in grasp.hand_joint_names(s.names, "right"))]
    assert len(hands) == 16 * 4 and any(swapped[p] != captured[p] for p in hands)
    assert all(swapped[p] == captured[p] for p in captured if p not in hands)  # the rest copied as it was
    assert s.dummy.name in bpy.data.objects and s.dummy.hide_viewport and s.dummy.hide_render
    scene = bpy.context.scene
    assert scene.frame_current == FRAME_START
    # As is: at the frame it was placed, the new mesh is where the user put the cylinder.
    np.testing.assert_allclose(world_vertices(s.replacement), placed, atol=1e-5)
    grasped = direct.grasp_frames["right"]
    g = int(grasped[len(grasped) // 2])
    scene.frame_set(FRAME_START + g)
    np.testing.assert_allclose(np.array(s.replacement.matrix_world), np.array(s.dummy.matrix_world), atol=1e-5)
    bones = grasp.hand_joint_names(s.names, "right")
    idx = [s.names.index(b) for b in bones]
    assert hand_turn_deg(s.armature, bones, carry["poses"][g, idx]) > 2.0  # re-solved onto the cylinder
    assert hand_turn_deg(s.armature, bones, direct.poses[g, idx]) < 0.5  # as the core solved it
    scene.frame_set(FRAME_START)
    assert hand_turn_deg(s.armature, bones, carry["poses"][0, idx]) < 0.01  # far from the prop: as captured
    report = json.loads(s.body["hoikit_swap_report"])
    expected = direct.report
    assert abs(report["grasp_frames"] - expected["grasp_frames"]) <= 1
    for key, tolerance in (("penetration_depth_mm", 0.3), ("penetration_volume_cm3", 0.05), ("contact_ratio", 0.03),
                           ("targets_within_3mm", 0.03), ("largest_finger_change_deg", 0.5)):
        assert report[key] == pytest.approx(expected[key], abs=tolerance), key
    assert report["stable_ratio"] is None and report["action"] == "captured swap"
    name = s.armature.name
    bpy.ops.ed.undo()  # one step takes it all back (and frees the old Python references)
    armature, dummy = bpy.data.objects[name], bpy.data.objects["dummy"]
    assert armature.animation_data.action.name == "captured" and "captured swap" not in bpy.data.actions
    assert not dummy.hide_viewport and not bpy.data.objects["cylinder"].constraints
    assert bpy.data.objects["cylinder"].data.name == "cylinder"


class StubLayout:
    """Records what a panel draws (UILayout cannot be made headless)."""

    def __init__(self, texts):
        self.texts = texts

    def __getattr__(self, name):
        return lambda *args, **kwargs: self if name in ("column", "row", "box") else None

    def label(self, text="", **kwargs):
        self.texts.append(text)


def drive(addon, context, events=()):
    return drive_capture_job(addon.swapping.HOIKIT_OT_swap_prop, addon.swapping.SwapCapture(context), context, events)


def test_modal_swap_with_physics_reports_progress_and_stability(addon, setup):
    s = setup
    settings = bpy.context.scene.hoikit_swap
    settings.physics, settings.physics_every = True, 10
    bpy.context.scene.frame_set(5)
    fake, result = drive(addon, bpy.context, ['MOUSEMOVE'])  # other events wait for the swap
    assert result == {'FINISHED'}, fake.reports
    fractions = [f for _, f in fake.progress]
    assert fractions == sorted(fractions) and fake.progress[0][0] == "reading frames" and fractions[-1] == 1.0
    assert bpy.context.scene.frame_current == 5
    report = json.loads(s.body["hoikit_swap_report"])
    if report["stable_ratio"] is None:  # without pybullet
        assert report["physics_problem"]
    else:
        assert 0.0 <= report["stable_ratio"] <= 1.0
        assert len(report["stable_frames"]) == math.ceil(report["grasp_frames"] / 10)
    texts = []
    addon.swapping.HOIKIT_PT_swap.draw(types.SimpleNamespace(layout=StubLayout(texts)), bpy.context)
    assert texts == addon.swapping.report_lines(report)
    assert texts[0] == f"dummy → cylinder: {report['grasp_frames']} grasp frames"
    assert any(t.startswith("Physics: ") for t in texts) and any("Largest finger change" in t for t in texts)


def test_the_transfer_and_the_wrist_range_go_to_the_swap(addon, setup):
    settings = bpy.context.scene.hoikit_swap
    assert (settings.transfer, settings.wrist_range) == ('PATCHES', 0.0)  # the arms stay by default
    settings.transfer, settings.wrist_range = 'POINTS', 0.1
    chosen = addon.swapping.SwapCapture(bpy.context).settings
    assert chosen["transfer"] == "points" and chosen["wrist_range_rad"] == pytest.approx(0.1)


def test_escape_cancels_and_changes_nothing(addon, setup):
    before = state(setup)
    fake, result = drive(addon, bpy.context, ['ESC'])
    assert result == {'CANCELLED'} and fake.reports == [({'WARNING'}, "Swap cancelled; nothing was changed")]
    with pytest.raises(ValueError, match="cancelled"):
        fake.job.result()
    assert state(setup) == before


def fails(setup, match):
    before = state(setup)
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.hoikit.swap_prop()
    assert state(setup) == before


def test_a_failure_while_writing_takes_everything_back(addon, setup, monkeypatch):
    def broken(*args):
        raise RuntimeError("disk full")

    monkeypatch.setattr(addon.swapping, "store_report", broken)  # the last step, after all the others
    fails(setup, "Could not store the swap: disk full")


def test_open_replacement_is_refused(addon, setup):
    v, f = cylinder(closed=False)
    old = setup.replacement
    setup.replacement = addon.import_scene.create_rigid_mesh(bpy.context.scene.collection, "tube", v, f)
    setup.replacement.matrix_world = old.matrix_world
    bpy.context.scene.hoikit_swap.replacement = setup.replacement
    fails(setup, "open or non-manifold")


def test_non_mesh_replacement_is_refused(setup):
    empty = bpy.data.objects.new("empty", None)
    bpy.context.scene.collection.objects.link(empty)
    bpy.context.scene.hoikit_swap.replacement = empty  # the panel offers meshes only; scripts can set any
    setup.replacement = empty
    fails(setup, "must be a mesh object")


def test_take_without_a_grasp_is_refused(setup):
    setup.dummy.delta_location = (1.0, 0.0, 0.0)  # the box 1 m away from the hand all along
    bpy.context.scene.hoikit_swap.align = 'BOUNDS'  # the cylinder on it wherever it is
    fails(setup, "no frame has a hand holding the dummy")


def test_grip_method_needs_its_checkpoints_and_an_smplx_body(addon, setup, preferences, tmp_path, monkeypatch):
    import hashlib

    from grip_fixtures import write_assets_folder
    from hoikit import checkpoints

    import hoikit

    bpy.context.scene.hoikit_swap.method = 'GRIP'
    preferences.checkpoints_dir = ""
    fails(setup, "Checkpoints folder")
    folder = write_assets_folder(tmp_path, hoikit.open_body())
    preferences.checkpoints_dir = str(folder)
    fails(setup, "verts_ids_0512.npy \\(wrong\\)")  # not the official constant files
    md5 = {p.name: hashlib.md5(p.read_bytes()).hexdigest() for p in (folder / "consts").iterdir()}
    monkeypatch.setattr(checkpoints, "CONSTANTS", tuple((n, w, f, md5.get(n, m)) for n, w, f, m in checkpoints.CONSTANTS))
    addon.gripping._assets.clear()
    fails(setup, "needs an SMPL-X body")  # the open body here; GRIP's swap on SMPL-X: test_swap.py
