"""Auto-grasp (issue 11, first part): a placed hand closes onto an object. Checked against
analytic geometry (a sphere: distance to its centre minus its radius) and, on the shipped YCB
meshes and tea cup, with the metrics module's penetration queries."""
import numpy as np
import pytest

import hoikit
from hoikit import grasp, mesh, metrics

MESHES = "meshes/"


def icosphere(radius, subdivisions=3):
    """The spatial tests' icosphere (closed, outward), (vertices float64, triangles)."""
    from test_spatial import icosphere as sphere

    v, f = sphere(subdivisions, radius)
    return v.astype(np.float64), f


@pytest.fixture(scope="module")
def body():
    return hoikit.open_body()


def digit_vertices(model, side, digit):
    """Vertices whose dominant joint is the digit's middle or end segment."""
    names = model.joint_names
    joints = [names.index(f"{side}_{digit}{k}") for k in (2, 3)]
    return np.flatnonzero(np.isin(np.asarray(model.weights).argmax(axis=1), joints))


@pytest.mark.parametrize("side", ["right", "left"])
def test_hand_closes_on_a_sphere_at_its_palm(body, side):
    radius = 0.04
    centre, normal, _ = grasp.palm_frame(body, side)
    centre = centre + normal * (radius + 0.012)
    v, f = icosphere(radius)
    g = grasp.auto_grasp(body, v + centre, f, pose=np.zeros((body.num_joints, 3)), side=side)
    verts, _ = body.forward(g.pose[None])
    # Analytic: a vertex's distance to the sphere is |x − c| − r (the icosphere is inside the
    # true sphere by at most 0.5 mm at this subdivision).
    gap = np.linalg.norm(verts[0] - centre, axis=1) - radius
    hand = grasp.hand_vertices(body, side)
    assert gap[hand].min() > -0.0025, f"penetration {-gap[hand].min() * 1e3:.2f} mm"
    touching = [d for d in grasp.DIGITS if gap[digit_vertices(body, side, d)].min() < 0.0025]
    assert "thumb" in touching and len(touching) >= 3, touching
    assert g.holds() and g.penetration_depth_m < 0.002
    assert np.all(g.pose[0] == 0), "the body did not move: only the hand's joints changed"
    wrist = body.joint_names.index(f"{side}_wrist")
    assert np.linalg.norm(g.pose[wrist]) <= 0.15 + 1e-5, "the wrist turns within its range"


def test_place_hand_puts_the_palm_in_front_of_the_object(body):
    v, f = icosphere(0.04)
    approach = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])
    pose, transl = grasp.place_hand(body, v, f, approach)
    _, joints = body.forward(pose[None].astype(np.float32), transl=transl[None].astype(np.float32))
    names = body.joint_names
    j = {n: joints[0][names.index(n)].astype(float) for n in ("right_wrist", "right_index1", "right_pinky1", "right_middle1")}
    normal = np.cross(j["right_index1"] - j["right_wrist"], j["right_pinky1"] - j["right_wrist"])
    assert normal / np.linalg.norm(normal) @ approach > 0.99, "the palm faces along the approach"
    palm = (j["right_wrist"] + j["right_middle1"]) / 2
    assert palm @ approach < -0.04, "the palm is on the approach side of the object"
    idx = hoikit.spatial.MeshIndex(v.astype(np.float32), f)
    assert grasp.start_depth(body, idx, grasp.hand_vertices(body, "right"), pose, transl) == 0.0


OBJECTS = [("ycb_006_mustard_bottle.obj", None), ("ycb_011_banana.obj", None), ("ycb_035_power_drill.obj", None),
           ("ycb_037_scissors.obj", None), ("tea_set_polyhaven/tea_set_01_1k.gltf", "cup_small_01")]
APPROACHES = [(0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, -1, 0), (0.7, 0, -0.7)]
PLATE_M = (0.05, 0.025, 0.003)  # a key-sized plate, thin along z (the lateral grasp's tests)


# Stable grasps per object in the physics check, of the five approaches (measured: 5 each, the
# power placements and then the pinch ones searched; one below that here, as a verdict on a
# marginal grasp can flip with sub-millimetre differences between machines).
STABLE_AT_LEAST = {}


@pytest.mark.parametrize("name, node", OBJECTS)
def test_auto_grasp_on_real_meshes(body, data_dir, name, node):
    """Five approaches per object: no penetration beyond 2 mm and 1.95 cm³ (GRAB's captured
    level), every approach holds (thumb plus two fingers within 2 mm), trying the placements in
    turn where the first does not, and the grasps hold the object in the thesis' physics check."""
    pytest.importorskip("pybullet")
    v, f = mesh.load_mesh(data_dir / MESHES / name, node)
    v = v - (v.min(axis=0) + v.max(axis=0)) / 2
    held = stable = 0
    for approach in APPROACHES:
        g = grasp.auto_grasp(body, v, f, approach=approach)
        r = grasp.report(body, g, v, f)
        assert r["penetration_depth_mm"] <= 2.0 and r["penetration_volume_cm3"] <= 1.95, (approach, r)
        held += r["holds"]
        stable += r["stable"]
        assert r["stable"] == (r["object_displacement_mm"] < 1.0)
        assert g.info["placement"]["candidate"] < len(grasp.PLACEMENTS) and r["kind"] in grasp.KINDS
    assert held == 5, f"{held} of 5 approaches hold"
    assert stable >= STABLE_AT_LEAST.get(name, 4), f"{stable} of 5 approaches stable"


def test_placement_turns_the_fingers_down_unless_asked(body):
    """The fingers point down where the approach allows (they curl under the object and carry
    its weight); fingers_up turns the hand over."""
    v, f = icosphere(0.04)
    v = v * [2.0, 1.0, 1.0]  # long along x: fingers across it, in the y-z plane
    names = body.joint_names
    for up, sign in ((False, -1.0), (True, 1.0)):
        pose, transl = grasp.place_hand(body, v, f, approach=(0, 0, -1), fingers_up=up)
        _, joints = body.forward(pose[None].astype(np.float32), transl=transl[None].astype(np.float32))
        wrist, middle = (joints[0][names.index(f"right_{n}")] for n in ("wrist", "middle1"))
        assert sign * (middle - wrist)[1] > 0.8 * np.linalg.norm(middle - wrist), (up, middle - wrist)


def test_bad_input_is_reported(body):
    v, f = icosphere(0.05)
    with pytest.raises(ValueError, match="no left_wrist|side"):
        grasp.auto_grasp(body, v, f, side="middle")
    centre, _, _ = grasp.palm_frame(body, "right")
    with pytest.raises(ValueError, match="inside the object"):
        grasp.auto_grasp(body, v + centre, f, pose=np.zeros((body.num_joints, 3)))
    with pytest.raises(ValueError, match="NaN"):
        grasp.auto_grasp(body, np.full_like(v, np.nan), f)
    with pytest.raises(ValueError, match="not a direction"):
        grasp.place_hand(body, v, f, approach=(0, 0, 0))


def test_command_line_grasp_writes_a_report_and_a_pose(data_dir, tmp_path, capsys):
    import json

    from hoikit import cli

    out, report = tmp_path / "g.npz", tmp_path / "g.json"
    mesh_path = data_dir / MESHES / "ycb_006_mustard_bottle.obj"
    assert cli.main(["grasp", str(mesh_path), "--approach", "1,0,0", "--out", str(out), "--report", str(report)]) == 0
    r = json.loads(report.read_text())
    assert r["holds"] and set(r) >= {"fingers_in_contact", "penetration_depth_mm", "penetration_volume_cm3",
                                      "contact_ratio", "digit_distance_mm", "stable", "stable_ratio",
                                      "object_displacement_mm"}
    assert r["stable"] == (r["object_displacement_mm"] < 1.0)
    saved = np.load(out)
    assert saved["poses"].shape == (1, 165) and str(saved["hoikit_body"]) == "open"
    # the written pose reproduces the reported contact
    body = hoikit.open_body()
    verts, _ = body.forward(saved["poses"].reshape(1, 55, 3), transl=saved["trans"])
    d = metrics.penetration((saved["hoikit_object_vertices"], saved["hoikit_object_faces"]), verts[0])["max"]
    assert d * 1e3 == pytest.approx(r["penetration_depth_mm"], abs=1e-3)
    assert cli.main(["grasp", str(tmp_path / "missing.obj"), "--out", str(out)]) == 1
    assert "missing.obj" in capsys.readouterr().err
    assert cli.main(["grasp", str(mesh_path), "--approach", "1,0", "--out", str(out)]) == 1


def test_report_without_pybullet_says_so(body, monkeypatch):
    """Blender's bundled wheel has no pybullet: the report leaves the verdict open and says why."""
    from hoikit import physics

    v, f = icosphere(0.04)
    centre, normal, _ = grasp.palm_frame(body, "right")
    g = grasp.auto_grasp(body, v + centre + normal * 0.052, f, pose=np.zeros((body.num_joints, 3)))
    monkeypatch.setattr(physics, "available", lambda: False)
    r = grasp.report(body, g, v + centre + normal * 0.052, f)
    assert r["stable"] is None and "pybullet" in r["physics_problem"] and r["holds"]


@pytest.fixture(scope="module")
def smplx_body(tmp_path_factory):
    """The synthetic body in the official SMPL-X file format, full size (10,475 vertices, MANO-like hands)."""
    from hoikit.testbody import write_test_body

    return hoikit.load_model(write_test_body(tmp_path_factory.mktemp("smplx") / "SMPLX_FULL.npz", size="full"))


@pytest.mark.parametrize("side", ["right", "left"])
def test_auto_grasp_on_smplx_hands(smplx_body, side):
    """Both SMPL-X hands close on a 4 cm sphere from five approaches (the left hand did not move
    at all before the solver's damping was kept across rounds: its first steps overshot by 20 rad)."""
    v, f = icosphere(0.04)
    for approach in APPROACHES:
        g = grasp.auto_grasp(smplx_body, v, f, approach=approach, side=side)
        r = grasp.report(smplx_body, g, v, f, physics=False)
        assert r["holds"], (approach, r["fingers_in_contact"])
        assert r["penetration_depth_mm"] <= 2.0 and r["penetration_volume_cm3"] <= 1.95


@pytest.mark.parametrize("model", ["open", "smplx"])
def test_a_lateral_grasp_with_either_hand_of_either_body(body, smplx_body, model):
    """The key grip on the plate with the left hand too, and with the SMPL-X (MANO) hands."""
    from hoikit.synthetic import box_mesh

    m = body if model == "open" else smplx_body
    v, f = box_mesh(PLATE_M)
    for side in ("right", "left"):
        g = grasp.auto_grasp(m, v, f, approach=(1, 0, 0), side=side, kind="lateral", physics=False)
        r = grasp.report(m, g, v, f, physics=False)
        assert r["holds"] and {"thumb", "index"} <= set(r["fingers_in_contact"]), (side, r)
        assert r["penetration_depth_mm"] <= 1.0, (side, r)


@pytest.mark.parametrize("name, node, approach", [("tea_set_polyhaven/tea_set_01_1k.gltf", "cup_small_01", (1, 0, 0)),
                                                  ("ycb_006_mustard_bottle.obj", None, (0, 0, -1))])
def test_a_pinch_closes_thumb_index_and_middle_and_curls_the_others_short(body, data_dir, name, node, approach):
    """kind="pinch": the palm is held off the object, the thumb, index and middle finger close onto
    it, and the ring and little finger curl towards it but stop about 15 mm short (relaxed, not
    straight); a power grasp of the same placement closes them all."""
    v, f = mesh.load_mesh(data_dir / MESHES / name, node)
    v = v - (v.min(axis=0) + v.max(axis=0)) / 2
    g = grasp.auto_grasp(body, v, f, approach=approach, kind="pinch", physics=False)
    r = grasp.report(body, g, v, f, physics=False)
    assert r["kind"] == "pinch" and r["holds"]
    assert {"thumb", "index", "middle"} <= set(r["fingers_in_contact"])
    assert not {"ring", "pinky"} & set(r["fingers_in_contact"])
    p = g.info["placement"]
    start, transl = grasp.place_hand(body, v, f, approach, gap=grasp.PINCH_GAP_M, wrap=p["wrap"], shift=p["shift_m"],
                                     fingers_up=p["fingers_up"])
    index = grasp._object_index(v, f)

    def gap(pose, digit):  # the digit's outer segments' distance to the object
        verts, _ = body.forward(np.asarray(pose, np.float32)[None], transl=np.asarray(transl, np.float32)[None])
        return float(index.closest_points(verts[0][digit_vertices(body, "right", digit)]).distances.min())

    for digit in ("ring", "pinky"):  # nearer than they started, and not touching
        assert 0.005 < gap(g.pose, digit) < gap(start, digit) - 0.005, digit
    assert r["penetration_depth_mm"] <= 2.0 and r["penetration_volume_cm3"] <= 1.95
    with pytest.raises(ValueError, match="unknown grasp kind"):
        grasp.auto_grasp(body, v, f, kind="hook")


SIDE_APPROACHES = [(1, 0, 0), (-1, 0, 0), (0, -1, 0), (0.7, 0, -0.7)]  # all but face on (along z)


def test_a_lateral_grasp_presses_a_plate_between_thumb_and_the_side_of_the_index(body):
    """kind="lateral" (a key grip): the fingers stay curled in a fist, the thumb pad and the side
    of the index finger's middle segment touch the plate's two faces (z = ±1.5 mm, analytic),
    nothing goes deeper than 1 mm, and the plate holds in the physics check."""
    from hoikit.synthetic import box_mesh

    v, f = box_mesh(PLATE_M)
    names, dominant = body.joint_names, np.asarray(body.weights).argmax(axis=1)
    stable = 0
    for approach in SIDE_APPROACHES:
        g = grasp.auto_grasp(body, v, f, approach=approach, kind="lateral")
        r = grasp.report(body, g, v, f)
        assert r["kind"] == "lateral" and r["holds"] and {"thumb", "index"} <= set(r["fingers_in_contact"]), r
        assert r["penetration_depth_mm"] <= 1.0, r
        fist = grasp.curled(body, np.zeros((body.num_joints, 3)))
        for d in ("middle", "ring", "pinky"):
            joints = [names.index(f"right_{d}{k}") for k in (1, 2, 3)]
            np.testing.assert_allclose(g.pose[joints], fist[joints], atol=1e-5)
        verts, _ = body.forward(g.pose[None], transl=np.asarray(g.transl, np.float32)[None])
        inside = np.abs(verts[0][:, :2]) <= np.array(PLATE_M[:2]) / 2  # over the plate's faces
        over = inside.all(axis=1)
        gap = np.abs(verts[0][:, 2]) - PLATE_M[2] / 2
        sides = {}
        for digit, segments in (("thumb", (2, 3)), ("index", (2,))):
            ids = np.flatnonzero(over & np.isin(dominant, [names.index(f"right_{digit}{k}") for k in segments]))
            nearest = ids[np.argmin(gap[ids])]
            assert gap[nearest] <= 0.002, (approach, digit, gap[nearest])
            sides[digit] = np.sign(verts[0][nearest, 2])
        assert sides["thumb"] == -sides["index"], approach  # opposite faces
        stable += r["stable"]
    assert stable >= 3, f"{stable} of 4 approaches stable"


def test_a_lateral_grasp_holds_the_scissors_and_refuses_what_it_cannot_hold(body, data_dir):
    """The YCB scissors from the side approaches: thumb and index hold them every time, no deeper
    than 1 mm (3 of 4 stable when measured; one below here, as for the power grasps). A thick
    object, or an approach that meets a flat side face on, is refused with the reason."""
    pytest.importorskip("pybullet")
    v, f = mesh.load_mesh(data_dir / MESHES / "ycb_037_scissors.obj")
    v = v - (v.min(axis=0) + v.max(axis=0)) / 2
    stable = 0
    for approach in SIDE_APPROACHES:
        g = grasp.auto_grasp(body, v, f, approach=approach, kind="lateral")
        r = grasp.report(body, g, v, f)
        assert r["holds"] and r["penetration_depth_mm"] <= 1.0, (approach, r)
        stable += r["stable"]
    assert stable >= 2, f"{stable} of 4 approaches stable"
    with pytest.raises(ValueError, match="face on"):
        grasp.auto_grasp(body, v, f, approach=(0, 0, -1), kind="lateral")
    m, mf = mesh.load_mesh(data_dir / MESHES / "ycb_006_mustard_bottle.obj")
    with pytest.raises(ValueError, match=r"5\d mm thick .* up to 20 mm"):
        grasp.auto_grasp(body, m, mf, approach=(1, 0, 0), kind="lateral")


def test_candidates_give_one_grasp_per_kind_the_object_allows(body, data_dir, tmp_path, capsys):
    """grasp.candidates and `hoikit grasp --kind all`: a few distinct grasps to choose from, one per
    kind (the scissors allow all three, each holding by its own digits); a kind the object does not
    allow (a lateral grasp of the mustard bottle) is left out with the reason."""
    import json

    from hoikit import cli

    v, f = mesh.load_mesh(data_dir / MESHES / "ycb_037_scissors.obj")
    v = v - (v.min(axis=0) + v.max(axis=0)) / 2
    grasps, refused = grasp.candidates(body, v, f, approach=(0.7, 0, -0.7), physics=False)
    assert [g.info["kind"] for g in grasps] == ["power", "pinch", "lateral"] and refused == {}
    assert all(g.holds() for g in grasps)
    assert set(grasps[1].touching()) >= {"thumb", "index", "middle"} and set(grasps[2].touching()) >= {"thumb", "index"}
    assert min(np.abs(a.pose - b.pose).max() for a, b in ((grasps[0], grasps[1]), (grasps[1], grasps[2]),
                                                          (grasps[0], grasps[2]))) > 0.3  # distinct hand shapes
    out, report = tmp_path / "g.npz", tmp_path / "g.json"
    mustard = data_dir / MESHES / "ycb_006_mustard_bottle.obj"
    assert cli.main(["grasp", str(mustard), "--kind", "all", "--approach", "1,0,0", "--out", str(out),
                     "--report", str(report)]) == 0
    r = json.loads(report.read_text())
    assert [c["kind"] for c in r["candidates"]] == ["power", "pinch"] and "thick" in r["refused"]["lateral"]
    for c in r["candidates"]:
        saved = np.load(c["out"])
        assert str(saved["hoikit_grasp_kind"]) == c["kind"] and c["holds"]
    assert "lateral: the object is" in capsys.readouterr().out
