"""Blender "Compute contacts": a hoikit body and a keyed box over the frame range. The stored
per-frame contact is checked against an independent path (Blender's own deformed mesh and the
box's world vertices, annotated frame by frame); colour attributes, grasp markers, scrubbing
after save and reload, export, failures that leave the scene unchanged, undo."""
import json

import numpy as np
import pytest

from bpy_support import addon, datablock_counts, evaluated_vertices, scene  # noqa: F401  (fixtures)

bpy = pytest.importorskip("bpy")

FRAMES = (1, 6)
HAND_FRAMES = (3, 4, 5)  # the box around the fingertips, lifted 0.5 m from its start


def world_vertices(obj):
    m = np.asarray(obj.matrix_world, dtype=np.float64)
    co = np.empty(3 * len(obj.data.vertices), dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    return (co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)


def colors(obj, name):
    data = np.empty(4 * len(obj.data.vertices), dtype=np.float32)
    obj.data.color_attributes[name].data.foreach_get("color", data)
    return data.reshape(-1, 4)


def red(obj, name):
    import hoikit.contact

    return np.all(np.isclose(colors(obj, name), hoikit.contact.CONTACT_COLOR), axis=1)


@pytest.fixture
def setup(scene):
    """The open body and a 6 cm box keyed (CONSTANT) far below, around the fingertip, above."""
    bpy.ops.hoikit.add_body(source='OPEN')
    armature = bpy.context.active_object
    body = next(c for c in armature.children if c.type == 'MESH')
    v = evaluated_vertices(body)
    tip = v[np.argmin(v[:, 0])]
    hand = tip + [0.02, 0.0, 0.0]
    bpy.ops.mesh.primitive_cube_add(size=0.06, location=tuple(hand))
    box = bpy.context.active_object
    for frame, offset in ((1, (0, 0, -0.5)), (2, (0, 0, -0.5)), (3, (0, 0, 0)), (5, (0, 0, 0)), (6, (0, 0, 0.3))):
        box.location = tuple(hand + offset)
        box.keyframe_insert("location", frame=frame)
    action = box.animation_data.action
    curves = action.layers[0].strips[0].channelbag(box.animation_data.action_slot).fcurves if hasattr(action, "layers") else action.fcurves
    for curve in curves:
        for key in curve.keyframe_points:
            key.interpolation = 'CONSTANT'
    scene.frame_start, scene.frame_end = FRAMES
    scene.frame_set(FRAMES[0])
    scene.hoikit_contacts.object = box
    bpy.context.view_layer.objects.active = armature
    return armature, body, box


def reference(body, box):
    """Per frame: body/object contact of Blender's deformed body against the box, in world space."""
    import hoikit
    from hoikit import contact

    parts = contact.body_parts(hoikit.open_body())
    faces = hoikit.open_body().faces
    box_faces = np.array([t.vertices[:] for t in box.data.loop_triangles])
    out = {}
    for frame in range(FRAMES[0], FRAMES[1] + 1):
        bpy.context.scene.frame_set(frame)
        out[frame] = contact.annotate_frame(evaluated_vertices(body), faces, parts, world_vertices(box), box_faces)
    return out


def stored(obj, frame):
    start, offsets, indices = obj["hoikit_contacts_frame_start"], obj["hoikit_contacts_offsets"], obj["hoikit_contacts_indices"]
    f = frame - start
    return set(indices[offsets[f]:offsets[f + 1]])


def test_compute_contacts_stores_results_that_match_blender_geometry(setup):
    armature, body, box = setup
    scene = bpy.context.scene
    assert bpy.ops.hoikit.compute_contacts() == {'FINISHED'}
    assert scene.frame_current == FRAMES[0]
    box.data.calc_loop_triangles()
    ref = reference(body, box)
    for frame, want in ref.items():
        got_body, got_box = stored(body, frame), stored(box, frame)
        assert len(got_body ^ set(want.body.tolist())) <= max(2, len(want.body) // 50), frame
        assert len(got_box ^ set(want.object.tolist())) <= 1, frame
        assert (len(got_body) > 0) == (frame in HAND_FRAMES)
    report = json.loads(body["hoikit_contacts_report"])
    counts = report["per_frame"]["body_contacts"]
    assert all(c >= 50 for c, frame in zip(counts, range(1, 7)) if frame in HAND_FRAMES)
    assert report["grasps"] == [{"start": 2, "end": 4, "start_s": 2 / 24, "end_s": 4 / 24}]
    markers = sorted((m.frame, m.name) for m in scene.timeline_markers)
    assert markers == [(3, "hoikit: grasp start"), (5, "hoikit: release")]
    # Heatmap: coloured exactly where some frame had contact; the viewport shows it.
    heat = np.zeros(len(body.data.vertices), int)
    for frame in range(FRAMES[0], FRAMES[1] + 1):
        heat[list(stored(body, frame))] += 1
    grey = np.all(np.isclose(colors(body, "hoikit_contact_heatmap")[:, :3], 0.8), axis=1)
    np.testing.assert_array_equal(~grey, heat > 0)
    assert body.data.color_attributes.active_color_name == "hoikit_contact_heatmap"
    # Scrubbing: the current-frame attribute follows the stored contact.
    for frame in (4, 2, 5):
        scene.frame_set(frame)
        np.testing.assert_array_equal(np.flatnonzero(red(body, "hoikit_contact_frame")), sorted(stored(body, frame)))
        np.testing.assert_array_equal(np.flatnonzero(red(box, "hoikit_contact_frame")), sorted(stored(box, frame)))
    scene.hoikit_contacts.display = 'FRAME'
    assert body.data.color_attributes.active_color_name == "hoikit_contact_frame"


def test_scrubbing_works_after_save_and_reload(setup, tmp_path):
    armature, body, box = setup
    bpy.ops.hoikit.compute_contacts()
    want = {frame: sorted(stored(body, frame)) for frame in (1, 4)}
    name, path = body.name, tmp_path / "contacts.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    body = bpy.data.objects[name]
    for frame in (4, 1):
        bpy.context.scene.frame_set(frame)
        np.testing.assert_array_equal(np.flatnonzero(red(body, "hoikit_contact_frame")), want[frame])
    assert len(want[4]) > 0 and len(want[1]) == 0


def test_export_json_and_csv(setup, tmp_path):
    armature, body, box = setup
    bpy.ops.hoikit.compute_contacts()
    bpy.ops.hoikit.export_contacts(filepath=str(tmp_path / "c.json"), format='JSON')
    bpy.ops.hoikit.export_contacts(filepath=str(tmp_path / "c.csv"), format='CSV')
    report = json.loads((tmp_path / "c.json").read_text())
    assert report == json.loads(body["hoikit_contacts_report"])
    assert set(report["metrics"]) >= {"penetration_depth_max_m", "penetration_volume_max_cm3", "foot_sliding"}
    rows = (tmp_path / "c.csv").read_text().splitlines()
    assert len(rows) == 7 and [int(r.split(",")[2]) for r in rows[1:]] == report["per_frame"]["body_contacts"]


def test_a_missing_model_file_leaves_the_scene_unchanged(setup):
    armature, body, box = setup
    for obj in (armature, body):
        obj["hoikit_kind"], obj["hoikit_path"] = "smplx", "/nonexistent/SMPLX_NEUTRAL.npz"
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="SMPLX_NEUTRAL.npz"):
        bpy.ops.hoikit.compute_contacts()
    assert datablock_counts() == before and len(bpy.context.scene.timeline_markers) == 0
    assert "hoikit_contact_heatmap" not in body.data.color_attributes and "hoikit_contacts_report" not in body


def test_a_failure_while_storing_is_taken_back(addon, setup, monkeypatch):
    armature, body, box = setup
    contacts = addon.contacts

    def broken(result):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(contacts, "grasp_markers", broken)
    with pytest.raises(RuntimeError, match="simulated failure"):
        bpy.ops.hoikit.compute_contacts()
    for obj in (body, box):
        assert "hoikit_contact_heatmap" not in obj.data.color_attributes
        assert "hoikit_contacts_offsets" not in obj
    assert len(bpy.context.scene.timeline_markers) == 0


def test_an_empty_object_warns_and_finds_no_contact(setup, capsys):
    armature, body, box = setup
    empty = bpy.data.objects.new("empty_mesh", bpy.data.meshes.new("empty_mesh"))
    bpy.context.scene.collection.objects.link(empty)
    bpy.context.scene.hoikit_contacts.object = empty
    assert bpy.ops.hoikit.compute_contacts() == {'FINISHED'}
    assert "no triangles" in capsys.readouterr().out
    report = json.loads(body["hoikit_contacts_report"])
    assert sum(report["per_frame"]["body_contacts"]) == 0 and report["grasps"] == []
    assert all(np.isfinite(report["per_frame"]["lift_m"]))


def test_needs_a_body_and_an_object(setup):
    armature, body, box = setup
    assert bpy.ops.hoikit.compute_contacts.poll()
    bpy.context.scene.hoikit_contacts.object = None
    assert not bpy.ops.hoikit.compute_contacts.poll()
    bpy.context.scene.hoikit_contacts.object = box
    bpy.context.view_layer.objects.active = box
    assert not bpy.ops.hoikit.compute_contacts.poll()
    assert not bpy.ops.hoikit.export_contacts.poll()


def test_invoke_blocks_headless_and_undo_takes_it_back(setup):
    armature, body, box = setup
    bpy.ops.ed.undo_push(message="before contacts")
    assert bpy.ops.hoikit.compute_contacts('INVOKE_DEFAULT', True) == {'FINISHED'}
    assert "hoikit_contacts_report" in body
    name = body.name
    bpy.ops.ed.undo()
    body = bpy.data.objects[name]
    assert "hoikit_contacts_report" not in body and "hoikit_contact_heatmap" not in body.data.color_attributes


def test_modal_steps_read_frames_in_ticks_then_poll_the_job(addon, setup):
    """The UI path, driven tick by tick (headless Blender has no event loop to run it)."""
    import time
    import types

    armature, body, box = setup
    contacts, op = addon.contacts, addon.contacts.HOIKIT_OT_compute_contacts
    bpy.context.scene.frame_set(2)
    fake = types.SimpleNamespace(capture=contacts.Capture(bpy.context), job=None, progress=[])
    fake.show_progress = lambda context, what, steps: fake.progress.append((what, steps))
    fake.stop = lambda context: None
    fake.finish = lambda capture, result: (contacts.write_results(capture, result), {'FINISHED'})[1]
    ticks = 0
    while (state := op.step(fake, bpy.context)) == {'RUNNING_MODAL'}:
        ticks += 1
        time.sleep(0.01)
    assert state == {'FINISHED'} and ticks >= 1
    assert fake.progress[0] == ("Reading frames", min(contacts.FRAMES_PER_TICK, 6))
    assert bpy.context.scene.frame_current == 2  # the frame the user was on
    assert json.loads(body["hoikit_contacts_report"])["per_frame"]["body_contacts"][3] > 0
