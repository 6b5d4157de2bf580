"""Model files: every layout/dtype variant loads to the same model; bad files give ModelError."""
import json
import subprocess
import sys

import numpy as np
import pytest

import hoikit
from hoikit.testbody import (JOINT_NAMES, MANO_PARENTS, PARENTS, UINT32_MAX, build_test_body,
                              design_joints, write_test_body, write_test_mano)

VARIANTS = {
    "default": {},
    "v1.1": dict(layout="v1.1"),
    "float32": dict(float_dtype="float32"),
    "faces_uint32": dict(face_dtype="uint32"),
    "faces_int64": dict(face_dtype="int64"),
    "kintree_uint32": dict(kintree_dtype="uint32"),
    "kintree_int64_minus1": dict(kintree_dtype="int64", kintree_root="-1"),
    "kintree_int32_minus1": dict(kintree_dtype="int32", kintree_root="-1"),
    "compressed": dict(compressed=True, float_dtype="float32"),  # float32 halves deflate time
    "fortran_order": dict(fortran=True),
    "no_extras": dict(extras=False),
    "mixed": dict(float_dtype="float32", face_dtype="uint32", kintree_dtype="uint32", fortran=True),
}


def fixed_inputs(n=6):
    rng = np.random.default_rng(42)
    pose = rng.normal(0, 0.4, (n, 55, 3))
    return dict(pose=pose, betas=rng.normal(0, 1.5, (n, 10)), expression=rng.normal(0, 1.5, (n, 10)),
                transl=rng.normal(0, 0.2, (n, 3)))


@pytest.fixture(scope="module")
def baseline(test_body_path):
    model = hoikit.load_model(test_body_path)
    return model, model.forward(**fixed_inputs())


@pytest.fixture(scope="module")
def body_arrays(test_body_path):
    """The test body's arrays; float32 (a valid variant) keeps the many rewritten files small."""
    with np.load(test_body_path, allow_pickle=True) as data:
        arrays = {k: data[k] for k in data.files}
    return {k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in arrays.items()}


@pytest.fixture(scope="module")
def mano_path(tmp_path_factory):
    return write_test_mano(tmp_path_factory.mktemp("mano") / "MANO_RIGHT.npz")


@pytest.mark.parametrize("name", list(VARIANTS))
def test_variants_give_identical_forward_results(tmp_path, baseline, name):
    base_model, (base_verts, base_joints) = baseline
    path = write_test_body(tmp_path / f"SMPLX_{name}.npz", **VARIANTS[name])
    model = hoikit.load_model(path)
    verts, joints = model.forward(**fixed_inputs())
    assert np.max(np.abs(verts - base_verts)) <= 1e-6
    assert np.max(np.abs(joints - base_joints)) <= 1e-6
    assert model.parents.tolist() == base_model.parents.tolist()
    assert np.array_equal(model.faces, base_model.faces)
    assert model.kind == "smplx" and model.num_pose_correctives == 486


def test_v11_layout_reports_300_betas_and_100_expressions(tmp_path):
    model = hoikit.load_model(write_test_body(tmp_path / "SMPLX_v11.npz", layout="v1.1"))
    assert (model.num_betas, model.num_expression) == (300, 100)
    assert model.shapedirs.shape == (model.num_vertices, 3, 300)
    assert model.exprdirs.shape == (model.num_vertices, 3, 100)
    rng = np.random.default_rng(0)
    pose, betas = rng.normal(0, 0.3, (2, 55, 3)), rng.normal(size=(2, 300))
    long_verts, _ = model.forward(pose, betas=betas, expression=rng.normal(size=(2, 100)))
    short_verts, _ = model.forward(pose, betas=betas[:, :10])
    assert np.abs(long_verts - short_verts).max() > 1e-3  # the extra components are used


def test_kind_detection(test_body_path, mano_path):
    assert hoikit.load_model(test_body_path).kind == "smplx"
    assert hoikit.load_model(test_body_path, kind="smplx").kind == "smplx"
    mano = hoikit.load_model(mano_path, kind="mano")
    assert mano.kind == "mano" and mano.num_joints == 16 and mano.num_expression == 0
    assert hoikit.load_model(mano_path).kind == "mano"


# ------------------------------------------------------------------------ the synthetic bodies


def test_test_body_has_the_official_layout(body_arrays, test_body_path):
    with np.load(test_body_path, allow_pickle=False) as d:
        v = len(d["v_template"])
        shapes = {k: d[k].shape for k in d.files if k not in ("joint2num", "part2num")}
        assert d["v_template"].dtype == np.float64 and d["kintree_table"][0, 0] == UINT32_MAX
        assert d["kintree_table"][1].tolist() == list(range(55))
        assert [-1] + d["kintree_table"][0, 1:].tolist() == PARENTS
    assert 2000 < v < 6000
    expected = {"v_template": (v, 3), "shapedirs": (v, 3, 20), "posedirs": (v, 3, 486),
                "J_regressor": (55, v), "weights": (v, 55), "kintree_table": (2, 55),
                "hands_componentsl": (45, 45), "hands_componentsr": (45, 45),
                "hands_meanl": (45,), "hands_meanr": (45,)}
    assert {k: shapes[k] for k in expected} == expected
    assert {"joint2num", "vt", "ft"} <= set(body_arrays)  # ignored extras are present


def test_test_body_is_well_formed():
    a = build_test_body(seed=0)
    w, reg = a["weights"], a["J_regressor"]
    assert np.allclose(w.sum(1), 1.0) and (w >= 0).all() and ((w > 0).sum(1) <= 4).all()
    assert np.allclose(reg.sum(1), 1.0) and (reg >= 0).all()
    joints = reg @ a["v_template"]
    assert np.abs(joints - design_joints()).max() < 0.01
    for side in "lr":
        comps = a["hands_components" + side]
        assert np.allclose(comps @ comps.T, np.eye(45)) and np.abs(a["hands_mean" + side]).max() > 0.1
    assert (np.abs(a["shapedirs"]).max((0, 1)) > 1e-3).all()  # every direction moves the body
    assert 1e-3 < np.abs(a["posedirs"]).max() < 0.01  # correctives of millimetres per unit
    faces = a["f"]
    assert faces.min() == 0 and faces.max() == len(a["v_template"]) - 1


def test_test_body_looks_like_a_person():
    v, j = build_test_body()["v_template"], design_joints()
    name = {n: i for i, n in enumerate(JOINT_NAMES)}.__getitem__
    assert 1.65 < v[:, 1].max() - v[:, 1].min() < 1.8 and v[:, 1].min() > -0.01  # Y up, on ground
    assert j[name("left_wrist"), 0] > 0.5 and j[name("right_wrist"), 0] < -0.5  # left at +X
    assert j[name("left_foot"), 2] > j[name("left_ankle"), 2]  # toes point forward, +Z
    assert j[name("head"), 1] > j[name("neck"), 1] > j[name("pelvis"), 1] > j[name("left_knee"), 1]


def test_test_body_is_deterministic_by_seed():
    a, b, c = build_test_body(seed=1), build_test_body(seed=1), build_test_body(seed=2)
    assert all(np.array_equal(a[k], b[k]) for k in ("shapedirs", "posedirs", "J_regressor"))
    assert not np.array_equal(a["posedirs"], c["posedirs"])
    assert np.array_equal(a["v_template"], c["v_template"])  # the figure itself is fixed


def test_full_size_body():
    a = build_test_body(size="full")
    assert a["v_template"].shape == (10475, 3) and a["posedirs"].shape == (10475, 3, 486)
    assert a["J_regressor"].shape == (55, 10475) and np.allclose(a["weights"].sum(1), 1.0)


def test_test_mano_layout(mano_path):
    with np.load(mano_path) as d:
        assert d["v_template"].shape == (778, 3) and d["posedirs"].shape == (778, 3, 135)
        assert d["shapedirs"].shape == (778, 3, 10) and d["J_regressor"].shape == (16, 778)
        assert d["hands_components"].shape == (45, 45) and d["hands_mean"].shape == (45,)
        assert [-1] + d["kintree_table"][0, 1:].tolist() == MANO_PARENTS
        assert d["kintree_table"][0, 0] == UINT32_MAX


# ------------------------------------------------------------------------ bad files


def save_npz(path, arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def assert_model_error(path, *fragments, kind=None):
    with pytest.raises(hoikit.ModelError) as info:
        hoikit.load_model(path, kind=kind)
    message = str(info.value)
    print(message)  # shown with -s / on failure: the messages are part of the interface
    assert isinstance(info.value, ValueError)
    assert path.name in message, message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def assert_names_key(path, key, *fragments):
    """The message quotes the offending key (the file name alone may contain the key too)."""
    return assert_model_error(path, f"'{key}'", *fragments)
    return message


@pytest.mark.parametrize("key", ["v_template", "f", "shapedirs", "posedirs", "J_regressor",
                                 "weights", "kintree_table"])
def test_missing_key(tmp_path, body_arrays, key):
    arrays = {k: v for k, v in body_arrays.items() if k != key}
    assert_names_key(save_npz(tmp_path / f"no_{key}.npz", arrays), key)


def _wrong_shapes(a):
    """key -> (array of a wrong shape, a number the message must quote as expected)."""
    v = len(a["v_template"])
    return {
        "v_template": (a["v_template"][:, :2], None),
        "posedirs": (a["posedirs"][:, :, :10], "486"),
        "weights": (a["weights"][:, :54], None),
        "J_regressor": (a["J_regressor"][:, :-1], str(v)),
        "shapedirs": (a["shapedirs"].reshape(v * 3, -1), None),
        "kintree_table": (a["kintree_table"][:, :50], None),
        "f": (a["f"][:, :2], None),
        "hands_componentsl": (a["hands_componentsl"][:, :40], "45"),
        "hands_meanr": (a["hands_meanr"][:30], "45"),
    }


WRONG_SHAPE_KEYS = ["v_template", "posedirs", "weights", "J_regressor", "shapedirs",
                    "kintree_table", "f", "hands_componentsl", "hands_meanr"]


@pytest.mark.parametrize("key", WRONG_SHAPE_KEYS)
def test_wrong_shape(tmp_path, body_arrays, key):
    bad, expected_fragment = _wrong_shapes(body_arrays)[key]
    arrays = {**body_arrays, key: bad}
    fragments = [expected_fragment] if expected_fragment else []
    assert_names_key(save_npz(tmp_path / f"bad_{key}.npz", arrays), key, *fragments)


@pytest.mark.parametrize("key", ["v_template", "posedirs", "weights", "shapedirs", "J_regressor",
                                 "hands_meanl"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_values(tmp_path, body_arrays, key, value):
    bad = body_arrays[key].copy()
    bad.reshape(-1)[len(bad.reshape(-1)) // 2] = value
    path = save_npz(tmp_path / f"nan_{key}.npz", {**body_arrays, key: bad})
    assert_names_key(path, key)


def test_face_index_out_of_range(tmp_path, body_arrays):
    faces = body_arrays["f"].copy()
    faces[7, 1] = len(body_arrays["v_template"])
    assert_names_key(save_npz(tmp_path / "bad_faces.npz", {**body_arrays, "f": faces}), "f")


@pytest.mark.parametrize("parent", [60, 40])  # out of range; a child listed before its parent
def test_bad_kintree_parents(tmp_path, body_arrays, parent):
    kt = body_arrays["kintree_table"].copy()
    kt[0, 5] = parent
    path = save_npz(tmp_path / f"bad_kintree_{parent}.npz", {**body_arrays, "kintree_table": kt})
    assert_names_key(path, "kintree_table")


def test_mano_given_as_smplx(mano_path):
    assert_model_error(mano_path, kind="smplx")


def test_smplx_given_as_mano(test_body_path):
    assert_model_error(test_body_path, kind="mano")


@pytest.mark.parametrize("fraction", [0.5, 0.05, 0.999])
def test_truncated_file(tmp_path, test_body_path, fraction):
    data = test_body_path.read_bytes()
    path = tmp_path / "truncated.npz"
    path.write_bytes(data[: int(len(data) * fraction)])
    assert_model_error(path)


def test_zero_length_and_not_a_zip(tmp_path):
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    assert_model_error(empty)
    text = tmp_path / "notes.npz"
    text.write_text("this is not a zip archive\n" * 20)
    assert_model_error(text)
    npy = tmp_path / "single.npz"
    np.save(open(npy, "wb"), np.zeros(3))  # a bare .npy, not an archive
    assert_model_error(npy)


def test_corrupted_array_header(tmp_path, test_body_path):
    data = bytearray(test_body_path.read_bytes())
    start = data.find(b"\x93NUMPY", data.find(b"posedirs.npy"))
    assert start > 0
    data[start + 12:start + 40] = b"#" * 28  # garble the npy header dict of posedirs
    path = tmp_path / "corrupted.npz"
    path.write_bytes(bytes(data))
    assert_names_key(path, "posedirs")


def test_missing_file(tmp_path):
    path = tmp_path / "SMPLX_NOPE.npz"
    with pytest.raises((hoikit.ModelError, OSError)) as info:
        hoikit.load_model(path)
    assert path.name in str(info.value)


@pytest.mark.parametrize("delta", [-1, 5])
def test_template_with_wrong_vertex_count(tmp_path, test_body_path, delta):
    model = hoikit.load_model(test_body_path)
    n = model.num_vertices + delta
    ply = tmp_path / "subject_wrong.ply"
    header = f"ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n" \
             "property float z\nend_header\n"
    ply.write_text(header + "0.1 0.2 0.3\n" * n)
    with pytest.raises(hoikit.ModelError) as info:
        model.with_template(ply)
    message = str(info.value)
    assert ply.name in message and str(n) in message and str(model.num_vertices) in message


def test_template_not_a_ply(tmp_path, test_body_path):
    model = hoikit.load_model(test_body_path)
    bad = tmp_path / "garbage.ply"
    bad.write_bytes(b"\x00\x01garbage")
    with pytest.raises(hoikit.ModelError) as info:
        model.with_template(bad)
    assert bad.name in str(info.value)


# ------------------------------------------------------------------------ command line


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "hoikit.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=60)


def test_cli_body_info_json(test_body_path, mano_path):
    for path in (test_body_path, mano_path):
        result = run_cli("body", "info", path, "--json")
        assert result.returncode == 0, result.stderr
        info = json.loads(result.stdout)
        model = hoikit.load_model(path)
        assert info == json.loads(json.dumps(model.info()))
        with np.load(path, allow_pickle=True) as data:
            assert info["vertices"] == len(data["v_template"])
            assert info["faces"] == len(data["f"])
            assert info["joints"] == data["weights"].shape[1]
            assert info["pose_correctives"] == data["posedirs"].shape[2]
    body = json.loads(run_cli("body", "info", test_body_path, "--json").stdout)
    assert (body["kind"], body["betas"], body["expression"]) == ("smplx", 10, 10)
    assert body["hand_pca"] == ["left", "right"] and 1.6 < body["height_m"] < 1.8


@pytest.mark.parametrize("content", [b"", b"not a zip", None])
def test_cli_bad_file_is_one_line(tmp_path, content):
    path = tmp_path / "BROKEN_MODEL.npz"
    if content is not None:
        path.write_bytes(content)
    result = run_cli("body", "info", path, "--json")
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and path.name in lines[0], result.stderr
    assert result.stdout == ""


# --------------------------------------------------------------------------------------------
# The legacy .pkl form of the official MANO download (chumpy arrays, scipy sparse J_regressor,
# Python 2 strings), written by hoikit.legacy_pickle without chumpy or scipy.

@pytest.mark.parametrize("side", ["right", "left"])
def test_legacy_mano_pkl_reads_as_its_npz(tmp_path, side):
    from hoikit import legacy_pickle
    from hoikit.testbody import build_test_mano, write_test_mano

    arrays = build_test_mano(side, seed=3)
    pkl = legacy_pickle.write_mano_pkl(tmp_path / f"MANO_{side.upper()}.pkl", arrays)
    assert b"chumpy.reordering\nSelect" in pkl.read_bytes() and b"scipy.sparse.csc\ncsc_matrix" in pkl.read_bytes()
    from_pkl = hoikit.load_model(pkl, kind="mano")
    from_npz = hoikit.load_model(write_test_mano(tmp_path / f"MANO_{side.upper()}.npz", side=side, seed=3))
    assert from_pkl.kind == "mano" and from_pkl.has_hand_pca(side) and not from_pkl.has_hand_pca(
        "left" if side == "right" else "right")
    for name in ("v_template", "shapedirs", "posedirs", "weights", "j_regressor", "faces", "parents"):
        np.testing.assert_array_equal(getattr(from_pkl, name), getattr(from_npz, name), err_msg=name)
    np.testing.assert_array_equal(np.asarray(from_pkl.j_regressor), arrays["J_regressor"].astype(np.float32))
    rng = np.random.default_rng(0)
    pose = rng.normal(0, 0.4, (5, 16, 3))
    betas = rng.normal(0, 1, (5, 10))
    np.testing.assert_array_equal(from_pkl.forward(pose, betas=betas)[0], from_npz.forward(pose, betas=betas)[0])


def _legacy_dict(tmp_path, name, obj):
    from hoikit import legacy_pickle

    path = tmp_path / name
    path.write_bytes(legacy_pickle.dumps(obj))
    return path


def test_legacy_pkl_bad_input(tmp_path):
    from hoikit import legacy_pickle
    from hoikit.testbody import build_test_mano

    arrays = build_test_mano("right")
    good = legacy_pickle.write_mano_pkl(tmp_path / "MANO_RIGHT.pkl", arrays).read_bytes()
    truncated = tmp_path / "MANO_TRUNCATED.pkl"
    truncated.write_bytes(good[: len(good) // 2])
    assert_model_error(truncated, "truncated")
    computed = legacy_pickle._Stand("chumpy.ch_ops", "add", {"a": 1, "b": 2})
    assert_model_error(_legacy_dict(tmp_path, "MANO_OPS.pkl", {**arrays, "v_template": computed}),
                       "chumpy.ch_ops.add", "not allowed")
    bad_select = legacy_pickle.chumpy_select(arrays["shapedirs"])
    bad_select.state["idxs"] = bad_select.state["idxs"] + 1  # one past the end
    assert_model_error(_legacy_dict(tmp_path, "MANO_SELECT.pkl", {**arrays, "shapedirs": bad_select}), "Select")
    assert_model_error(_legacy_dict(tmp_path, "MANO_LIST.pkl", [1, 2, 3]), "not a model dict")
    no_x = legacy_pickle._Stand("chumpy.ch", "Ch", {"_itr": None})
    assert_model_error(_legacy_dict(tmp_path, "MANO_NOX.pkl", {**arrays, "weights": no_x}), "'x'")
