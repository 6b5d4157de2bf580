"""``hoikit contacts`` end to end: a GRAB-format sequence (tests/grab_format.py) with the object
placed at the right hand, against a per-frame reference built from hoikit's GRAB reconstruction
(motion.read_grab: personal template, PCA hands, row-vector object motion); the comparison with
the file's own labels against numpy; hoikit takes with --reference; one-line errors."""
import json
import subprocess
import sys

import numpy as np
import pytest

import hoikit
from hoikit import contact, motion
from hoikit.testbody import JOINT_NAMES, write_test_body, write_test_mano

from grab_format import write_grab_sequence
from reference_smplx import ReferenceModel

RIGHT_INDEX3 = JOINT_NAMES.index("right_index3")
CONTACT_FRAMES = (2, 3, 4)


def run_cli(*args):
    cmd = [sys.executable, "-m", "hoikit", "contacts", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def test_body_path(tmp_path_factory):
    """The full-size synthetic SMPL-X body: its fingers are fine enough for 50 contact vertices."""
    return write_test_body(tmp_path_factory.mktemp("full_body") / "SMPLX_FULL.npz", size="full")


@pytest.fixture(scope="module")
def grab(tmp_path_factory, test_body_path):
    """A GRAB sequence whose ball is moved onto the right index finger in CONTACT_FRAMES and lifted."""
    d = tmp_path_factory.mktemp("grab_contacts")
    mano = {s: ReferenceModel(write_test_mano(d / f"MANO_{s}.npz", side=s)).v_template for s in ("left", "right")}
    template = ReferenceModel(test_body_path).v_template * 1.02
    w = write_grab_sequence(d / "GRAB", template, mano, frames=7, obj="ball")
    seq = motion.read_grab(w["path"])
    _, joints = seq.body_vertices(test_body_path)
    obj = w["data"]["object"]["params"]
    transl = obj["transl"].copy()
    for f in CONTACT_FRAMES:  # the 5 cm ball 4 cm from the fingertip joint: the finger goes in
        transl[f] = joints[f, RIGHT_INDEX3] + np.float32([0.0, 0.0, -0.04])
    transl[CONTACT_FRAMES[0]:, 2] += 0.01  # GRAB is Z-up: lifted 1 cm from frame 2 on
    transl[0] = transl[1] = transl[CONTACT_FRAMES[0]] - [0, 0, 0.01]
    transl[1, 0] += 0.5  # frame 1: lying at the start height, far from the hand
    transl[0, 0] += 0.5
    obj["transl"] = transl
    data = {k: v for k, v in w["data"].items()}
    np.savez(w["path"], **data)
    w["transl"] = transl
    return w


def reference_frames(grab, model_path):
    """Per-frame annotation of GRAB's own reconstruction (world body; the object's column
    rotations, checked against GRAB's row convention in test_grab), in the object's frame."""
    seq = motion.read_grab(grab["path"])
    model = seq.body_model(model_path)
    verts, _ = seq.body_vertices(model_path)
    rot, transl = seq.object_rotations().astype(np.float64), seq.object.params["transl"].astype(np.float64)
    local = np.einsum("fvi,fij->fvj", verts - transl[:, None], rot)  # Rᵀ (v − t), row by row
    parts = contact.body_parts(model)
    mesh, faces = seq.object.vertices, seq.object.faces
    return [contact.annotate_frame(local[f], model.faces, parts, mesh, faces) for f in range(len(verts))], seq


def test_grab_sequence_end_to_end(tmp_path, grab, test_body_path):
    report_path, csv_path = tmp_path / "r.json", tmp_path / "r.csv"
    out = run_cli(grab["path"], "--model", test_body_path, "--report", report_path, "--csv", csv_path)
    assert out.returncode == 0, out.stderr
    assert "annotated 7 frames" in out.stdout
    report = json.loads(report_path.read_text())
    frames, seq = reference_frames(grab, test_body_path)
    assert report["format"] == "grab" and report["frames"] == 7 and report["framerate"] == 120.0
    counts = report["per_frame"]["body_contacts"]
    assert counts == [len(f.body) for f in frames]
    assert report["per_frame"]["object_contacts"] == [len(f.object) for f in frames]
    assert all(counts[f] > 0 for f in CONTACT_FRAMES) and counts[0] == counts[1] == 0
    lift = grab["transl"][:, 2] - grab["transl"][0, 2]
    np.testing.assert_allclose(report["per_frame"]["lift_m"], lift, atol=1e-6)
    want = (np.abs(lift) >= contact.LIFT_DISTANCE) & (np.array(counts) >= contact.MIN_CONTACT_VERTICES)
    assert report["per_frame"]["contact_frame"] == want.tolist()
    for key in ("penetration_depth_max_m", "penetration_depth_mean_m", "penetration_depth_median_m",
                "penetration_volume_max_cm3", "foot_sliding", "contact_ratio", "contact_consistency_m"):
        assert key in report["metrics"], key
    assert report["metrics"]["penetration_depth_max_m"] > 0.005  # the finger is 1 cm deep in the ball
    rows = csv_path.read_text().splitlines()
    assert len(rows) == 8 and rows[0].startswith("frame,time_s,body_contacts")
    assert [int(r.split(",")[2]) for r in rows[1:]] == counts
    # The API gives the same, with every vertex.
    result = contact.annotate(grab["path"], model=test_body_path)
    for f, one in enumerate(frames):
        np.testing.assert_array_equal(result.body_contact(f), one.body)
        np.testing.assert_array_equal(result.object_contact(f), one.object)
        np.testing.assert_array_equal(result.object_labels(f)[one.object], one.object_labels)
    assert seq.obj_name == "ball"


def test_comparison_with_the_stored_grab_labels(tmp_path, grab, test_body_path):
    """GRAB's labels are the reference: contact ratio and contact consistency (chamfer between
    the two object contact sets, mesh frame) recomputed with numpy."""
    result = contact.annotate(grab["path"], model=test_body_path)
    labels = grab["data"]["contact"]
    lifted = np.abs(grab["transl"][:, 2] - grab["transl"][0, 2]) >= contact.LIFT_DISTANCE
    ref_cf = lifted & ((labels["body"] > 0).sum(1) >= contact.MIN_CONTACT_VERTICES)
    ours = result.contact_frames
    ratio = (ref_cf & ours).sum() / ref_cf.sum()
    mesh = grab["object_mesh"][0]
    distances, without = [], 0
    for f in range(7):
        t, g = mesh[labels["object"][f] > 0], mesh[result.object_mask(f)]
        if not len(t):
            continue
        if not len(g):
            without += 1
            continue
        d = np.linalg.norm(g[:, None] - t[None], axis=-1)
        distances.append((d.min(1).mean() + d.min(0).mean()) / 2)
    m = result.metrics()
    assert ref_cf.sum() > 0 and ours.sum() > 0
    assert m["contact_ratio"] == pytest.approx(ratio)
    assert m["contact_consistency_m"] == pytest.approx(np.mean(distances), rel=1e-5)
    assert m["reference_grasp_frames_without_contact"] == without
    assert result.report()["metrics"]["reference"] == "stored labels"


def test_hoikit_take_against_itself(tmp_path, grab, test_body_path):
    """The GRAB sequence rewritten as a hoikit take (GRAB's full pose, template and Z up)."""
    take = contact.read_take(grab["path"])
    seq = motion.read_grab(grab["path"])
    path = contact.write_take(tmp_path / "t.npz", model=test_body_path, poses=seq.body_full_pose(seq.body_model(test_body_path)),
                              trans=take.trans, expression=take.expression, model_template=take.template_path,
                              object_rotations=take.object_rotations, object_translations=take.object_translations,
                              framerate=take.framerate, object_vertices=take.object_vertices, object_faces=take.object_faces,
                              up_axis="z")
    report_path = tmp_path / "self.json"
    out = run_cli(path, "--report", report_path, "--reference", path)
    assert out.returncode == 0, out.stderr
    report = json.loads(report_path.read_text())
    grab_report = contact.annotate(grab["path"], model=test_body_path).report()
    assert report["per_frame"]["body_contacts"] == grab_report["per_frame"]["body_contacts"]
    assert report["metrics"]["contact_ratio"] == 1.0 and report["metrics"]["contact_consistency_m"] == 0.0
    assert report["metrics"]["reference"] == str(path) and report["format"] == "hoikit"


@pytest.mark.parametrize("case", ["missing", "no_model", "truncated", "not_a_take", "bad_epsilon"])
def test_errors_are_one_line_and_exit_1(tmp_path, grab, case):
    args = {"missing": [tmp_path / "nope.npz"], "no_model": [grab["path"]]}.get(case)
    if case == "truncated":
        cut = tmp_path / "cut.npz"
        cut.write_bytes(grab["path"].read_bytes()[:500])
        args = [cut, "--model", "open"]
    elif case == "not_a_take":
        other = tmp_path / "other.npz"
        np.savez(other, something=np.zeros(3))
        args = [other, "--model", "open"]
    elif case == "bad_epsilon":
        args = [grab["path"], "--model", "open", "--epsilon-mm", "-1"]
    out = run_cli(*args, "--report", tmp_path / "r.json")
    assert out.returncode == 1, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hoikit: error: "), out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "r.json").exists()
    expect = {"missing": "nope.npz", "no_model": "gender", "truncated": "cut.npz", "not_a_take": "neither a hoikit take",
              "bad_epsilon": "epsilon"}[case]
    assert expect in lines[0]
