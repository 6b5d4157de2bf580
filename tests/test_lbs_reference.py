"""The Rust forward pass (through ``hoikit``) against the independent numpy reference."""
import numpy as np
import pytest

import hoikit
from hoikit import rotations
from hoikit.testbody import write_test_mano
import reference_smplx as ref

TOL = 1e-5  # metres; the core works in float32
FRAMES = 100
ROTS = ["aa", "matrix", "6d_row", "6d_col"]


def load_with_kernel(path, kernel):
    """HOIKIT_LBS_KERNEL is read when a model loads; "auto" is AMX bf16x3 where the CPU has it."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOIKIT_LBS_KERNEL", kernel)
        return hoikit.load_model(path)


# Every forward test runs with the fastest kernel, with the best plain-f32 one and with the
# portable f32 SGEMM.
@pytest.fixture(scope="module", params=["auto", "f32", "sgemm"])
def body(request, test_body_path):
    model = load_with_kernel(test_body_path, request.param)
    if request.param != "auto":
        assert model.lbs_kernel in ({"f32-avx512", "f32-sgemm"} if request.param == "f32" else {"f32-sgemm"})
    return model, ref.ReferenceModel(test_body_path)


@pytest.fixture(scope="module", params=["right", "left"])
def mano(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("mano") / f"MANO_{request.param.upper()}.npz"
    write_test_mano(path, side=request.param, seed=3)
    return hoikit.load_model(path), ref.ReferenceModel(path), request.param


def random_aa(rng, n, joints, scale=0.4):
    aa = rng.normal(0.0, scale, (n, joints, 3))
    aa[:, 0] = rng.normal(0.0, 1.2, (n, 3))  # global orientation spans large angles
    return aa


def pose_in(form, aa, rng):
    """The same rotations in the given input form (6D inputs are scaled and slightly skewed)."""
    R = ref.batch_rodrigues(aa)
    if form == "aa":
        return aa
    if form == "matrix":
        return R
    six = ref.matrix_to_rot6d_row(R) if form == "6d_row" else ref.matrix_to_rot6d_col(R)
    return six * rng.uniform(0.5, 2.0, six.shape[:-1] + (1,)) + rng.normal(0, 0.05, six.shape)


def max_err(a, b):
    return float(np.max(np.abs(np.asarray(a, np.float64) - b)))


# ------------------------------------------------------------------------ forward


@pytest.mark.parametrize("correctives", [True, False])
@pytest.mark.parametrize("rot", ROTS)
def test_forward_matches_reference(body, rot, correctives):
    model, reference = body
    rng = np.random.default_rng(ROTS.index(rot) + 10 * correctives)
    pose = pose_in(rot, random_aa(rng, FRAMES, 55), rng)
    kw = dict(betas=rng.normal(0, 1.5, (FRAMES, 10)), expression=rng.normal(0, 1.5, (FRAMES, 10)),
              transl=rng.normal(0, 0.5, (FRAMES, 3)), correctives=correctives)
    verts, joints = model.forward(pose, rot=rot, **kw)
    rv, rj = reference.forward(pose, rot=rot, **kw)
    assert verts.shape == (FRAMES, model.num_vertices, 3) and joints.shape == (FRAMES, 55, 3)
    assert verts.dtype == np.float32
    assert max_err(verts, rv) <= TOL
    assert max_err(joints, rj) <= TOL
    # the comparison is meaningful: poses move the body far, correctives by millimetres
    assert np.abs(rv - reference.shaped_vertices(kw["betas"], kw["expression"], FRAMES)).max() > 0.3
    other, _ = reference.forward(pose, rot=rot, **{**kw, "correctives": not correctives})
    assert np.abs(other - rv).max() > 1e-3


def test_transl_is_added_after_skinning(body):
    model, reference = body
    rng = np.random.default_rng(1)
    aa = random_aa(rng, 5, 55)
    base, base_j = model.forward(aa)
    shared, shared_j = model.forward(aa, transl=np.array([0.3, -1.0, 2.0]))
    assert max_err(shared - base, np.array([0.3, -1.0, 2.0])) <= 1e-6
    assert max_err(shared_j - base_j, np.array([0.3, -1.0, 2.0])) <= 1e-6
    t = rng.normal(0, 1, (5, 3))
    verts, _ = model.forward(aa, transl=t)
    assert max_err(verts, reference.forward(aa, transl=t)[0]) <= TOL


def test_unbatched_input_gives_unbatched_output(body):
    model, reference = body
    rng = np.random.default_rng(2)
    aa = random_aa(rng, 1, 55)[0]
    betas, expr = rng.normal(size=10), rng.normal(size=10)
    verts, joints = model.forward(aa, betas=betas, expression=expr, transl=[0.1, 0.2, 0.3])
    assert verts.shape == (model.num_vertices, 3) and joints.shape == (55, 3)
    rv, rj = reference.forward(aa[None], betas=betas, expression=expr, transl=[0.1, 0.2, 0.3])
    assert max_err(verts, rv[0]) <= TOL and max_err(joints, rj[0]) <= TOL
    mats, _ = model.forward(ref.batch_rodrigues(aa), rot="matrix", betas=betas, expression=expr)
    assert mats.shape == (model.num_vertices, 3)


def test_shared_and_partial_shape_coefficients(body):
    model, reference = body
    rng = np.random.default_rng(3)
    aa = random_aa(rng, 4, 55)
    betas, expr = rng.normal(size=4), rng.normal(size=3)  # fewer than 10: the rest are zero
    shared, _ = model.forward(aa, betas=betas, expression=expr)
    tiled, _ = model.forward(aa, betas=np.tile(betas, (4, 1)), expression=np.tile(expr, (4, 1)))
    padded, _ = model.forward(aa, betas=np.pad(betas, (0, 6)), expression=np.pad(expr, (0, 7)))
    assert max_err(shared, tiled) <= 1e-6 and max_err(shared, padded) <= 1e-6
    assert max_err(shared, reference.forward(aa, betas=betas, expression=expr)[0]) <= TOL


def test_float32_input_matches(body):
    model, reference = body
    rng = np.random.default_rng(4)
    aa = random_aa(rng, 8, 55).astype(np.float32)
    verts, _ = model.forward(aa, betas=rng.normal(size=10).astype(np.float32))
    assert np.isfinite(verts).all()
    zero_pose, _ = model.forward(np.zeros((2, 55, 3)))  # the 1e-8 of batch_rodrigues: no NaN at 0
    assert max_err(zero_pose, reference.v_template[None]) <= TOL


def test_mano_forward_matches_reference(mano):
    model, reference, side = mano
    assert model.kind == "mano" and model.num_joints == 16 and model.num_vertices == 778
    assert model.has_hand_pca(side)
    rng = np.random.default_rng(5)
    for rot in ROTS:
        pose = pose_in(rot, random_aa(rng, 50, 16, scale=0.5), rng)
        kw = dict(betas=rng.normal(0, 2, (50, 10)), transl=rng.normal(0, 0.3, (50, 3)))
        verts, joints = model.forward(pose, rot=rot, **kw)
        rv, rj = reference.forward(pose, rot=rot, **kw)
        assert max_err(verts, rv) <= TOL and max_err(joints, rj) <= TOL, rot


# ------------------------------------------------------------------------ full pose


@pytest.mark.parametrize("flat", [False, True])
@pytest.mark.parametrize("k", [6, 12, 45])
def test_smplx_full_pose_with_pca(body, k, flat):
    model, reference = body
    rng = np.random.default_rng(k + flat)
    parts = dict(global_orient=rng.normal(0, 1, (6, 3)), body_pose=rng.normal(0, 0.3, (6, 63)),
                 jaw_pose=rng.normal(0, 0.2, (6, 3)), leye_pose=rng.normal(0, 0.2, (6, 3)),
                 reye_pose=rng.normal(0, 0.2, (6, 3)), left_hand_pose=rng.normal(0, 1, (6, k)),
                 right_hand_pose=rng.normal(0, 1, (6, k)))
    got = model.full_pose(**parts, use_pca=True, num_pca_comps=k, flat_hand_mean=flat)
    want = reference.full_pose_smplx(**parts, use_pca=True, num_pca_comps=k, flat_hand_mean=flat)
    assert got.shape == (6, 55, 3)
    assert max_err(got, want) <= 1e-5
    if k == 45:  # unlike MANO, SMPL-X keeps PCA on with 45 components
        raw = parts["left_hand_pose"] + (0 if flat else reference.hand_mean["left"])
        assert np.abs(got[:, 25:40].reshape(6, 45) - raw).max() > 0.1
    verts, _ = model.forward(got)
    assert max_err(verts, reference.forward(want)[0]) <= TOL


@pytest.mark.parametrize("flat", [False, True])
def test_smplx_full_pose_without_pca(body, flat):
    model, reference = body
    rng = np.random.default_rng(20 + flat)
    parts = dict(global_orient=rng.normal(size=3), body_pose=rng.normal(0, 0.3, 63),
                 left_hand_pose=rng.normal(0, 0.3, 45), right_hand_pose=rng.normal(0, 0.3, 45))
    got = model.full_pose(**parts, use_pca=False, flat_hand_mean=flat)
    want = reference.full_pose_smplx(**parts, use_pca=False, flat_hand_mean=flat)
    assert got.shape == (1, 55, 3)
    assert max_err(got, want) <= 1e-6


@pytest.mark.parametrize("flat", [False, True])
def test_smplx_full_pose_missing_parts(body, flat):
    model, reference = body
    got = model.full_pose(np.zeros(3), np.zeros(63), flat_hand_mean=flat)
    want = reference.full_pose_smplx(np.zeros(3), np.zeros(63), flat_hand_mean=flat)
    assert max_err(got, want) <= 1e-6
    hands = got[0, 25:].reshape(-1)
    mean = np.concatenate([reference.hand_mean["left"], reference.hand_mean["right"]])
    assert max_err(hands, 0.0 if flat else mean) <= 1e-6
    assert np.abs(mean).max() > 0.1  # the hand means of the test body are not zero


@pytest.mark.parametrize("flat", [False, True])
@pytest.mark.parametrize("k", [6, 24, 45])
def test_mano_full_pose(mano, k, flat):
    model, reference, _ = mano
    rng = np.random.default_rng(k)
    go, hand = rng.normal(size=(4, 3)), rng.normal(0, 0.5, (4, k))
    got = model.full_pose(go, hand, num_pca_comps=k, flat_hand_mean=flat)
    want = reference.full_pose_mano(go, hand, num_pca_comps=k, flat_hand_mean=flat)
    assert got.shape == (4, 16, 3)
    assert max_err(got, want) <= 1e-5
    if k == 45:  # the MANO layer turns PCA off here: the 45 numbers are axis-angle
        mean = 0 if flat else reference.hand_mean["hand"]
        assert max_err(got[:, 1:].reshape(4, 45), hand + mean) <= 1e-6
    aa45 = rng.normal(size=45)
    no_pca = model.full_pose(go, aa45, use_pca=False, flat_hand_mean=flat)
    want = reference.full_pose_mano(go, aa45, use_pca=False, flat_hand_mean=flat)
    assert max_err(no_pca, want) <= 1e-6


# ------------------------------------------------------------------------ shape queries


def test_shaped_vertices_and_joints_rest(body):
    model, reference = body
    rng = np.random.default_rng(6)
    betas, expr = rng.normal(0, 2, 10), rng.normal(0, 2, 10)
    want = reference.shaped_vertices(betas, expr)[0]
    assert max_err(model.shaped_vertices(betas, expr), want) <= 1e-6
    assert max_err(model.shaped_vertices(), reference.v_template) <= 1e-6
    assert max_err(model.joints_rest(betas), reference.joints_rest(betas)[0]) <= 1e-6
    assert max_err(model.joints_rest(), reference.j_regressor @ reference.v_template) <= 1e-6
    tall = model.height(np.eye(10)[0] * 2.0)
    assert 1.6 < model.height() < 1.8 and tall > model.height() + 0.1


def test_model_arrays_match_the_file(body):
    model, reference = body
    assert (model.num_betas, model.num_expression, model.num_pose_correctives) == (10, 10, 486)
    assert model.parents.tolist() == reference.parents.tolist()
    assert np.array_equal(model.faces, reference.faces)
    for got, want in ((model.v_template, reference.v_template), (model.weights, reference.weights),
                      (model.j_regressor, reference.j_regressor),
                      (model.shapedirs, reference.shapedirs), (model.exprdirs, reference.exprdirs),
                      (model.posedirs, reference.posedirs.T.reshape(-1, 3, 486)),
                      (model.hand_components("left"), reference.hand_components["left"]),
                      (model.hand_mean("right"), reference.hand_mean["right"])):
        assert got.shape == want.shape
        assert max_err(got, want) <= 1e-6


# ------------------------------------------------------------------------ rotations


def test_rotation_helpers_agree_with_reference():
    rng = np.random.default_rng(7)
    aa = np.concatenate([rng.normal(0, 1, (200, 3)), np.zeros((1, 3)), [[1e-7, 0, 0]],
                         [[0, 0, np.pi - 1e-4]]])
    R = ref.batch_rodrigues(aa)
    assert max_err(rotations.aa_to_matrix(aa), R) <= 1e-6
    d6 = rng.normal(size=(200, 6))
    assert max_err(rotations.rot6d_to_matrix(d6, "row"), ref.rot6d_row_to_matrix(d6)) <= 1e-5
    assert max_err(rotations.rot6d_to_matrix(d6, "col"), ref.rot6d_col_to_matrix(d6)) <= 1e-5
    assert np.abs(ref.rot6d_row_to_matrix(d6) - ref.rot6d_col_to_matrix(d6)).max() > 0.5
    assert max_err(rotations.matrix_to_rot6d(R, "row"), ref.matrix_to_rot6d_row(R)) <= 1e-6
    assert max_err(rotations.matrix_to_rot6d(R, "col"), ref.matrix_to_rot6d_col(R)) <= 1e-6
    local = ref.batch_rodrigues(rng.normal(0, 0.5, (3, 55, 3)))
    assert max_err(rotations.pose_features(local), ref.pose_features(local)) <= 1e-6


def test_rotation_round_trips():
    rng = np.random.default_rng(8)
    axis = ref._normalize(rng.normal(size=(300, 3)))
    aa = axis * rng.uniform(0, np.pi - 1e-2, (300, 1))
    back = rotations.matrix_to_aa(rotations.aa_to_matrix(aa))
    assert max_err(back, aa) <= 1e-4
    q = rotations.aa_to_quat(aa)
    half = np.linalg.norm(aa, axis=1) / 2
    assert max_err(q[:, 0], np.cos(half)) <= 1e-6
    assert max_err(q[:, 1:], axis * np.sin(half)[:, None]) <= 1e-6
    assert max_err(rotations.quat_to_aa(q), aa) <= 1e-4
    R = ref.batch_rodrigues(aa)
    for conv in ("row", "col"):
        six = rotations.matrix_to_rot6d(R, conv)
        assert max_err(rotations.rot6d_to_matrix(six, conv), R) <= 1e-5
    assert rotations.aa_to_matrix(np.zeros((2, 4, 3))).shape == (2, 4, 3, 3)


# ------------------------------------------------------------------------ personal templates


def write_ply(path, verts, faces, binary, extra_props=False):
    """A minimal PLY writer (GRAB templates are PLY meshes); optional normals and colours."""
    n = len(verts)
    props = ["float x", "float y", "float z"]
    if extra_props:
        props = ["double x", "double y", "double z", "float nx", "float ny", "float nz",
                 "uchar red", "uchar green", "uchar blue"]
    fmt = "binary_little_endian" if binary else "ascii"
    header = "\n".join(["ply", f"format {fmt} 1.0", "comment hoikit test template",
                        f"element vertex {n}", *[f"property {p}" for p in props],
                        f"element face {len(faces)}", "property list uchar int vertex_indices",
                        "end_header"]) + "\n"
    normals = ref._normalize(verts - verts.mean(0))
    with open(path, "wb") as fh:
        fh.write(header.encode())
        if binary:
            fh.write(_binary_ply_body(verts, faces, normals, extra_props))
        else:
            fh.write(_ascii_ply_body(verts, faces, normals, extra_props).encode())


def _binary_ply_body(verts, faces, normals, extra_props):
    if extra_props:
        dt = np.dtype([("p", "<f8", 3), ("n", "<f4", 3), ("c", "u1", 3)])
        rows = np.zeros(len(verts), dt)
        rows["p"], rows["n"], rows["c"] = verts, normals, 200
    else:
        rows = verts.astype("<f4")
    fdt = np.dtype([("k", "u1"), ("i", "<i4", 3)])
    frows = np.zeros(len(faces), fdt)
    frows["k"], frows["i"] = 3, faces
    return rows.tobytes() + frows.tobytes()


def _ascii_ply_body(verts, faces, normals, extra_props):
    if extra_props:
        lines = [f"{x!r} {y!r} {z!r} {a:.5f} {b:.5f} {c:.5f} 200 180 160"
                 for (x, y, z), (a, b, c) in zip(verts.tolist(), normals.tolist())]
    else:
        lines = [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts.tolist()]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces.tolist()]
    return "\n".join(lines) + "\n"


def personal_template(reference, seed=9):
    """A plausible subject: the template scaled and smoothly deformed (not a blend shape)."""
    v = reference.v_template
    bump = 0.01 * np.sin(7 * v[:, [1, 2, 0]])
    return (v * [1.03, 0.97, 1.05] + bump).astype(np.float32).astype(np.float64)


@pytest.mark.parametrize("extra_props", [False, True])
@pytest.mark.parametrize("binary", [False, True])
def test_with_template_matches_reference(body, tmp_path, test_body_path, binary, extra_props):
    model, reference = body
    verts = personal_template(reference)
    ply = tmp_path / f"s1_{'bin' if binary else 'ascii'}.ply"
    write_ply(ply, verts, reference.faces, binary, extra_props)
    subject = model.with_template(ply)
    assert max_err(subject.v_template, verts) <= 1e-6
    assert max_err(model.v_template, reference.v_template) <= 1e-6  # the original is unchanged
    want = ref.ReferenceModel(test_body_path, v_template=verts)
    rng = np.random.default_rng(10)
    aa, betas = random_aa(rng, 10, 55), rng.normal(size=(10, 10))
    verts_got, joints_got = subject.forward(aa, betas=betas)
    verts_want, joints_want = want.forward(aa, betas=betas)
    assert max_err(verts_got, verts_want) <= TOL and max_err(joints_got, joints_want) <= TOL
    assert np.abs(verts_want - reference.forward(aa, betas=betas)[0]).max() > 0.02
