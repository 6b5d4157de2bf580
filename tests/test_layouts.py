"""Marker layouts (hoikit.layouts, docs/layouts.md): the file format, label matching, the shipped
layouts' anatomy on their bodies, and the capture-world ↔ model bridge used by body fits.
Geometry is checked against numpy written here (area-weighted normals, axis swaps, LBS through
the model's own forward pass as the independent side of the world transform)."""
import json

import numpy as np
import pytest

import hoikit
from hoikit import layouts
from hoikit.animation import c3d_points_m

CMU_C3D = "c3d/cmu_02_05.c3d"
PIG_C3D = "c3d/pycgm_plugingait_fullbody_movement.c3d"
BOX_C3D = "c3d/ezc3d_vicon_nexus_box_prop.c3d"


def tetra_layout(**edits):
    data = {"format": "hoikit-marker-layout", "version": 1, "name": "tetra",
            "model": {"kind": "mesh", "vertices": 4}, "default_offset_m": 0.01,
            "markers": [{"label": "A", "vertex": 1},
                        {"label": "B", "face": 1, "barycentric": [0.2, 0.7, 0.1], "offset_m": 0.0},
                        {"label": "RBAK", "vertex": 3, "aliases": ["RBAC"], "part": "torso"}]}
    data.update(edits)
    return data


TETRA_VERTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int32)


def vertex_normals(verts, faces):
    """Area-weighted vertex normals (sum of face cross products, normalised)."""
    n = np.zeros_like(verts, dtype=np.float64)
    cross = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    for k in range(3):
        np.add.at(n, faces[:, k], cross)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


# ----------------------------------------------------------------------------- the format

def test_round_trip_and_one_marker_per_line(tmp_path):
    layout = layouts.from_dict(tetra_layout(), "tetra.json")
    path = layout.save(tmp_path / "t.json")
    text = path.read_text()
    assert sum('"label"' in line for line in text.splitlines()) == 3
    again = layouts.load(path)
    assert again.to_dict() == layout.to_dict() == json.loads(text)
    assert again.labels == ["A", "B", "RBAK"] and again.model_kind == "mesh" and again.num_vertices == 4
    a, b, rbak = again.markers
    assert (a.vertex, a.face, a.offset_m) == (1, None, pytest.approx(0.01))
    assert (b.vertex, b.face, b.barycentric, b.offset_m) == (None, 1, pytest.approx((0.2, 0.7, 0.1)), 0.0)
    assert (rbak.part, rbak.aliases) == ("torso", ("RBAC",))


def test_surface_points_follow_vertex_normals_and_barycentrics():
    layout = layouts.from_dict(tetra_layout())
    points = layout.surface_points(TETRA_VERTS, TETRA_FACES)
    normals = vertex_normals(TETRA_VERTS, TETRA_FACES)
    np.testing.assert_allclose(points[0], TETRA_VERTS[1] + 0.01 * normals[1], atol=1e-6)
    np.testing.assert_allclose(points[1], 0.2 * TETRA_VERTS[0] + 0.7 * TETRA_VERTS[1] + 0.1 * TETRA_VERTS[3], atol=1e-6)
    np.testing.assert_allclose(points[2], TETRA_VERTS[3] + 0.01 * normals[3], atol=1e-6)


def test_matching_ignores_prefix_and_case_and_reports_the_rest():
    layout = layouts.from_dict(tetra_layout())
    match = layout.match(["Sub:a", "sub:rbac", "X:B", "ghost", "Other:A"])
    assert match.layout_index == [0, 2, 1, None, None]
    assert (match.unknown, match.duplicate, match.missing) == (["ghost"], ["Other:A"], [])
    assert match.capture_indices == [0, 1, 2] and match.marker_indices == [0, 2, 1]
    assert "unknown (ignored): ghost" in match.report()
    assert layout.match(["A"]).missing == ["B", "RBAK"]


@pytest.mark.parametrize("edit, message", [
    ({"format": "x"}, "format is 'x'"),
    ({"version": 2}, "version 2 is not supported"),
    ({"default_offset_m": 9.5}, "did you write mm"),
    ({"markers": [{"label": "A"}]}, "marker 'A': give either 'vertex' or 'face'"),
    ({"markers": [{"label": "A", "face": 0}]}, "needs its 'barycentric'"),
    ({"markers": [{"label": "A", "face": 0, "barycentric": [0.5, 0.6, 0]}]}, "sum to 1"),
    ({"markers": [{"label": "A", "vertex": 0}, {"label": "a", "vertex": 1}]}, "already used by marker 'A'"),
    ({"markers": [{"label": "A", "vertex": 0, "ofset_m": 0}]}, "unknown field `ofset_m`"),
])
def test_bad_layouts_name_the_file_and_the_problem(edit, message):
    with pytest.raises(ValueError, match=message) as err:
        layouts.from_dict(tetra_layout(**edit), "mine.json")
    assert str(err.value).startswith("mine.json: ")


def test_a_layout_for_another_model_is_refused():
    body = hoikit.open_body()
    with pytest.raises(ValueError, match=r"tetra.json: the layout is for a mesh model with 4 vertices; "
                                         r"this model has 13380"):
        layouts.from_dict(tetra_layout(), "tetra.json").check(body)
    far = tetra_layout(model={"kind": "open", "vertices": 13380},
                       markers=[{"label": "A", "vertex": 13380}])
    with pytest.raises(ValueError, match="marker 'A' names vertex 13380; the model has 13380 vertices"):
        layouts.from_dict(far, "far.json").specs(body)


def test_load_by_name_or_path_and_clear_errors(tmp_path):
    assert set(layouts.available()) >= {"cmu41", "plugin_gait39", "testbody_dense", "testbody_small_dense"}
    with pytest.raises(ValueError, match=r"nope: no such layout \(shipped: cmu41"):
        layouts.load("nope")
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "hoikit-marker-layout", "version": 1,')
    with pytest.raises(ValueError, match=f"{broken}: not a valid layout"):
        layouts.load(broken)


# ------------------------------------------------------------------------ shipped layouts

def test_cmu_and_plugin_gait_layouts_match_their_real_captures(data_dir):
    cmu = hoikit.read_c3d(data_dir / CMU_C3D)
    match = layouts.load("cmu41").match(cmu.labels)
    assert len(match.capture_indices) == 41 and not match.unknown and not match.missing
    pig = hoikit.read_c3d(data_dir / PIG_C3D)
    match = layouts.load("plugin_gait39").match(pig.labels)
    assert len(match.capture_indices) == 39 and not match.missing
    assert "PELO" in match.unknown  # Plug-in Gait model outputs are reported, not fitted


def shipped_points(name, model):
    layout = layouts.load(name)
    layout.check(model)
    return dict(zip(layout.labels, layout.surface_points(model.v_template, model.faces))), layout


@pytest.mark.parametrize("name", ["cmu41", "plugin_gait39"])
def test_open_body_layouts_follow_anatomy(name):
    body = hoikit.open_body()
    p, layout = shipped_points(name, body)
    joints = dict(zip(body.joint_names, body.joints_rest()))
    assert len(p) == (41 if name == "cmu41" else 39)
    for label, point in p.items():  # left markers on the subject's left (+X), right on the right
        if label[0] in "LR" and label[1:] not in ("", ):
            assert np.sign(point[0]) == (1 if label[0] == "L" else -1), label
    for side, s in (("L", "left"), ("R", "right")):
        assert p[f"{side}FHD"][2] > p[f"{side}BHD"][2] and p[f"{side}FHD"][1] > joints["neck"][1]
        assert p[f"{side}SHO"][1] > joints[f"{s}_shoulder"][1]
        assert p[f"{side}ELB"][1] > p[f"{side}WRA"][1] > p[f"{side}FIN"][1] - 0.05
        assert p[f"{side}KNE"][1] > p[f"{side}ANK"][1] > p[f"{side}TOE"][1]
        assert p[f"{side}TOE"][2] > p[f"{side}ANK"][2] > p[f"{side}HEE"][2]
        assert abs(p[f"{side}HEE"][1] - body.v_template[:, 1].min()) < 0.1  # near the floor
    assert p["CLAV"][2] > p["C7"][2] and p["STRN"][2] > p["T10"][2]
    assert p["C7"][1] > p["T10"][1] and p["CLAV"][1] > p["STRN"][1]
    offsets = {m.label: m.offset_m for m in layout.markers}
    assert offsets["C7"] == pytest.approx(layouts.SUIT_OFFSET_M)


@pytest.mark.parametrize("name, size", [("testbody_dense", "full"), ("testbody_small_dense", "small")])
def test_dense_test_body_layout(tmp_path, name, size):
    from hoikit.testbody import write_test_body

    path = tmp_path / "body.npz"
    write_test_body(path, seed=0, size=size)
    model = hoikit.load_model(path)
    p, layout = shipped_points(name, model)
    parts = [m.part for m in layout.markers]
    body = [m for m in layout.markers if m.part not in ("hand", "face")]
    assert len(body) >= 53 and parts.count("hand") >= 20 and parts.count("face") >= 6
    glued = [m for m in layout.markers if m.part == "face" or m.label[1:4] in ("THU", "IND", "MID", "RIN", "PIN")]
    assert glued and all(m.offset_m == 0.0 for m in glued)
    assert len({m.vertex for m in layout.markers}) == len(layout.markers)  # no two on one vertex
    # Fingertip markers lie beyond the knuckle markers along each T-pose arm.
    for side, s in (("L", 1), ("R", -1)):
        assert s * p[f"{side}MID3"][0] > s * p[f"{side}MID1"][0] > s * p[f"{side}FIN"][0] - 0.02


# --------------------------------------------------------------- capture world ↔ model

def test_world_axes_round_trip_and_match_the_blender_mapping():
    points = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    model = layouts.world_to_model(points, "z")
    np.testing.assert_array_equal(model, np.stack([points[:, 0], points[:, 2], -points[:, 1]], 1))
    np.testing.assert_array_equal(layouts.model_to_world(model, "z"), points)
    np.testing.assert_array_equal(layouts.world_to_model(points, "y"), points)
    with pytest.raises(ValueError, match="up must be"):
        layouts.world_to_model(points, "x")


def test_pose_to_world_moves_the_whole_body_into_the_z_up_world():
    body = hoikit.open_body()
    rng = np.random.default_rng(3)
    pose = rng.normal(0, 0.2, (2, body.num_joints, 3)).astype(np.float32)
    transl = rng.normal(0, 0.5, (2, 3)).astype(np.float32)
    verts_model, _ = body.forward(pose, transl=transl)
    world_pose, world_trans = layouts.pose_to_world(pose, transl, body.joints_rest()[0], "z")
    verts_world, _ = body.forward(world_pose, transl=world_trans)
    np.testing.assert_allclose(verts_world, layouts.model_to_world(verts_model, "z"), atol=2e-5)
    np.testing.assert_array_equal(world_pose[:, 1:], pose[:, 1:])


def test_body_markers_pick_the_subject_in_layout_order(data_dir):
    c3d = hoikit.read_c3d(data_dir / CMU_C3D)
    layout = layouts.load("cmu41")
    positions = c3d_points_m(c3d, 0, 3)
    picked = layouts.body_markers(c3d.labels, c3d.subjects, positions, layout)
    assert picked.subject == "TakeoMonday" and picked.labels == layout.labels
    rbwt = c3d.labels.index("RBWT")
    np.testing.assert_allclose(picked.markers[0, layout.labels.index("RBWT")],
                               [-0.158742, 0.999431, -0.532915], atol=1e-6)  # README frame 0, Y up
    assert picked.markers.shape == (3, 41, 3) and rbwt >= 0
    box = hoikit.read_c3d(data_dir / BOX_C3D)
    with pytest.raises(ValueError, match="box.c3d: no label matches the layout 'cmu41'"):
        layouts.body_markers(box.labels, box.subjects, c3d_points_m(box, 0, 2), layout, subject="boite",
                             source="box.c3d")
    daphnee = layouts.body_markers(box.labels, box.subjects, c3d_points_m(box, 0, 2), layout)
    assert daphnee.subject == "Daphnee" and daphnee.labels == ["T10"]  # the only CMU label there
    with pytest.raises(ValueError, match=r"no subject 'Bob'; subjects are \['TakeoMonday'\]"):
        layouts.body_markers(c3d.labels, c3d.subjects, positions, layout, subject="Bob")
