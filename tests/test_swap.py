"""Prop swap (issue 11): the synthetic pick-and-carry take's box swapped for other props. Checked
against analytic geometry (the alignment of a moved copy, a swap onto the dummy itself) and the
metrics module's penetration queries."""
import json

import numpy as np
import pytest

import hoikit
from hoikit import contact, mesh, swap, synthetic
from hoikit.cli import main


def cylinder(r, h, n=48, rings=12):
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = [[r * np.cos(a), y, r * np.sin(a)] for y in np.linspace(-h / 2, h / 2, rings + 1) for a in ang]
    f = []
    for i in range(rings):
        for j in range(n):
            a, b = i * n + j, i * n + (j + 1) % n
            f += [[a, a + n, b], [b, a + n, b + n]]
    top, bottom = len(v), len(v) + 1
    v += [[0, h / 2, 0], [0, -h / 2, 0]]
    for j in range(n):
        f += [[rings * n + j, top, rings * n + (j + 1) % n], [j, (j + 1) % n, bottom]]
    return orient(np.array(v), np.array(f))


def orient(v, f):
    """Outward winding for a star-shaped mesh around the origin."""
    t = v[f]
    flip = np.einsum("ij,ij->i", np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), t.mean(axis=1)) < 0
    f = f.copy()
    f[flip] = f[flip][:, ::-1]
    return v, f


@pytest.fixture(scope="module")
def body():
    return hoikit.open_body()


@pytest.fixture(scope="module")
def take_path(body, tmp_path_factory):
    path = tmp_path_factory.mktemp("swap") / "carry.npz"
    contact.write_take(path, **synthetic.pick_and_carry(body))
    return path


def test_principal_alignment_undoes_a_rigid_motion():
    v, f = synthetic.box_mesh((0.05, 0.12, 0.08))
    c, s = np.cos(0.7), np.sin(0.7)
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    moved = v @ r.T + [0.3, -0.1, 0.2]
    back = swap.align(moved, v, "principal", replacement_faces=f)
    # the box is symmetric: any of its 4 symmetric turns is the same surface, vertex for vertex as a set
    assert swap._surface_gap(back, f, v) < 1e-9
    np.testing.assert_allclose(np.sort(back.round(9), axis=0), np.sort(v.round(9), axis=0), atol=1e-9)
    # bounds: centred and scaled so the longest sides match
    out = swap.align(moved * 2.0, v, "bounds")
    assert np.ptp(out, axis=0).max() == pytest.approx(np.ptp(v, axis=0).max())
    np.testing.assert_allclose(swap.align(v, v, "as_is", offset=(0.01, 0, 0)), v + [0.01, 0, 0])
    with pytest.raises(swap.SwapError, match="unknown alignment"):
        swap.align(v, v, "sideways")


def test_swap_onto_the_dummy_itself_changes_little(body, take_path):
    take = contact.read_take(take_path)
    r = swap.swap(take, take.object_vertices, take.object_faces, physics=False)
    rep = r.report
    assert rep["grasp_frames"] >= 90  # 3 s of carry at 30 fps, plus the closing
    assert rep["contact_ratio"] == 1.0
    assert rep["targets_within_3mm"] >= 0.95
    assert rep["largest_finger_change_deg"] < 5.0
    assert rep["away_frames_change_mm"] <= 0.1
    assert rep["penetration_depth_mm"] <= 2.0


@pytest.mark.parametrize("name", ["cylinder", "sphere", "ycb_006_mustard_bottle.obj", "ycb_011_banana.obj"])
def test_swap_to_other_props(body, take_path, data_dir, name):
    if name == "cylinder":
        v, f = cylinder(0.04, 0.14)  # 8 cm across, the box is 6 cm
    elif name == "sphere":
        from test_spatial import icosphere
        v, f = icosphere(3, 0.045)
    else:
        v, f = mesh.load_mesh(data_dir / "meshes" / name)
    r = swap.swap(take_path, v, f, align_how="principal", physics=False)
    rep = r.report
    print(name, json.dumps({k: rep[k] for k in ("penetration_depth_mm", "penetration_volume_cm3", "contact_ratio",
                                                  "targets_within_3mm", "targets_segment_bound", "finger_acceleration",
                                                  "finger_acceleration_source",
                                                  "solve_frames_per_second")}))
    per = rep["per_frame"]
    assert max(per["penetration_depth_mm"]) <= 2.0 and max(per["penetration_volume_cm3"]) <= 1.95
    assert rep["contact_ratio"] >= 0.95  # thumb and a finger within 2 mm
    assert rep["away_frames_change_mm"] <= 0.1
    # no jitter, no pop: the fingers accelerate no more than the captured ones (measured 0.99× on
    # the cylinder, 0.98× mustard and banana, 0.99× sphere: the transitions take as much of the
    # least-acceleration path as that needs)
    assert rep["finger_acceleration"] <= rep["finger_acceleration_source"]
    # no pose reaches more targets than each hand segment moved rigidly on its own; the patches
    # are rigid, so each segment can reach them all (measured: the cylinder 0.87, mustard 0.79,
    # banana 0.56, sphere 0.59 reached, each of 1.00)
    assert rep["targets_within_3mm"] <= rep["targets_segment_bound"] <= 1.0
    assert rep["transfer"] == "patches" and rep["targets_segment_bound"] > 0.99
    if name == "cylinder":
        assert rep["targets_within_3mm"] >= 0.8
        # before: the captured hands against the (thicker) cylinder sink into it
        before = rep["before"]
        assert before["penetration_depth_mm"] > 5.0 > rep["penetration_depth_mm"]
        assert before["targets_within_3mm"] < rep["targets_within_3mm"]
    # the new take reads back with the replacement following the dummy's motion
    out = r.write(take_path.parent / f"swapped_{name}.npz")
    back = contact.read_take(out)
    np.testing.assert_allclose(back.object_rotations, contact.read_take(take_path).object_rotations, atol=1e-6)
    np.testing.assert_allclose(back.poses, r.poses, atol=1e-6)


def test_any_side_of_the_prop_in_the_hand_stays_within_2mm(take_path, data_dir):
    """The mustard bottle turned about its long axis, a quarter turn at a time, so that each of its
    sides lies in the hand: every grasp frame holds (thumb and a finger within 2 mm) and no vertex
    goes deeper than 2 mm. (Its narrow side took the grip search to a grip that let the hand 2.06 mm
    in, 1.0 mm pressed plus 1.2 mm trimmed, before the search kept to the limit: now 1.34 mm.)"""
    from hoikit import rotations

    dummy = contact.read_take(take_path)
    v, f = mesh.load_mesh(data_dir / "meshes" / "ycb_006_mustard_bottle.obj")
    base = swap.align(v, np.asarray(dummy.object_vertices, np.float64), "principal", replacement_faces=f)
    centre = base.mean(axis=0)
    long_axis = np.linalg.eigh(np.cov((base - centre).T))[1][:, -1]
    for quarter in (1, 3):
        turn = rotations.aa_to_matrix((long_axis * quarter * np.pi / 2).astype(np.float32)).astype(np.float64)
        rep = swap.swap(take_path, (base - centre) @ turn.T + centre, f, physics_every=8).report
        assert rep["penetration_depth_mm"] <= 2.0 and rep["contact_ratio"] == 1.0, (quarter, rep["penetration_depth_mm"])


def test_transitions_last_the_same_time_at_any_frame_rate(body, tmp_path):
    """The take at 60 fps: the transitions around the grasp last a third of a second as at 30 fps
    (20 frames, not 10), so the fingers accelerate no more than the captured ones (measured 0.999×;
    10 frames gave 1.35×: the fingers closed onto the cylinder twice as fast as captured)."""
    take = contact.write_take(tmp_path / "carry60.npz", **synthetic.pick_and_carry(body, fps=60.0))
    src = contact.read_take(take).poses
    r = swap.swap(take, *cylinder(0.04, 0.14), align_how="principal", physics=False)
    rep = r.report
    assert rep["finger_acceleration"] <= rep["finger_acceleration_source"]
    changed = np.flatnonzero(np.abs(r.poses - src).max(axis=(1, 2)) > 1e-6)
    grasp_frames = r.grasp_frames["right"]
    assert changed[0] == grasp_frames[0] - 20 and changed[-1] == grasp_frames[-1] + 20
    assert rep["penetration_depth_mm"] <= 2.0 and rep["contact_ratio"] == 1.0 and rep["away_frames_change_mm"] <= 0.1


def test_the_segment_bound_is_what_a_rigid_segment_can_reach():
    """Per hand segment, the best rigid motion of its target vertices onto their targets: a
    segment whose targets are a rigid motion of it reaches them all; one whose two targets lie
    20 mm apart for vertices 10 mm apart is left 5 mm off at each end (out of reach), 14 mm apart
    2 mm off (within the 3 mm)."""
    rng = np.random.default_rng(3)
    local = np.zeros((9, 3))
    local[:5] = rng.normal(0, 0.01, (5, 3))
    local[5:7] = [[0, 0, 0], [0.01, 0, 0]]
    local[7:9] = [[0, 0.1, 0], [0.01, 0.1, 0]]
    from hoikit import rotations
    turn = rotations.aa_to_matrix(np.array([[0.3, -0.5, 0.2]], np.float32))[0].astype(np.float64)
    points = np.concatenate([local[:5] @ turn.T + [0.02, 0, 0.01],
                             [[0.2, 0, -0.005], [0.2, 0, 0.015]],  # 20 mm apart
                             [[0.3, 0, -0.002], [0.3, 0, 0.012]]])  # 14 mm apart
    dominant = np.array([4] * 5 + [7, 7, 9, 9])
    tr = swap._Transfer(np.arange(9, dtype=np.uint32), points, points, np.zeros((9, 3)), np.zeros(9, bool))
    assert swap._segment_bound(local, tr, dominant).tolist() == [True] * 5 + [False, False, True, True]


def test_patches_seat_each_segment_rigidly_on_the_replacement():
    """A flat pad (12 mm, pressed on a 6 cm box's face, plus a row 2 mm off it) swapped onto a
    9 cm sphere: per vertex, the closest points spread the pad over the sphere's curve (the best
    rigid motion of it leaves 3.3 mm); as a patch, the targets are one rigid motion of the pad to
    within the sphere's sagitta over it (0.8 mm across the pad; 0.40 mm left), the pressed ones on
    the sphere, the row off it still about 2 mm outside."""
    from hoikit.physics import _kabsch
    from hoikit.spatial import MeshIndex
    from test_spatial import icosphere

    rv, rf = icosphere(4, 0.045)
    rep = MeshIndex(rv.astype(np.float32), rf)
    y, z = np.meshgrid(np.linspace(-0.006, 0.006, 5), np.linspace(0.004, 0.016, 5))
    pad = np.stack([np.full(y.size, 0.03), y.ravel(), z.ravel()], axis=1)
    local = np.concatenate([pad, pad[:5] + [0.002, 0, 0]])
    pressed = np.arange(len(local)) < len(pad)
    on = rep.closest_points(local.astype(np.float32)).points.astype(np.float64)
    normals = on / np.linalg.norm(on, axis=1, keepdims=True)
    points = np.where(pressed[:, None], on, on + 0.002 * normals)
    tr = swap._Transfer(np.arange(len(local), dtype=np.uint32), points, local, normals, pressed)

    def rigid_residual(targets):
        R, t, _ = _kabsch(local, targets)
        return np.linalg.norm(local @ R.T + t - targets, axis=1).max()

    assert rigid_residual(tr.points) > 2e-3
    patch = swap._as_patches(tr, local, np.zeros(len(local), int), rep, rv, rf)
    assert rigid_residual(patch.points) < 6e-4
    radius = np.linalg.norm(patch.points, axis=1)
    assert np.abs(radius[pressed] - 0.045).max() < 2e-4  # on the (faceted) sphere
    assert (rep.signed_distances(patch.points[~pressed].astype(np.float32)) > 1e-3).all()
    np.testing.assert_allclose(np.einsum("ij,ij->i", patch.normals, patch.points / radius[:, None]), 1.0, atol=0.02)


def test_patches_with_the_wrist_free_reach_more_of_a_sphere(take_path):
    """The 9 cm sphere (docs/swap.md): with the wrists free to turn 0.15 rad, rigid patches reach
    more of the transferred targets than points do, every grasp frame still holds, within 2 mm."""
    from test_spatial import icosphere

    v, f = icosphere(3, 0.045)
    r = {t: swap.swap(take_path, v, f, align_how="principal", physics=False, wrist_range_rad=0.15, transfer=t).report
         for t in swap.TRANSFERS}
    assert r["patches"]["targets_within_3mm"] > r["points"]["targets_within_3mm"] + 0.05
    assert r["patches"]["targets_segment_bound"] > 0.99  # each segment's targets are one rigid motion
    assert r["patches"]["contact_ratio"] == 1.0 and r["patches"]["penetration_depth_mm"] <= 2.0
    assert r["patches"]["transfer"] == "patches" and r["patches"]["wrist_range_rad"] == 0.15


def test_a_transition_is_the_path_of_least_acceleration():
    """Between fixed frames sampled from a cubic (any velocity and acceleration at the joins), the
    path of least squared second differences is that cubic (its fourth differences vanish), so
    the transition meets both sides with no jump in velocity; frames outside it stay as they are."""
    t = np.arange(30, dtype=np.float64)
    cubic = np.stack([0.3 - 0.02 * t + 0.004 * t ** 2 - 1e-4 * t ** 3, 0.01 * t ** 2 - 2e-4 * t ** 3], axis=1)
    free = (t >= 8) & (t <= 21)
    noisy = cubic.copy()
    noisy[free] += np.random.default_rng(0).normal(0.0, 0.5, (free.sum(), 2))
    out = swap._transitions(noisy[:, None, :], free)[:, 0]
    np.testing.assert_allclose(out, cubic, atol=1e-9)
    # a transition cut by the take's end: kept as it is, or (a change) held at its last fixed value
    tail = t >= 24
    cut = np.where(tail[:, None], 9.0, cubic)
    np.testing.assert_array_equal(swap._transitions(cut, tail), cut)
    held = swap._transitions(cut, tail, hold_ends=True)
    np.testing.assert_array_equal(held, np.where(tail[:, None], cubic[23], cubic))


def test_the_grip_search_makes_the_swapped_grasp_hold(take_path, data_dir, monkeypatch):
    """Swapped onto the YCB banana, the captured grip (the pads on the surface) does not hold it in
    the physics check; the search tries stronger grips on seven frames of the grasp and takes one
    that holds them. Then every judged frame holds but the first contact (where the captured hand
    is still closing), and the swap stays within the issue's limits."""
    monkeypatch.setattr(swap, "PROBES", 3)  # the banana's physics is slow: three probes (the middle, both ends)
    v, f = mesh.load_mesh(data_dir / "meshes" / "ycb_011_banana.obj")
    plain = swap.swap(take_path, v, f, align_how="principal", physics_every=23, grip_search=False).report
    held = swap.swap(take_path, v, f, align_how="principal", physics_every=46).report
    assert plain["stable_ratio"] < 0.5  # measured 0.0
    (grip,) = held["grips"]
    assert grip["press_mm"] > 0.0 and len(grip["probe_frames"]) == swap.PROBES and all(grip["probe_stable"])
    first = held["stable_frames"][0]
    assert first == grip["frames"][0]
    after = [ok for f, ok in zip(held["stable_frames"], held["stable"]) if f > first]
    assert all(after)  # measured: every frame but the first of 92 holds
    assert held["penetration_depth_mm"] <= 2.0 and held["penetration_volume_cm3"] <= 1.95
    assert held["contact_ratio"] == 1.0 and held["away_frames_change_mm"] <= 0.1


def test_bad_replacements_are_refused_with_the_reason(take_path):
    v, f = cylinder(0.04, 0.14)
    with pytest.raises(swap.SwapError, match="open or non-manifold"):
        swap.swap(take_path, v, f[:-10], physics=False)
    with pytest.raises(swap.SwapError, match="too small"):
        swap.swap(take_path, v * 0.01, f, physics=False)
    with pytest.raises(swap.SwapError, match="too large"):
        swap.swap(take_path, v * 100, f, physics=False)
    with pytest.raises(swap.SwapError, match="align it"):
        swap.swap(take_path, v + [3.0, 0, 0], f, physics=False)


def test_a_take_without_grasps_and_a_cancel(body, take_path, tmp_path):
    t = synthetic.pick_and_carry(body)
    t["object_translations"] = t["object_translations"] + [0.0, 1.0, 0.0]  # the box a metre up
    far = contact.write_take(tmp_path / "far.npz", **t)
    v, f = cylinder(0.04, 0.14)
    with pytest.raises(swap.SwapError, match="no frame has a hand holding"):
        swap.swap(far, v, f, physics=False)
    with pytest.raises(swap.SwapError, match="cancelled"):
        swap.swap(take_path, v, f, physics=False, progress=lambda done, total: done < total / 2)


def test_cli_swap(take_path, tmp_path, capsys):
    v, f = cylinder(0.04, 0.14)
    obj = tmp_path / "cyl.obj"
    obj.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
    out, report = tmp_path / "new.npz", tmp_path / "r.json"
    assert main(["swap", str(take_path), "--replacement", str(obj), "--align", "principal", "--no-physics",
                 "--transfer", "points", "--wrist-range", "0.1", "--out", str(out), "--report", str(report)]) == 0
    r = json.loads(report.read_text())
    assert r["transfer"] == "points" and r["wrist_range_rad"] == 0.1
    for key in ("penetration_volume_cm3", "penetration_depth_mm", "contact_ratio", "stable", "stable_ratio", "per_frame"):
        assert key in r
    assert "fingers_in_contact" in r["per_frame"] and contact.read_take(out).num_frames == r["frames"]
    assert "grasp frames swapped" in capsys.readouterr().out
    assert main(["swap", str(take_path), "--replacement", str(tmp_path / "none.obj"), "--out", str(out)]) != 0
    assert main(["swap", str(take_path), "--replacement", str(obj), "--wrist-range", "-1", "--out", str(out)]) == 1
    assert "give a turn from 0 to pi radians" in capsys.readouterr().err
    assert main(["swap", str(take_path), "--replacement", str(obj), "--method", "grip", "--out", str(out)]) == 1
    assert "--checkpoints" in capsys.readouterr().err
    assert main(["swap", str(take_path), "--replacement", str(obj), "--method", "grip", "--checkpoints",
                 str(tmp_path), "--out", str(out)]) == 1
    assert "cnet.pt (missing)" in capsys.readouterr().err


def handles_as(take, v, f):
    """The two-handed take's prop (a handle box in front of each palm) with each box replaced by
    the mesh (v, f), placed and turned as the box (its y axis along the box's long side)."""
    from hoikit.physics import _kabsch
    box_v, _ = synthetic.box_mesh((0.06, 0.14, 0.06))
    parts = []
    for k in range(2):
        R, T, _ = _kabsch(box_v, np.asarray(take["object_vertices"][k * len(box_v):(k + 1) * len(box_v)], np.float64))
        parts.append((v @ R.T + T, f + k * len(v)))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


@pytest.mark.parametrize("kind", ["open", "smplx"])
def test_both_hands_swap_together(body, tmp_path, kind):
    """Both hands hold one prop (a handle in each, carried while walking): swapped onto 8 cm
    cylinder handles, both are re-solved in the same frames, each holds its handle in every
    grasp frame, and the issue's limits hold (measured, open body / SMPL-X test body: 62 grasp
    frames, 1.29 / 1.40 mm, 0.17 / 0.36 cm³, targets 0.84 / 0.91, every judged frame stable)."""
    model = body
    if kind == "smplx":
        from hoikit.testbody import write_test_body
        path = write_test_body(tmp_path / "SMPLX_FULL.npz", size="full")
        model = hoikit.load_model(path)
    t = synthetic.carry_with_both_hands(model)
    if kind == "smplx":
        t["model"] = str(path)
    take = contact.write_take(tmp_path / "both.npz", **t)
    r = swap.swap(take, *handles_as(t, *cylinder(0.04, 0.14)), physics_every=10, grip_search=False)
    rep = r.report
    assert len(r.grasp_frames["right"]) == len(r.grasp_frames["left"]) == rep["grasp_frames"] >= 60
    assert all(any(x.startswith("right_") for x in fc) and any(x.startswith("left_") for x in fc)
               for fc in rep["per_frame"]["fingers_in_contact"])
    assert rep["contact_ratio"] == 1.0 and rep["stable_ratio"] == 1.0
    assert rep["penetration_depth_mm"] <= 2.0 and rep["penetration_volume_cm3"] <= 1.95
    assert rep["targets_within_3mm"] >= 0.8 and rep["away_frames_change_mm"] <= 0.1
    assert rep["finger_acceleration"] <= rep["finger_acceleration_source"]


def test_swap_on_smplx_left_hand(tmp_path):
    """The same pipeline on an SMPL-X-format body and its left hand."""
    from hoikit.testbody import write_test_body

    path = write_test_body(tmp_path / "SMPLX_FULL.npz", size="full")
    model = hoikit.load_model(path)
    t = synthetic.pick_and_carry(model, side="left")
    t["model"] = str(path)
    take = contact.write_take(tmp_path / "carry_left.npz", **t)
    v, f = cylinder(0.04, 0.14)
    rep = swap.swap(take, v, f, align_how="principal", physics=False).report
    assert rep["grasp_frames"] >= 90 and rep["contact_ratio"] == 1.0
    assert rep["penetration_depth_mm"] <= 2.0 and rep["penetration_volume_cm3"] <= 1.95
    assert rep["targets_within_3mm"] >= 0.8 and rep["away_frames_change_mm"] <= 0.1


def test_grip_method_makes_the_hands_with_grip(tmp_path):
    """The thesis' grasp transfer: GRIP (random weights here) makes the hands for the body and the
    replacement moving as the dummy did; the report is the swap's."""
    from grip_fixtures import write_assets_folder
    from hoikit import grip
    from hoikit.testbody import write_test_body

    path = write_test_body(tmp_path / "SMPLX_FULL.npz", size="full")
    model = hoikit.load_model(path)
    t = synthetic.pick_and_carry(model, carry_s=0.5)
    t["model"] = str(path)
    take = contact.write_take(tmp_path / "carry.npz", **t)
    v, f = cylinder(0.04, 0.14)
    with pytest.raises(swap.SwapError, match="checkpoints"):
        swap.swap(take, v, f, method="grip", physics=False)
    with pytest.raises(swap.SwapError, match="unknown method"):
        swap.swap(take, v, f, method="magic", physics=False)
    assets = grip.load_assets(write_assets_folder(tmp_path / "ck", model), verify_md5=False)
    r = swap.swap(take, v, f, align_how="principal", method="grip", grip_assets=assets, physics=False)
    rep, src = r.report, contact.read_take(take).poses
    assert rep["method"] == "grip" and set(rep["grip"]["stages_seconds"]) >= {"cnet", "rnet"}
    assert {"penetration_depth_mm", "contact_ratio", "targets_within_3mm"} <= set(rep)
    np.testing.assert_array_equal(r.poses[:, :16], src[:, :16])
    assert np.all(np.isfinite(r.poses)) and np.abs(r.poses[:, 25:] - src[:, 25:]).max() > 1e-3


def write_as_grab(root, body, carry) -> "Path":
    """The pick-and-carry take as a GRAB sequence: GRAB's Z-up world (x, y, z)_model → (x, −z, y),
    the root turned and moved so that the posed body is the same one in that world, the object's
    motion in GRAB's row-vector convention, its mesh a binary PLY, written with GRAB's layout
    (tests/grab_format.py). The body's own template goes in as the subject's ``vtemp``."""
    from grab_format import write_ply

    from hoikit import rotations

    to_z = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    poses = np.asarray(carry["poses"], np.float64).copy()
    turn = rotations.aa_to_matrix(poses[:, 0].astype(np.float32)).astype(np.float64)
    poses[:, 0] = rotations.matrix_to_aa((to_z @ turn).astype(np.float32))
    pelvis = body.joints_rest()[0].astype(np.float64)
    transl = (np.asarray(carry["trans"], np.float64) + pelvis) @ to_z.T - pelvis
    obj_r = to_z @ np.asarray(carry["object_rotations"], np.float64)
    obj_t = np.asarray(carry["object_translations"], np.float64) @ to_z.T
    rel = {"body": "tools/subject_meshes/male/s1.ply", "object": "tools/object_meshes/contact_meshes/box.ply",
           "table": "tools/object_meshes/contact_meshes/table.ply"}
    write_ply(root / rel["body"], body.v_template, np.zeros((0, 3), int))
    write_ply(root / rel["object"], carry["object_vertices"], carry["object_faces"])
    write_ply(root / rel["table"], *orient(*cylinder(0.5, 0.04)))
    f = len(poses)
    zeros = lambda n: np.zeros((f, n), np.float32)  # noqa: E731
    params = {"transl": transl.astype(np.float32), "global_orient": poses[:, 0].astype(np.float32),
              "body_pose": poses[:, 1:22].reshape(f, -1).astype(np.float32), "jaw_pose": zeros(3), "leye_pose": zeros(3),
              "reye_pose": zeros(3), "left_hand_pose": zeros(24), "right_hand_pose": zeros(24), "expression": zeros(10),
              "fullpose": poses.reshape(f, -1).astype(np.float32)}
    hand = {"global_orient": zeros(3), "hand_pose": zeros(24), "transl": zeros(3), "fullpose": zeros(45)}
    # GRAB's rows: v_world = v_mesh @ Rodrigues(global_orient) + transl, so Rodrigues(go) = Rᵀ
    go = rotations.matrix_to_aa(np.swapaxes(obj_r, 1, 2).astype(np.float32))
    data = {"gender": "male", "sbj_id": "s1", "obj_name": "box", "motion_intent": "lift",
            "framerate": float(carry["framerate"]), "n_frames": f, "n_comps": 24,
            "body": {"params": params, "vtemp": rel["body"]},
            "lhand": {"params": hand, "vtemp": rel["body"]}, "rhand": {"params": hand, "vtemp": rel["body"]},
            "object": {"params": {"transl": obj_t.astype(np.float32), "global_orient": go}, "object_mesh": rel["object"]},
            "table": {"params": {"transl": zeros(3), "global_orient": zeros(3)}, "table_mesh": rel["table"]},
            "contact": {"body": np.zeros((f, body.num_vertices), np.int8),
                        "object": np.zeros((f, len(carry["object_vertices"])), np.int32)}}
    path = root / "grab" / "s1" / "box_lift_1.npz"
    path.parent.mkdir(parents=True)
    np.savez(path, **data)
    return path


def test_a_grab_sequence_swaps_like_the_same_take(body, tmp_path):
    """The same capture as a GRAB sequence (Z up, rows, a PLY object) and as a hoikit take (Y up):
    the GRAB reader hands the swap the same motion, so the swap finds the same grasp frames and
    gives the same numbers, with gravity along GRAB's −Z in the physics check (every 10th grasp
    frame judged in both)."""
    carry = synthetic.pick_and_carry(body, carry_s=1.0)
    grab = write_as_grab(tmp_path / "GRAB", body, carry)
    take = contact.write_take(tmp_path / "carry.npz", **carry)
    assert contact.read_take(grab).up_axis == "z"
    v, f = cylinder(0.04, 0.14)
    a = swap.swap(take, v, f, align_how="principal", physics_every=10, grip_search=False).report
    b = swap.swap(grab, v, f, model="open", align_how="principal", physics_every=10, grip_search=False).report
    assert a["grasp_frames"] == b["grasp_frames"] > 10
    for key in ("penetration_depth_mm", "contact_ratio", "targets_within_3mm"):
        assert b[key] == pytest.approx(a[key], abs=0.02), key
    # Gravity along the take's own down: the same frames judged, and at most one verdict flipped
    # (on a marginal grasp Bullet's verdict turns on float rounding, here the rotated world's).
    assert a["stable_frames"] == b["stable_frames"] and len(a["stable"]) >= 3
    assert sum(x != y for x, y in zip(a["stable"], b["stable"])) <= 1
