"""Blender: "Fit body to markers", "Fit object to markers" and "Save layout from selection" on
imported C3D marker armatures (headless: the operators block). Results are checked in the
evaluated scene against the marker bones' world positions, and the user's data against its state
before the operator ran."""
import json

import numpy as np
import pytest

from bpy_support import addon, add_body, datablock_counts, evaluated_vertices, scene  # noqa: F401

bpy = pytest.importorskip("bpy")

CMU = "c3d/cmu_02_05.c3d"
BOX = "c3d/ezc3d_vicon_nexus_box_prop.c3d"
ART_TOOLS = "c3d/c3dorg_art_human_tools_int16.c3d"


def import_markers(path):
    assert bpy.ops.hoikit.import_c3d(filepath=str(path)) == {'FINISHED'}
    return bpy.context.active_object


def key_counts(addon, obj):
    """(data path, index) → key count of every F-curve animating obj."""
    return {(fc.data_path, fc.array_index): len(fc.keyframe_points) for fc in addon.fitting.action_fcurves(obj)}


def marker_world(armature, labels):
    matrix = np.asarray(armature.matrix_world, dtype=np.float64)
    heads = np.array([armature.pose.bones[label].head[:] for label in labels], dtype=np.float64)
    return heads @ matrix[:3, :3].T + matrix[:3, 3]


def test_markers_read_back_from_the_armature_keys(addon, scene, data_dir):
    import hoikit
    from hoikit.animation import c3d_points_m

    markers = import_markers(data_dir / BOX)
    frames, labels, subjects, positions = addon.fitting.marker_samples(markers)
    c3d = hoikit.read_c3d(data_dir / BOX)
    np.testing.assert_array_equal(frames, np.arange(1, 581))
    assert labels == c3d.labels and subjects == c3d.subjects
    np.testing.assert_allclose(positions, c3d_points_m(c3d), atol=1e-6, equal_nan=True)


def test_fit_body_to_cmu_markers(addon, scene, data_dir):
    pytest.importorskip("hoikit.fit")
    markers = import_markers(data_dir / CMU)
    markers.location = (0.5, -0.25, 0.0)  # the body must follow the markers' object
    before = key_counts(addon, markers)
    assert bpy.ops.hoikit.fit_body(layout_name="cmu41") == {'FINISHED'}
    body = bpy.context.active_object
    mesh_obj = next(c for c in body.children if c.type == 'MESH')
    assert body.parent == markers and body["hoikit_fit_of"] == markers.name
    assert body.animation_data.action != markers.animation_data.action
    assert key_counts(addon, markers) == before  # the user's animation is untouched
    stats = body["hoikit_residual_stats_mm"]
    assert len(stats) == 41 and np.median([v[0] for v in stats.values()]) < 15.0
    scene_markers = [b.name for b in markers.data.bones]
    for frame in (1, 900, 1854):
        scene.frame_set(frame)
        seen = [label for label in scene_markers if markers.pose.bones[label].scale[0] > 0.5]
        points = marker_world(markers, seen)
        verts = evaluated_vertices(mesh_obj)
        # Markers ride on the skin: each is a few centimetres at most from the fitted surface.
        nearest = np.array([np.min(np.linalg.norm(verts - p, axis=1)) for p in points])
        assert np.median(nearest) < 0.02, (frame, np.median(nearest))
        # The animated residual property holds this frame's values (mm, −1 when unseen).
        now = np.asarray(body["hoikit_residual_mm"])
        assert now.shape == (41,) and np.nanmedian(now[now >= 0]) < 20.0


def test_cancelled_or_failed_body_fit_leaves_nothing(scene, data_dir, tmp_path, monkeypatch):
    fit = pytest.importorskip("hoikit.fit")
    markers = import_markers(data_dir / CMU)
    counts = datablock_counts()
    original = fit.start_fit_body

    def cancelled(*args, **kwargs):
        job = original(*args, **kwargs)
        job.cancel()
        return job

    monkeypatch.setattr(fit, "start_fit_body", cancelled)
    assert bpy.ops.hoikit.fit_body(layout_name="cmu41") == {'CANCELLED'}
    assert datablock_counts() == counts and bpy.context.active_object == markers
    monkeypatch.setattr(fit, "start_fit_body", original)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"format": "hoikit-marker-layout", "version": 1, "name": "other",
                                 "model": {"kind": "smplx", "vertices": 10475},
                                 "markers": [{"label": "LFHD", "vertex": 1}]}))
    with pytest.raises(RuntimeError, match="other.json: the layout is for a smplx model"):
        bpy.ops.hoikit.fit_body(layout_name='FILE', layout_file=str(other))
    assert datablock_counts() == counts


def rigid_world(obj, reference):
    matrix = np.asarray(obj.matrix_world, dtype=np.float64)
    return reference @ matrix[:3, :3].T + matrix[:3, 3]


@pytest.mark.parametrize("path, options, count", [
    (BOX, {"source": 'SUBJECT', "subject": "boite"}, 8),
    (ART_TOOLS, {"source": 'ART', "art_body": "TOOL1"}, 3),
])
def test_fit_object_to_markers(addon, scene, data_dir, path, options, count):
    import hoikit
    from hoikit import rigid
    from hoikit.animation import c3d_points_m

    markers = import_markers(data_dir / path)
    markers.rotation_euler = (0.0, 0.0, 0.7)
    before = key_counts(addon, markers)
    assert bpy.ops.hoikit.fit_object(**options) == {'FINISHED'}
    obj = bpy.context.active_object
    assert obj.type == 'EMPTY' and obj.parent == markers and key_counts(addon, markers) == before
    labels = list(obj["hoikit_fit_labels"])
    assert len(labels) == count
    c3d = hoikit.read_c3d(data_dir / path)
    ids = [c3d.labels.index(label) for label in labels]
    reference = rigid.fit_rigid(c3d_points_m(c3d)[:, ids], axes=(0, 1, 2) if count == 3 else None).reference
    for frame in (1, 250, 500):
        scene.frame_set(frame)
        error = np.linalg.norm(rigid_world(obj, reference) - marker_world(markers, labels), axis=1)
        assert error.max() < 0.003, (frame, error)
    assert max(v[1] for v in obj["hoikit_residual_stats_mm"].values()) < 2.0


def test_fit_object_bad_selection_is_reported(scene, data_dir):
    import_markers(data_dir / BOX)
    counts = datablock_counts()
    with pytest.raises(RuntimeError, match="no subject 'nobody'"):
        bpy.ops.hoikit.fit_object(source='SUBJECT', subject="nobody")
    with pytest.raises(RuntimeError, match="no marker bones selected"):
        bpy.ops.hoikit.fit_object(source='SELECTED')
    assert datablock_counts() == counts


def test_save_layout_from_vertex_groups(scene, tmp_path):
    import hoikit.layouts

    _, mesh_obj = add_body(source='OPEN')
    for label, vertex in (("LFHD", 1200), ("C7", 345), ("RTOE", 9000)):
        mesh_obj.vertex_groups.new(name=label).add([vertex], 1.0, 'REPLACE')
    bpy.context.view_layer.objects.active = mesh_obj
    path = tmp_path / "mine.json"
    assert bpy.ops.hoikit.save_layout(filepath=str(path), mode='GROUPS', offset_mm=9.5) == {'FINISHED'}
    layout = hoikit.layouts.load(path)
    assert {m.label: m.vertex for m in layout.markers} == {"LFHD": 1200, "C7": 345, "RTOE": 9000}
    assert (layout.model_kind, layout.num_vertices) == ("open", 13380)
    assert layout.default_offset_m == pytest.approx(0.0095)
    layout.check(hoikit.open_body())


def test_save_layout_from_selection_order(scene, data_dir, tmp_path):
    import bmesh
    import hoikit.layouts

    markers = import_markers(data_dir / BOX)
    _, mesh_obj = add_body(source='OPEN')
    bpy.context.view_layer.objects.active = mesh_obj
    bpy.ops.object.mode_set(mode='EDIT')
    edit = bmesh.from_edit_mesh(mesh_obj.data)
    edit.verts.ensure_lookup_table()
    for index in (10, 20, 30):
        edit.verts[index].select = True
        edit.select_history.add(edit.verts[index])
    bmesh.update_edit_mesh(mesh_obj.data)
    path = tmp_path / "order.json"
    assert bpy.ops.hoikit.save_layout(filepath=str(path), mode='ORDER', markers_name=markers.name) == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    layout = hoikit.layouts.load(path)
    labels = [b.name for b in markers.data.bones][:3]
    assert [(m.label, m.vertex) for m in layout.markers] == list(zip(labels, (10, 20, 30)))


def test_fit_object_from_selected_bones(scene, data_dir):
    markers = import_markers(data_dir / BOX)
    chosen = ["gauche_ext", "droite_int", "avant_droit", "arriere_gauche"]
    for bone in markers.pose.bones:
        # PoseBone.select is new in 4.4/5.0; before that selection lives on the Bone.
        (bone if hasattr(bone, "select") else bone.bone).select = bone.name in chosen
    assert bpy.ops.hoikit.fit_object(source='SELECTED', outlier_mm=0.0) == {'FINISHED'}
    obj = bpy.context.active_object
    assert list(obj["hoikit_fit_labels"]) == chosen
    assert max(v[2] for v in obj["hoikit_residual_stats_mm"].values()) < 3.0


class StubLayout:
    """Records what a panel draws (UILayout cannot be made headless)."""

    def __init__(self, texts):
        self.texts, self.alert = texts, False

    def __getattr__(self, name):  # column, row, box, operator, prop: all nest or record
        return lambda *args, **kwargs: self if name in ("column", "row", "box") else None

    def label(self, text="", **kwargs):
        self.texts.append(text)


def test_panel_lists_residuals_worst_first(addon, scene, data_dir):
    import_markers(data_dir / BOX)
    assert bpy.ops.hoikit.fit_object(source='SUBJECT', subject="boite") == {'FINISHED'}
    obj = bpy.context.active_object
    scene.frame_set(10)
    texts = []
    panel = addon.fitting.HOIKIT_PT_fitting
    panel.draw(type("Panel", (), {"layout": StubLayout(texts)})(), bpy.context)
    stats = obj["hoikit_residual_stats_mm"]
    worst = max(stats.keys(), key=lambda k: stats[k][1])
    rows = texts[texts.index("max") + 1:]
    assert rows[0] == worst and len(rows) == 5 * len(stats)
    current = obj["hoikit_residual_mm"][list(obj["hoikit_fit_labels"]).index(worst)]
    assert rows[1] == f"{current:.1f}"
    import hoikit
    from hoikit import rigid
    from hoikit.animation import c3d_points_m

    c3d = hoikit.read_c3d(data_dir / BOX)
    ids = [c3d.labels.index(label) for label in obj["hoikit_fit_labels"]]
    expected = rigid.fit_rigid(c3d_points_m(c3d)[:, ids], outlier_distance=0.02).residuals[9] * 1000
    np.testing.assert_allclose(np.asarray(obj["hoikit_residual_mm"]), expected, atol=1e-3)


# ------------------------------------------------------------------------ skeleton fits

CMU_BVH = "bvh/cmu_01_01.bvh"
CMU_SCALE = 0.056444  # metres per CMU skeleton unit (the shipped cmu profile)
# BVH joint → body joint, where both skeletons put the joint centre within a few millimetres.
CHECKED = {"LeftLeg": "left_knee", "RightFoot": "right_ankle", "Head": "head", "LeftHand": "left_wrist"}


def bone_world(armature, names):
    matrix = np.asarray(armature.matrix_world, dtype=np.float64)
    heads = np.array([armature.pose.bones[n].head[:] for n in names], dtype=np.float64)
    return heads @ matrix[:3, :3].T + matrix[:3, 3]


def joint_gaps_vs_fit_errors(skeleton, body, frames):
    """Per checked joint and frame: (world distance between the BVH joint and the body joint,
    the fit's own error for it as stored on the body), both in the skeleton's units."""
    labels = list(body["hoikit_fit_labels"])
    gaps, errors = [], []
    for frame in frames:
        bpy.context.scene.frame_set(frame)
        bpy.context.view_layer.update()
        gaps.append(np.linalg.norm(bone_world(skeleton, list(CHECKED)) - bone_world(body, list(CHECKED.values())), axis=1))
        errors.append([body["hoikit_residual_mm"][labels.index(n)] / 1000.0 for n in CHECKED])
    return np.array(gaps), np.array(errors)


@pytest.mark.parametrize("scale, up", [(CMU_SCALE, "y"), (1.0, "z")])
def test_fit_body_to_bvh_skeleton(addon, scene, data_dir, tmp_path, scale, up):
    pytest.importorskip("hoikit.fit")
    assert bpy.ops.hoikit.import_bvh(filepath=str(data_dir / CMU_BVH), scale=scale,
                                     up_axis=up.upper()) == {'FINISHED'}
    skeleton = bpy.context.active_object
    skeleton.location = (0.3, 0.2, 0.0)  # the body must follow the skeleton's object
    before = key_counts(addon, skeleton)
    options = {}
    if up == "z":  # the same file, declared Z-up both at import and in the profile
        profile = json.loads((addon.fitting.importers.hoikit_module("skeletons")._SHIPPED / "cmu.json").read_text())
        (tmp_path / "cmu_z.json").write_text(json.dumps({**profile, "up": "z"}))
        options = {"skeleton": 'FILE', "skeleton_file": str(tmp_path / "cmu_z.json")}
    assert bpy.ops.hoikit.fit_skeleton(**options) == {'FINISHED'}
    body = bpy.context.active_object
    assert body.parent == skeleton and body["hoikit_fit_of"] == skeleton.name
    assert key_counts(addon, skeleton) == before  # the user's animation is untouched
    stats = body["hoikit_residual_stats_mm"]
    assert len(stats) == 16 and np.median([v[0] for v in stats.values()]) < 6.0
    # In the scene: the body's joints are as far from the BVH joints as the fit says (so the body
    # is placed, scaled and keyed right), and that is close.
    gaps, errors = joint_gaps_vs_fit_errors(skeleton, body, (1, 900, 2700))
    gaps *= CMU_SCALE / scale  # skeleton units → metres
    np.testing.assert_allclose(gaps, errors, atol=5e-4)
    assert np.median(gaps) < 0.006


def test_fit_skeleton_bad_profile_reports_and_creates_nothing(addon, scene, data_dir, tmp_path):
    assert bpy.ops.hoikit.import_bvh(filepath=str(data_dir / CMU_BVH), scale=CMU_SCALE) == {'FINISHED'}
    bad = tmp_path / "bad.json"
    bad.write_text('{"joints": {"Nothing": "pelvis"}}')
    before = datablock_counts()
    with pytest.raises(RuntimeError, match="only 0 targets are mapped|0 of"):
        bpy.ops.hoikit.fit_skeleton(skeleton='FILE', skeleton_file=str(bad))
    assert datablock_counts() == before


# ------------------------------------------------------- the modal loop (no window headless)

class FakeWindowManager:
    def __init__(self):
        self.progress, self.timers, self.ended = [], 0, False

    def event_timer_add(self, step, window=None):
        self.timers += 1
        return "timer"

    def event_timer_remove(self, timer):
        self.timers -= 1

    def progress_begin(self, lo, hi):
        pass

    def progress_update(self, value):
        self.progress.append(value)

    def progress_end(self):
        self.ended = True

    def modal_handler_add(self, op):
        pass


class FakeWorkspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


def modal_run(addon, data_dir, events):
    """Drive FitJobModal's modal() as Blender's event loop would, on a real skeleton-fit job:
    `events` first, then timer ticks until the operator leaves the modal state."""
    import types

    import hoikit
    from hoikit import fit

    class Probe(addon.fitting.FitJobModal):
        reports, finished = [], []

        def report(self, kind, text):
            self.reports.append((kind, text))

        def fitting_what(self):
            return "probe"

        def finish(self, context, result):
            self.finished.append(result)
            return {'FINISHED'}

    bvh = hoikit.read_bvh(data_dir / CMU_BVH)
    targets = (bvh.world_positions(0, 600) * CMU_SCALE).astype(np.float32)
    op = Probe()
    op.armature = types.SimpleNamespace(name="skeleton")
    op.job = fit.start_fit_joints(hoikit.open_body(), targets, list(bvh.joint_names),
                                  addon.fitting.importers.hoikit_module("skeletons").load("cmu").joints)
    context = types.SimpleNamespace(window_manager=FakeWindowManager(), workspace=FakeWorkspace(), window="win")
    op.start_modal(context)
    for kind in events:
        assert op.modal(context, types.SimpleNamespace(type=kind)) == {'RUNNING_MODAL'}
    for _ in range(2000):
        state = op.modal(context, types.SimpleNamespace(type='TIMER'))
        if state != {'RUNNING_MODAL'}:
            return op, context, state
        __import__("time").sleep(0.005)
    raise AssertionError("the fit never finished")


def test_modal_fit_reports_progress_and_finishes(addon, scene, data_dir):
    pytest.importorskip("hoikit.fit")
    op, context, state = modal_run(addon, data_dir, ['MOUSEMOVE'])
    wm = context.window_manager
    assert state == {'FINISHED'} and len(op.finished) == 1 and op.finished[0].poses.shape == (600, 55, 3)
    assert wm.progress == sorted(wm.progress) and wm.progress[-1] == 1000  # monotonic, to the end
    assert wm.timers == 0 and wm.ended and context.workspace.status[-1] is None  # status bar restored
    assert all("fitting probe" in s for s in context.workspace.status[:-1])


def test_modal_fit_escape_cancels_and_builds_nothing(addon, scene, data_dir):
    pytest.importorskip("hoikit.fit")
    op, context, state = modal_run(addon, data_dir, ['ESC'])
    assert state == {'CANCELLED'} and op.finished == []
    assert op.reports == [({'WARNING'}, "Fit cancelled: nothing was created")]
    assert context.window_manager.timers == 0 and context.window_manager.ended


CMU_01_01 = "c3d/cmu_01_01.c3d"
BODY_JOINTS = ("pelvis", "spine1", "spine2", "spine3", "neck", "head", "left_hip", "right_knee", "left_ankle",
               "left_shoulder", "right_elbow", "left_wrist")


def test_fit_body_on_cmu_01_01_is_the_command_line_fit(addon, scene, data_dir, tmp_path):
    """Issue 10: Blender's "Fit body to markers" on the imported 01_01 capture is the same fit as
    `hoikit fit` (one code path): the body's joints in the scene are the command line's, frame by
    frame, so every number of `hoikit compare` holds for the Blender result too."""
    import hoikit
    from hoikit import cli, compare

    markers = import_markers(data_dir / CMU_01_01)
    assert bpy.ops.hoikit.fit_body(layout_name="cmu41") == {'FINISHED'}
    body = bpy.context.active_object
    out = tmp_path / "fit.npz"
    assert cli.main(["fit", str(data_dir / CMU_01_01), "--layout", "cmu41", "--out", str(out)]) == 0
    fit, _ = compare.fit_skeletal(out, hoikit.open_body())
    for frame in (1, 1376, 2751):  # scene frame f is capture frame f − 1
        scene.frame_set(frame)
        bpy.context.view_layer.update()
        gap = np.linalg.norm(bone_world(body, BODY_JOINTS) - fit.positions[frame - 1, [fit.index(n) for n in BODY_JOINTS]],
                             axis=1)
        assert gap.max() < 1e-3, (frame, dict(zip(BODY_JOINTS, np.round(gap * 1e3, 2))))
    assert markers.name == body["hoikit_fit_of"]
