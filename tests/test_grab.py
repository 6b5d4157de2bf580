"""GRAB sequences: a file written in GRAB's format (tests/grab_format.py) reads back with every key,
and hoikit's reconstruction matches an independent numpy reference of GRAB's own (official-models.md
§6): body via SMPL-X with the personal template, 24 PCA components and flat_hand_mean=False; hands
via MANO with flat_hand_mean=True; objects with the row-vector rotation convention."""
import os
import pickle
import shutil
import struct
import zipfile

import numpy as np
import pytest

import hoikit
from hoikit import motion
from hoikit.testbody import write_test_mano

from grab_format import write_grab_sequence
from reference_smplx import ReferenceModel, batch_rodrigues


@pytest.fixture(scope="module")
def models(tmp_path_factory, test_body_path):
    d = tmp_path_factory.mktemp("mano")
    mano = {side: write_test_mano(d / f"MANO_{side.upper()}.npz", side=side) for side in ("left", "right")}
    return {"body": test_body_path, "mano": mano}


def _templates(models, seed=1):
    rng = np.random.default_rng(seed)
    body = ReferenceModel(models["body"]).v_template
    body = body * 1.03 + rng.normal(0, 0.002, body.shape)
    hands = {s: ReferenceModel(p).v_template + rng.normal(0, 0.001, (778, 3)) for s, p in models["mano"].items()}
    return body, hands


@pytest.fixture(scope="module")
def grab(tmp_path_factory, models):
    body, hands = _templates(models)
    written = write_grab_sequence(tmp_path_factory.mktemp("GRAB"), body, hands)
    written.update(body_template=body, hand_templates=hands)
    return written


def _fresh(tmp_path, models, **kw):
    body, hands = _templates(models)
    return write_grab_sequence(tmp_path / "GRAB", body, hands, **kw)


def test_every_key_reads_back(grab):
    seq = motion.read_grab(grab["path"])
    data = grab["data"]
    assert (seq.gender, seq.sbj_id, seq.obj_name, seq.motion_intent) == ("male", "s1", "cube", "lift")
    assert (seq.framerate, seq.n_frames, seq.n_comps, seq.num_frames, seq.rate) == (120.0, 6, 24, 6, 120.0)
    for part in ("body", "lhand", "rhand", "object", "table"):
        got = getattr(seq, part).params
        assert list(got) == list(data[part]["params"])
        for k, v in data[part]["params"].items():
            assert got[k].dtype == np.float32 and got[k].shape == v.shape
            np.testing.assert_array_equal(got[k], v)
    for part in ("body", "lhand", "rhand"):
        sub = getattr(seq, part)
        assert sub.vtemp == grab["rel"][part]
        assert sub.vtemp_path.samefile(grab["root"] / grab["rel"][part])
    assert seq.object.mesh == grab["rel"]["object"]
    assert seq.table.mesh == grab["rel"]["table"]
    np.testing.assert_allclose(seq.body.template, grab["body_template"], atol=1e-6)
    np.testing.assert_allclose(seq.rhand.template, grab["hand_templates"]["right"], atol=1e-6)
    v, f = grab["object_mesh"]
    np.testing.assert_allclose(seq.object.vertices, v, atol=1e-7)
    np.testing.assert_array_equal(seq.object.faces, f)
    np.testing.assert_array_equal(seq.contact.body, data["contact"]["body"])
    np.testing.assert_array_equal(seq.contact.object, data["contact"]["object"])


@pytest.mark.parametrize("scalars_as_objects", [False, True])
@pytest.mark.parametrize("float_dtype", [np.float32, np.float64])
def test_scalar_and_dtype_variants(tmp_path, models, scalars_as_objects, float_dtype):
    w = _fresh(tmp_path, models, scalars_as_objects=scalars_as_objects, float_dtype=float_dtype, frames=3)
    with np.load(w["path"], allow_pickle=True) as z:  # our own file; the variants differ as intended
        assert (z["gender"].dtype.kind == "O") == scalars_as_objects
    seq = motion.read_grab(w["path"])
    assert (seq.gender, seq.framerate, seq.n_frames) == ("male", 120.0, 3)
    np.testing.assert_allclose(seq.body.params["body_pose"], w["data"]["body"]["params"]["body_pose"], atol=1e-7)


def test_body_matches_grab_reconstruction(grab, models):
    seq = motion.read_grab(grab["path"])
    verts, joints = seq.body_vertices(models["body"])
    p = grab["data"]["body"]["params"]
    ref = ReferenceModel(models["body"], v_template=grab["body_template"])
    pose = ref.full_pose_smplx(p["global_orient"], p["body_pose"], p["jaw_pose"], p["leye_pose"], p["reye_pose"],
                               p["left_hand_pose"], p["right_hand_pose"], use_pca=True, num_pca_comps=24,
                               flat_hand_mean=False)
    rv, rj = ref.forward(pose, expression=p["expression"], transl=p["transl"])
    err_v, err_j = np.abs(verts - rv).max(), np.abs(joints - rj).max()
    print(f"GRAB body: max vertex error {err_v:.2e} m, joint error {err_j:.2e} m")
    assert err_v < 1e-5 and err_j < 1e-5
    assert np.abs(rv - rv.mean(axis=(0, 1))).max() > 0.3  # a real, posed body, not a degenerate one
    one, _ = seq.body_vertices(models["body"], frames=4)
    np.testing.assert_allclose(one[0], verts[4], atol=1e-6)


def test_flat_hand_mean_matters_for_the_body(grab, models):
    """The check above would catch GRAB's hand-mean convention being dropped."""
    seq = motion.read_grab(grab["path"])
    p = grab["data"]["body"]["params"]
    m = seq.body_model(models["body"])
    flat = m.full_pose(p["global_orient"], p["body_pose"], left_hand_pose=p["left_hand_pose"],
                       right_hand_pose=p["right_hand_pose"], num_pca_comps=24, flat_hand_mean=True)
    assert np.abs(flat - seq.body_full_pose(m)).max() > 0.05


@pytest.mark.parametrize("side", ["left", "right"])
def test_hands_match_grab_reconstruction(grab, models, side):
    seq = motion.read_grab(grab["path"])
    verts, joints = seq.hand_vertices(side, models["mano"][side])
    p = grab["data"]["lhand" if side == "left" else "rhand"]["params"]
    ref = ReferenceModel(models["mano"][side], v_template=grab["hand_templates"][side])
    pose = ref.full_pose_mano(p["global_orient"], p["hand_pose"], use_pca=True, num_pca_comps=24, flat_hand_mean=True)
    rv, rj = ref.forward(pose, transl=p["transl"])
    err = max(np.abs(verts - rv).max(), np.abs(joints - rj).max())
    print(f"GRAB {side} hand: max error {err:.2e} m")
    assert err < 1e-5
    with pytest.raises(ValueError, match="not a"):
        seq.hand_vertices(side, models["mano"]["right" if side == "left" else "left"])


def _row_reference(grab, key):
    v = grab["object_mesh"][0] if key == "object" else grab["table_mesh"][0]
    p = grab["data"][key]["params"]
    R = batch_rodrigues(p["global_orient"].astype(np.float64))
    return v, p, np.einsum("vi,fij->fvj", v, R) + p["transl"][:, None].astype(np.float64), R


@pytest.mark.parametrize("key", ["object", "table"])
def test_rigid_vertices_use_the_row_convention(grab, key):
    seq = motion.read_grab(grab["path"])
    v, p, want, R = _row_reference(grab, key)
    got = seq.object_vertices() if key == "object" else seq.table_vertices()
    err = np.abs(got - want).max()
    print(f"GRAB {key}: max vertex error {err:.2e} m")
    assert err < 1e-6
    column_mistake = np.einsum("fij,vj->fvi", R, v) + p["transl"][:, None]
    assert np.abs(column_mistake - want).max() > 1e-2  # the transposed convention is caught
    rots = seq.object_rotations() if key == "object" else seq.table_rotations()
    via_columns = np.einsum("fij,vj->fvi", rots.astype(np.float64), v) + p["transl"][:, None]
    assert np.abs(via_columns - want).max() < 1e-6
    np.testing.assert_allclose(np.einsum("fij,fkj->fik", rots, rots), np.broadcast_to(np.eye(3), rots.shape), atol=1e-6)
    some = seq.object_vertices(frames=[2, 5]) if key == "object" else seq.table_vertices(frames=5)
    np.testing.assert_allclose(some[-1], want[5], atol=1e-6)


def test_mesh_next_to_the_sequence_is_accepted(tmp_path, models):
    w = _fresh(tmp_path, models)
    obj = w["root"] / w["rel"]["object"]
    shutil.move(obj, w["path"].parent / obj.name)
    seq = motion.read_grab(w["path"])
    assert seq.object.mesh_path == w["path"].parent / obj.name


def test_missing_mesh_names_the_sequence_and_the_path(tmp_path, models):
    w = _fresh(tmp_path, models)
    (w["root"] / w["rel"]["object"]).unlink()
    with pytest.raises(hoikit.ModelError) as e:
        motion.read_grab(w["path"])
    msg = str(e.value)
    assert str(w["path"]) in msg and w["rel"]["object"] in msg and "object.object_mesh" in msg
    seq = motion.read_grab(w["path"], meshes=False)  # the file itself still reads
    assert seq.object.vertices is None and seq.object.mesh_path is None
    with pytest.raises(hoikit.ModelError, match="without meshes"):
        seq.object_vertices()
    (w["root"] / w["rel"]["lhand"]).unlink()
    with pytest.raises(hoikit.ModelError, match="lhand.vtemp 'tools/subject_meshes/male/s1_lhand.ply' not found"):
        motion.read_grab(w["path"])


def test_truncated_and_corrupt_files(tmp_path, grab):
    raw = grab["path"].read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(hoikit.ModelError, match="cut.npz"):
        motion.read_grab(cut)
    with zipfile.ZipFile(grab["path"]) as z:
        members = {n: z.read(n) for n in z.namelist()}
    body = bytearray(members["body.npy"])
    body[len(body) // 2: len(body) // 2 + 64] = b"\xff" * 64  # garbage inside the pickle
    broken = tmp_path / "broken.npz"
    with zipfile.ZipFile(broken, "w") as z:
        for n, b in members.items():
            z.writestr(n, bytes(body) if n == "body.npy" else b)
    with pytest.raises(hoikit.ModelError, match=r"broken.npz: key 'body"):
        motion.read_grab(broken)
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    with pytest.raises(hoikit.ModelError, match="empty"):
        motion.read_grab(empty)


class _Payload:
    """Unpickling this runs ``os.system`` — what np.load(allow_pickle=True) would do."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _replace_member(src, dst, name, payload: bytes):
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(dst, "w") as out:
        for n in z.namelist():
            out.writestr(n, payload if n == name else z.read(n))


def _object_npy(pickle_bytes: bytes) -> bytes:
    header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }"
    header = header.ljust(117) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode() + pickle_bytes


def test_disallowed_globals_are_rejected_without_running(tmp_path, grab):
    marker = tmp_path / "executed"
    evil = tmp_path / "evil.npz"
    _replace_member(grab["path"], evil, "body.npy", _object_npy(pickle.dumps(
        np.array({"params": _Payload(marker)}, dtype=object), protocol=3)))
    with pytest.raises(hoikit.ModelError, match=r"evil.npz: key 'body'.*global 'posix.system' is not allowed"):
        motion.read_grab(evil)
    assert not marker.exists()
    hand_made = tmp_path / "eval.npz"  # os.system by name, as a hand-written exploit would say it
    _replace_member(grab["path"], hand_made, "object.npy",
                    _object_npy(b"\x80\x02cos\nsystem\nX\x05\x00\x00\x00touch\x85R."))
    with pytest.raises(hoikit.ModelError, match="'os.system' is not allowed"):
        motion.read_grab(hand_made)
    with np.load(evil, allow_pickle=True) as z:  # the payload is live: numpy's pickle would run it
        z["body"]
    assert marker.exists()


def test_inspect_grab(grab):
    info = motion.inspect(grab["path"])
    assert info["kind"] == "grab" and info["frames"] == 6 and info["rate"] == 120.0
    assert info["units"] == "m" and info["subjects"] == ["s1"] and len(info["labels"]) == 55
    assert "frame" not in info
    f = motion.inspect(grab["path"], frame=3)
    assert f["model"] == "open" and f["frame"]["index"] == 3 and f["frame"]["valid"] == 55
    p = grab["data"]["body"]["params"]
    _, joints = hoikit.open_body().forward(p["fullpose"][3].reshape(55, 3), transl=p["transl"][3])
    pts = np.array([f["frame"]["points"][n] for n in info["labels"]])
    np.testing.assert_allclose(pts, joints, atol=1e-6)
    np.testing.assert_allclose(f["frame"]["bbox"], [joints.min(0), joints.max(0)], atol=1e-6)
    with pytest.raises(hoikit.ModelError, match="outside"):
        motion.inspect(grab["path"], frame=6)


def test_random_corruption_never_crashes(tmp_path, grab):
    """Seeded mutations of the pickled members: each read either succeeds or raises a ModelError
    naming the file; never a panic (reported as an internal error) or another exception."""
    rng = np.random.default_rng(7)
    with zipfile.ZipFile(grab["path"]) as z:
        members = {n: z.read(n) for n in z.namelist()}
    outcomes = {"ok": 0, "error": 0}
    for trial in range(150):
        name = ["body.npy", "object.npy", "contact.npy", "rhand.npy"][trial % 4]
        data = bytearray(members[name])
        for _ in range(rng.integers(1, 4)):
            i = int(rng.integers(128, len(data)))  # past the .npy header, inside the pickle
            if rng.random() < 0.2:
                del data[i:]
            else:
                data[i] = int(rng.integers(0, 256))
        path = tmp_path / f"m{trial}.npz"
        _replace_member(grab["path"], path, name, bytes(data))
        try:
            motion.read_grab(path, meshes=False)
            outcomes["ok"] += 1
        except hoikit.ModelError as e:
            assert f"m{trial}.npz" in str(e) and "internal error" not in str(e), str(e)
            outcomes["error"] += 1
    assert outcomes["error"] > 50, outcomes
