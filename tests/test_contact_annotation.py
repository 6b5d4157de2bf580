"""GRAB contact annotation (thesis §2.4.5, App. A.2) against independent references: a finger
through both walls of the tea-set cup touches only its outer surface (the thesis' wine-glass
case), proximity contact equals a numpy point-to-triangle brute force at ε = 4.5 mm, GRAB's
contact-frame rule, the take file, and bad input."""
import numpy as np
import pytest

import hoikit
from hoikit import contact
from hoikit.mesh import load_mesh
from hoikit.testbody import JOINT_NAMES, write_test_body

CUP = ("tea_set_polyhaven/tea_set_01_1k.gltf", "cup_small_01")
# Cup geometry (glTF, Y up): vertical axis through (x, z) = CUP_AXIS; at the crossing height the
# wall runs from radius 40.2 mm (inside) to 45.5 mm (outside), sloping outwards with height.
CUP_AXIS = np.array([0.1535, 0.0615])
CROSSING_HEIGHT, OUTER_R = 0.043, 0.0455
EPS = contact.CONTACT_DISTANCE
RIGHT_INDEX = [JOINT_NAMES.index(f"right_index{k}") for k in (1, 2, 3)]


# ----------------------------------------------------------------------------- references


def point_triangle_distance(points, triangles):
    """(N,) distance of each point to the nearest of triangles (T, 3, 3), float64 brute force:
    the plane distance where the projection falls inside, else the nearest edge segment."""
    p = np.asarray(points, np.float64)[:, None]
    a, b, c = (np.asarray(triangles, np.float64)[None, :, k] for k in range(3))
    n = np.cross(b - a, c - a)
    nn = np.linalg.norm(n, axis=-1, keepdims=True)
    n_hat = n / np.where(nn > 0, nn, 1)
    h = np.sum((p - a) * n_hat, -1)
    q = p - h[..., None] * n_hat
    inside = np.ones(h.shape, bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.sum(np.cross(v - u, q - u) * n, -1) >= 0
    best = np.where(inside & (nn[..., 0] > 0), np.abs(h), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = np.clip(np.sum((p - u) * e, -1) / np.maximum(np.sum(e * e, -1), 1e-30), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (u + t[..., None] * e), axis=-1))
    return best.min(axis=1)


def min_distance(points, triangles, chunk=64):
    return np.concatenate([point_triangle_distance(points[i:i + chunk], triangles)
                           for i in range(0, len(points), chunk)]) if len(points) else np.zeros(0)


def outer_surface(vertices, faces):
    """Per cup vertex: True where its (welded, area-weighted) normal points away from the axis."""
    keys = {}
    weld = np.array([keys.setdefault(tuple(p), i) for i, p in enumerate(map(tuple, vertices))])
    fn = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    normals = np.zeros((len(vertices), 3))
    for k in range(3):
        np.add.at(normals, weld[faces[:, k]], fn)
    normals = normals[weld]
    radial = vertices[:, [0, 2]] - CUP_AXIS
    return np.sum(normals[:, [0, 2]] * radial, 1) > 0


# ------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    """The full-size synthetic body (10,475 vertices, 4 mm finger edges), right hand pointing with
    the index finger (middle, ring and pinky curled out of the way)."""
    path = write_test_body(tmp_path_factory.mktemp("contact") / "SMPLX_FULL.npz", size="full")
    model = hoikit.load_model(path)
    pose = np.zeros((55, 3), np.float32)
    for finger in ("middle", "ring", "pinky"):
        for k in (1, 2, 3):
            pose[JOINT_NAMES.index(f"right_{finger}{k}")] = (0, 0, 1.2)
    verts, joints = model.forward(pose[None])
    return {"path": path, "model": model, "pose": pose, "verts": verts[0], "joints": joints[0],
            "faces": model.faces, "parts": contact.body_parts(model)}


@pytest.fixture(scope="module")
def cup(data_dir):
    path, node = CUP
    return load_mesh(data_dir / "meshes" / path, node=node)


def fingertip(body):
    """The index fingertip (its farthest vertex along −X) and the finger's axis height/depth."""
    v, parts = body["verts"], body["parts"]
    tip = v[parts == RIGHT_INDEX[2]]
    tip = tip[np.argmin(tip[:, 0])]
    axis = body["joints"][RIGHT_INDEX[2]]
    return np.array([tip[0], axis[1], axis[2]]), tip


def cup_offset(body, tip_radius):
    """Translation putting the cup so the finger points at its axis along −X with the fingertip
    ``tip_radius`` from the axis, at the crossing height (rotation identity: the cup's +X wall
    faces the hand)."""
    axis_tip, _ = fingertip(body)
    target = np.array([CUP_AXIS[0] + tip_radius, CROSSING_HEIGHT, CUP_AXIS[1]])
    return (axis_tip - target).astype(np.float32)


def cup_at_gap(body, cup, gap):
    """The cup moved along the finger until its nearest point is ``gap`` from the body (brute force)."""
    cv, cf = cup
    t = cup_offset(body, tip_radius=OUTER_R + gap)
    near = body["verts"][np.linalg.norm(body["verts"] - fingertip(body)[1], axis=1) < 0.03]
    for _ in range(3):
        d = min_distance(near, (cv + t)[cf]).min()
        t = t - np.float32([gap - d, 0, 0])  # the wall faces +X, the hand comes from +X
    return (cv + t).astype(np.float32)


def annotate(body, cup_vertices, cup_faces, **kw):
    return contact.annotate_frame(body["verts"], body["faces"], body["parts"], cup_vertices, cup_faces, **kw)


# ---------------------------------------------------------------------- the wine-glass case


def test_body_parts_are_the_joint_of_largest_weight(body):
    parts = body["parts"]
    np.testing.assert_array_equal(parts, body["model"].weights.argmax(1))
    tip_side = np.argsort(body["verts"][:, 0])[:20]  # the right index fingertip
    assert set(parts[tip_side].tolist()) == {RIGHT_INDEX[2]}


def test_finger_through_both_cup_walls_touches_only_the_outer_surface(body, cup):
    cv, cf = cup
    t = cup_offset(body, tip_radius=0.025)  # tip 15 mm past the inner wall, inside the cup
    cw = cv + t
    c = annotate(body, cw, cf)
    outer = outer_surface(cv, cf)
    # The hard case for real: plain proximity would label both walls where the finger crosses.
    finger_faces = body["faces"][np.isin(body["parts"][body["faces"]], RIGHT_INDEX).all(1)]
    band = np.flatnonzero((np.abs(cv[:, 1] - CROSSING_HEIGHT) < 0.012) & (cv[:, 0] > CUP_AXIS[0]))
    naive = band[min_distance(cw[band], body["verts"][finger_faces]) <= EPS]
    assert (~outer[naive]).sum() >= 3 and outer[naive].sum() >= 3
    assert c.rings_found >= 2 and c.rings_kept >= 1
    # Contact is labelled on the outer wall only, around the crossing, by index-finger parts.
    assert len(c.object) >= 4
    assert outer[c.object].all(), f"inner-wall vertices labelled: {c.object[~outer[c.object]]}"
    crossing = np.array([CUP_AXIS[0] + OUTER_R, CROSSING_HEIGHT, CUP_AXIS[1]])
    assert np.all(np.linalg.norm(cv[c.object] - crossing, axis=1) < 0.02)
    assert set(c.object_labels.tolist()) <= {j + 1 for j in RIGHT_INDEX}
    # Body contact: index-finger vertices at the outer wall, none where it leaves the inner wall.
    assert len(c.body) >= 3 and np.all(np.isin(body["parts"][c.body], RIGHT_INDEX))
    finger = np.flatnonzero(np.isin(body["parts"], RIGHT_INDEX))
    to_outer = min_distance(body["verts"][finger], cw[cf[outer[cf].all(1)]])
    to_inner = min_distance(body["verts"][finger], cw[cf[(~outer[cf]).all(1)]])
    labelled = np.isin(finger, c.body)
    assert np.all(to_outer[labelled] <= EPS + 1e-5)
    at_inner_wall_only = (to_inner <= EPS) & (to_outer > EPS + 1e-5)
    assert at_inner_wall_only.sum() >= 3 and not labelled[at_inner_wall_only].any()


def test_finger_into_the_outer_wall_only_is_contact_there(body, cup):
    cv, cf = cup
    t = cup_offset(body, tip_radius=OUTER_R - 0.002)  # 2 mm into the 5 mm wall
    c = annotate(body, cv + t, cf)
    outer = outer_surface(cv, cf)
    assert c.rings_found >= 1 and c.rings_kept == c.rings_found
    assert len(c.object) >= 3 and outer[c.object].all()


# ----------------------------------------------------------------------- under-shooting


@pytest.mark.parametrize("gap", [0.0015, 0.003, 0.004])
def test_proximity_contact_equals_brute_force(body, cup, gap):
    """The fingertip hovers ``gap`` outside the outer wall: no intersection, contact by proximity
    only, exactly the vertices within ε of the other surface (point-to-triangle, float64)."""
    cv, cf = cup
    cw = cup_at_gap(body, cup, gap)
    c = annotate(body, cw, cf)
    assert c.rings_found == 0
    v, faces = body["verts"], body["faces"]
    near_b = np.flatnonzero(np.linalg.norm(v - fingertip(body)[1], axis=1) < 0.03)
    d_body = min_distance(v[near_b], cw[cf])
    hand = faces[np.isin(faces, near_b).any(1)]
    near_o = np.flatnonzero(np.linalg.norm(cw - fingertip(body)[1], axis=1) < 0.02)
    d_obj = min_distance(cw[near_o], v[hand])
    assert abs(d_body.min() - gap) < 2e-5
    for got, ids, dist in ((c.body, near_b, d_body), (c.object, near_o, d_obj)):
        clear = np.abs(dist - EPS) > 1e-6
        want = set(ids[clear & (dist <= EPS)].tolist())
        assert set(got.tolist()) & set(ids[clear].tolist()) == want
        assert set(got.tolist()) <= set(ids.tolist())
        assert len(want) >= 1


def test_nothing_beyond_the_contact_distance(body, cup):
    cw = cup_at_gap(body, cup, EPS + 0.0002)
    c = annotate(body, cw, cup[1])
    assert (len(c.body), len(c.object), c.rings_found) == (0, 0, 0)
    wider = annotate(body, cw, cup[1], epsilon=EPS + 0.0004)
    assert len(wider.body) > 0 and len(wider.object) > 0


def test_labels_name_the_touching_finger_part(body, cup):
    cv, cf = cup
    c = annotate(body, cup_at_gap(body, cup, 0.002), cf)
    assert len(c.object_labels) and set(c.object_labels.tolist()) == {RIGHT_INDEX[2] + 1}


# ---------------------------------------------------------------------------------- takes


def _static_take(tmp_path, body, cup, translations, name="take.npz", **kw):
    cv, cf = cup
    f = len(translations)
    return contact.write_take(
        tmp_path / name, model=body["path"], poses=np.repeat(body["pose"][None], f, 0),
        trans=np.zeros((f, 3)), object_rotations=np.repeat(np.eye(3)[None], f, 0),
        object_translations=translations, framerate=30.0, object_vertices=cv, object_faces=cf,
        object_name="cup", **kw)


def test_take_annotation_matches_per_frame_annotation(tmp_path, body, cup):
    cv, cf = cup
    base = cup_offset(body, tip_radius=0.025)
    offsets = np.array([[0.0, 0, 0], [0.01, 0, 0], [-0.2, 0, 0], [0.0, 0.004, 0]], np.float32)
    path = _static_take(tmp_path, body, cup, base + offsets)
    result = contact.annotate(path, chunk_frames=3)
    for f, off in enumerate(offsets):
        one = annotate(body, cv + base + off, cf)
        np.testing.assert_array_equal(result.body_contact(f), one.body)
        np.testing.assert_array_equal(result.object_contact(f), one.object)
        np.testing.assert_array_equal(result.object_labels(f)[one.object], one.object_labels)
    assert result.body_counts[2] == 0
    np.testing.assert_array_equal(result.body_heatmap, np.bincount(result.body_indices, minlength=result.body_vertices))
    assert result.penetration_vertices[0] > 0 and result.penetration_volume[0] > 0
    assert result.penetration_volume[2] == 0 and result.penetration_max[2] == 0


def test_contact_frames_follow_the_lift_and_count_rule(tmp_path, body, cup):
    """Object lifted ≥ 5 mm from its start and ≥ 50 body vertices in contact (thesis §3)."""
    inside = cup_offset(body, tip_radius=0.025)
    far = inside - [0.5, 0, 0]
    lift = lambda mm: [0, mm / 1000, 0]  # noqa: E731  (Y is up in model coordinates)
    frames = [far, inside, inside + lift(4), inside + lift(6), far + lift(6), inside + lift(-7), inside + lift(8)]
    path = _static_take(tmp_path, body, cup, np.array(frames, np.float32))
    loose = contact.annotate(path, min_contact_vertices=1)
    counts = loose.body_counts
    assert counts[0] == 0 and counts[4] == 0 and np.all(counts[[1, 2, 3, 5, 6]] > 0)
    np.testing.assert_allclose(loose.lift, [0, 0, 0, 0, 0, 0, 0] + np.array([f[1] - frames[0][1] for f in frames]), atol=1e-6)
    np.testing.assert_array_equal(loose.lifted, [False, False, False, True, True, True, True])
    np.testing.assert_array_equal(loose.contact_frames, [False, False, False, True, False, True, True])
    assert loose.grasps == [(3, 3), (5, 6)] and (loose.grasp_start, loose.release) == (3, 6)
    strict = contact.annotate(path)  # the default 50 vertices: this fingertip touches fewer
    assert counts.max() < contact.MIN_CONTACT_VERTICES and not strict.contact_frames.any()
    assert strict.grasps == [] and strict.grasp_start is None


def test_take_file_round_trip_and_mesh_reference(tmp_path, body, cup, data_dir):
    cv, cf = cup
    f = 3
    rng = np.random.default_rng(1)
    rots = hoikit.rotations.aa_to_matrix(rng.normal(0, 0.5, (f, 3)).astype(np.float32))
    common = dict(model="open", poses=rng.normal(0, 0.1, (f, 55, 3)), trans=rng.normal(0, 0.1, (f, 3)),
                  object_rotations=rots, object_translations=rng.normal(0, 0.1, (f, 3)), framerate=120.0,
                  betas=np.arange(4) / 10, expression=np.ones((f, 2)), up_axis="z")
    path = contact.write_take(tmp_path / "a.npz", object_mesh=data_dir / "meshes" / CUP[0], object_node=CUP[1], **common)
    take = contact.read_take(path)
    assert (take.format, take.model, take.num_frames, take.num_joints, take.up_axis) == ("hoikit", "open", 3, 55, "z")
    np.testing.assert_allclose(take.object_vertices, cv)
    np.testing.assert_array_equal(take.object_faces, cf)
    for key in ("poses", "trans", "object_rotations", "object_translations", "betas", "expression"):
        np.testing.assert_allclose(getattr(take, key), np.asarray(common[key], np.float32).reshape(getattr(take, key).shape), atol=1e-7)
    centroid = cv.mean(0)
    heights = np.einsum("fij,j->fi", rots, centroid) + common["object_translations"]
    np.testing.assert_allclose(take.object_heights, heights[:, 2], atol=1e-6)
    embedded = contact.read_take(contact.write_take(tmp_path / "b.npz", object_vertices=cv, object_faces=cf, **common))
    np.testing.assert_allclose(embedded.object_vertices, cv)


def _bad_take(tmp_path, **override):
    f = 2
    arrays = {"hoikit_take": np.array(1), "model": np.array("open"), "framerate": np.array(30.0),
              "poses": np.zeros((f, 55, 3)), "trans": np.zeros((f, 3)), "object_rotations": np.repeat(np.eye(3)[None], f, 0),
              "object_translations": np.zeros((f, 3)), "object_vertices": np.eye(3), "object_faces": np.array([[0, 1, 2]])}
    arrays.update(override)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    path = tmp_path / "bad.npz"
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


@pytest.mark.parametrize("override, message", [
    ({"poses": None}, "missing key 'poses'"),
    ({"trans": np.zeros((3, 3))}, "key 'trans' has shape"),
    ({"object_rotations": np.repeat(np.diag([1.0, 1.0, 2.0])[None], 2, 0)}, "not a rotation"),
    ({"object_translations": np.full((2, 3), np.nan)}, "non-finite"),
    ({"object_faces": np.array([[0, 1, 5]])}, "object_faces"),
    ({"hoikit_take": np.array(7)}, "version 7"),
    ({"up_axis": np.array("w")}, "up_axis"),
    ({"object_vertices": None, "object_faces": None}, "no object"),
    ({"framerate": np.array(-1.0)}, "framerate"),
])
def test_bad_take_files_name_the_file_and_the_problem(tmp_path, override, message):
    path = _bad_take(tmp_path, **override)
    with pytest.raises(hoikit.ModelError, match=message) as e:
        contact.read_take(path)
    assert str(path) in str(e.value)


def test_truncated_take_and_wrong_model(tmp_path, body):
    good = _bad_take(tmp_path)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:200])
    with pytest.raises(hoikit.ModelError, match="cut.npz"):
        contact.read_take(cut)
    with pytest.raises(hoikit.ModelError, match="16 joints per frame, the open model has 55"):
        contact.annotate(_bad_take(tmp_path, poses=np.zeros((2, 16, 3))), model="open")


def test_take_from_world_matrices_equals_the_file_take(tmp_path, body, cup):
    """Blender's view: armature world matrix (Z-up display, moved) and a scaled, rotated object."""
    cv, cf = cup
    base = cup_offset(body, tip_radius=0.025)
    frames = np.array([base, base + [0.003, 0.0, 0.0]], np.float32)
    file_result = contact.annotate(_static_take(tmp_path, body, cup, frames))
    arm = np.eye(4, dtype=np.float32)
    arm[:3, 3] = (1.0, -2.0, 0.5)
    scale = np.float32(2.0)
    obj = np.zeros((2, 4, 4), np.float32)
    for f, t in enumerate(frames):
        # world = arm · axes · (t + v) = arm · axes · (t + scale · (v / scale))
        m = np.eye(4, dtype=np.float32)
        m[:3, :3] = contact.BLENDER_AXES * scale
        m[:3, 3] = contact.BLENDER_AXES @ t
        obj[f] = arm @ m
    take = contact.take_from_world(model=body["path"], poses=np.repeat(body["pose"][None], 2, 0), trans=np.zeros((2, 3)),
                                   armature_world=np.repeat(arm[None], 2, 0), object_vertices=cv / scale, object_faces=cf,
                                   object_world=obj, framerate=30.0)
    assert take.up_axis == "y"
    world_result = contact.annotate(take, model=body["model"])
    for f in range(2):
        assert set(world_result.body_contact(f)) == set(file_result.body_contact(f))
        assert len(set(world_result.object_contact(f)) ^ set(file_result.object_contact(f))) <= 1
    np.testing.assert_allclose(world_result.lift, [0, 0], atol=1e-6)
    sheared = obj.copy()
    sheared[:, 0, 1] += 0.5
    with pytest.raises(hoikit.ModelError, match="sheared"):
        contact.take_from_world(model="open", poses=np.zeros((2, 55, 3)), trans=np.zeros((2, 3)),
                                armature_world=np.repeat(arm[None], 2, 0), object_vertices=cv, object_faces=cf,
                                object_world=sheared, framerate=30.0)


def test_job_reports_progress_and_cancels(tmp_path, body, cup):
    base = cup_offset(body, tip_radius=0.025)
    path = _static_take(tmp_path, body, cup, np.repeat(base[None], 40, 0))
    job = contact.start(path, chunk_frames=4)
    result = job.result()
    assert job.finished() and job.progress() == (40, 40)
    assert result.num_frames == 40 and np.all(result.body_counts == result.body_counts[0])
    with pytest.raises(ValueError, match="already taken"):
        job.result()
    cancelled = contact.start(path, chunk_frames=1)
    cancelled.cancel()
    assert cancelled.result() is None and cancelled.progress()[0] < 40


# ------------------------------------------------------------------------------ bad input


def _ball(n=16):
    from grab_format import sphere

    v, f = sphere(0.03, rings=n, segments=2 * n)
    return v.astype(np.float32), f


@pytest.mark.parametrize("case", ["degenerate", "open", "non_manifold", "empty", "far", "nan_vertex"])
def test_bad_object_meshes_give_defined_results(body, case):
    bv, bf = body["verts"], body["faces"]
    tip = fingertip(body)[1]
    v, f = _ball()
    v = v + tip + [-0.028, 0, 0]  # the ball swallows the fingertip
    if case == "degenerate":
        f = np.concatenate([f, [[0, 0, 1], [2, 2, 2]]])
        v = np.concatenate([v, [v[0], v[0]]])
        f = np.concatenate([f, [[len(v) - 2, len(v) - 1, 0]]])  # zero-area, repeated positions
    elif case == "open":
        f = f[: len(f) // 2]
    elif case == "non_manifold":
        f = np.concatenate([f, f[:5], [[0, 1, 2]]])
    elif case == "empty":
        v, f = np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
    elif case == "far":
        v = v + [100.0, 0, 0]
    elif case == "nan_vertex":
        with pytest.raises(ValueError, match="NaN"):
            contact.annotate_frame(bv, bf, body["parts"], np.where(np.arange(len(v))[:, None] == 3, np.nan, v), f)
        return
    c = contact.annotate_frame(bv, bf, body["parts"], v, f)
    if case in ("empty", "far"):
        assert (len(c.body), len(c.object), c.rings_found) == (0, 0, 0)
    else:
        assert len(c.body) > 0 and len(c.object) > 0
    assert np.all(c.object < max(len(v), 1)) and np.all(c.body < len(bv))
    if case in ("open", "non_manifold", "empty"):
        assert any("open or non-manifold" in w or "no usable triangles" in w for w in c.warnings), c.warnings


def test_bad_input_through_a_whole_take_stays_finite(tmp_path, body):
    v, f = _ball()
    v = v[: len(v) // 2 + 5]
    f = f[(f < len(v)).all(1)]  # an open cap
    tip = fingertip(body)[1]
    path = contact.write_take(tmp_path / "open.npz", model=body["path"], poses=np.repeat(body["pose"][None], 3, 0),
                              trans=np.zeros((3, 3)), object_rotations=np.repeat(np.eye(3)[None], 3, 0),
                              object_translations=np.array([tip, tip + [0.01, 0, 0], tip + [50, 0, 0]]),
                              framerate=30.0, object_vertices=v, object_faces=f)
    r = contact.annotate(path)
    assert any("open or non-manifold" in w for w in r.warnings)
    for a in (r.lift, r.penetration_max, r.penetration_mean, r.penetration_median, r.penetration_volume):
        assert np.all(np.isfinite(a))
    report = r.report()
    assert report["per_frame"]["body_contacts"][2] == 0
    empty = contact.write_take(tmp_path / "empty.npz", model=body["path"], poses=np.zeros((2, 55, 3)),
                               trans=np.zeros((2, 3)), object_rotations=np.repeat(np.eye(3)[None], 2, 0),
                               object_translations=np.zeros((2, 3)), framerate=30.0,
                               object_vertices=np.zeros((0, 3)), object_faces=np.zeros((0, 3), int))
    e = contact.annotate(empty)
    assert e.body_counts.sum() == 0 and any("no triangles" in w for w in e.warnings)


def test_penetration_volume_of_two_balls_is_the_lens(tmp_path):
    """One frame, a ball 'body' into a ball object: volume within 3 % of the closed-form lens."""
    from grab_format import sphere

    r, d = 0.04, 0.05
    bv, bf = sphere(r, rings=48, segments=96)
    body_npz = tmp_path / "ball_body.npz"
    np.savez(body_npz, v_template=bv, f=bf, weights=np.ones((len(bv), 1)), J_regressor=np.full((1, len(bv)), 1 / len(bv)),
             kintree_table=np.array([[-1], [0]]), shapedirs=np.zeros((len(bv), 3, 0)), posedirs=np.zeros((len(bv), 3, 0)))
    model = hoikit.load_model(body_npz)
    ov, of = sphere(r, rings=48, segments=96)
    path = contact.write_take(tmp_path / "lens.npz", model=body_npz, poses=np.zeros((1, 1, 3)), trans=np.zeros((1, 3)),
                              object_rotations=np.eye(3)[None], object_translations=[[0, 0, d]], framerate=1.0,
                              object_vertices=ov, object_faces=of)
    res = contact.annotate(path, model=model, voxel=0.001)
    lens = np.pi * (2 * r - d) ** 2 * (d * d + 4 * d * r) / (12 * d) * 1e6
    assert abs(res.penetration_volume[0] / lens - 1) < 0.03, (res.penetration_volume[0], lens)
    # The deepest body vertex inside the object is the body ball's pole, 2r − d deep.
    assert abs(res.penetration_max[0] - (2 * r - d)) < 1e-3 and res.penetration_vertices[0] > 0
