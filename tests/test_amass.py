"""AMASS-style motion files: SMPL-X (165) and SMPL-H (156) poses written here with numpy, every
frame-rate key spelling, gender as str / bytes / object, and bad inputs naming file and key."""
import numpy as np
import pytest

import hoikit
from hoikit import motion


def _amass(path, width=165, frames=7, rate_key="mocap_frame_rate", rate=120.0, gender=np.array("female"),
           model_type="smplx", seed=0, **override):
    rng = np.random.default_rng(seed)
    arrays = {
        "poses": rng.normal(0, 0.4, (frames, width)),
        "trans": rng.normal(0, 0.5, (frames, 3)),
        "betas": rng.normal(0, 1.0, 16),
        "gender": gender,
        rate_key: np.array(rate),
        "dmpls": np.zeros((frames, 8)),  # present in AMASS SMPL-H files; ignored
    }
    if model_type is not None:
        arrays["surface_model_type"] = np.array(model_type)
    arrays.update(override)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)
    return arrays


def test_smplx_sequence(tmp_path):
    a = _amass(tmp_path / "x.npz")
    s = motion.read_amass(tmp_path / "x.npz")
    assert (s.num_frames, s.rate, s.gender, s.model_type) == (7, 120.0, "female", "smplx")
    assert s.full_pose.shape == (7, 55, 3) and s.full_pose.dtype == np.float32
    np.testing.assert_allclose(s.full_pose, a["poses"].reshape(7, 55, 3), atol=1e-7)
    np.testing.assert_allclose(s.trans, a["trans"], atol=1e-7)
    np.testing.assert_allclose(s.betas, a["betas"], atol=1e-7)
    assert s.betas.shape == (16,)


def test_smplh_hands_move_to_the_smplx_hand_joints(tmp_path):
    a = _amass(tmp_path / "h.npz", width=156, rate_key="mocap_framerate", model_type=None)
    s = motion.read_amass(tmp_path / "h.npz")
    assert s.model_type == "smplh" and s.full_pose.shape == (7, 55, 3)
    p = a["poses"].reshape(7, 52, 3)
    np.testing.assert_allclose(s.full_pose[:, :22], p[:, :22], atol=1e-7)   # body
    assert not s.full_pose[:, 22:25].any()                                  # jaw, eyes
    np.testing.assert_allclose(s.full_pose[:, 25:40], p[:, 22:37], atol=1e-7)  # left hand
    np.testing.assert_allclose(s.full_pose[:, 40:55], p[:, 37:52], atol=1e-7)  # right hand


@pytest.mark.parametrize("key", ["mocap_framerate", "mocap_frame_rate", "fps"])
@pytest.mark.parametrize("rate", [59.94, 100, np.float32(30.0)])
def test_every_rate_key_spelling(tmp_path, key, rate):
    _amass(tmp_path / "r.npz", rate_key=key, rate=rate)
    assert motion.read_amass(tmp_path / "r.npz").rate == pytest.approx(float(rate))


@pytest.mark.parametrize("gender, want", [
    (np.array("male"), "male"),                       # <U4, AMASS SMPL-X
    (np.array(b"female"), "female"),                  # |S6, files written under Python 2
    (np.array("neutral", dtype=object), "neutral"),   # a pickled 0-d object array
    (np.array("male\x00"), "male"),
])
def test_gender_forms(tmp_path, gender, want):
    _amass(tmp_path / "g.npz", gender=gender)
    assert motion.read_amass(tmp_path / "g.npz").gender == want


@pytest.mark.parametrize("override, message", [
    ({"poses": None}, "missing key 'poses'"),
    ({"trans": None}, "missing key 'trans'"),
    ({"betas": None}, "missing key 'betas'"),
    ({"gender": None}, "missing key 'gender'"),
    ({"mocap_frame_rate": None}, "missing the frame rate .*mocap_framerate' or 'mocap_frame_rate' or 'fps'"),
    ({"poses": np.zeros((7, 150))}, "key 'poses' has 150 columns, expected 156 .SMPL-H. or 165 .SMPL-X."),
    ({"poses": np.zeros(165)}, r"key 'poses' has shape \[165\]"),
    ({"trans": np.zeros((6, 3))}, "key 'trans' has 6 frames, 'poses' has 7"),
    ({"trans": np.zeros((7, 2))}, r"key 'trans' has shape \[7, 2\], expected \(N, 3\)"),
    ({"trans": np.full((7, 3), np.nan)}, "key 'trans' has a non-finite value at frame 0, column 0"),
    ({"betas": np.array([0.0, np.inf])}, "key 'betas' contains a non-finite value"),
    ({"mocap_frame_rate": np.array(0.0)}, "key 'mocap_frame_rate' must be a positive number"),
    ({"mocap_frame_rate": np.array("fast")}, "key 'mocap_frame_rate' must be a positive number"),
    ({"gender": np.array(3)}, "key 'gender' must be a string"),
    ({"surface_model_type": np.array("smplh")}, "surface_model_type' says 'smplh' but 'poses' has the width of smplx"),
    ({"poses": np.array(["a"] * 165)}, "key 'poses' is not numeric"),
])
def test_bad_inputs_name_file_and_key(tmp_path, override, message):
    path = tmp_path / "bad.npz"
    _amass(path, **override)
    with pytest.raises(hoikit.ModelError, match=f"bad.npz: .*{message}"):
        motion.read_amass(path)


def test_nan_in_poses_names_the_frame(tmp_path):
    poses = np.zeros((7, 165))
    poses[5, 70] = np.nan
    _amass(tmp_path / "n.npz", poses=poses)
    with pytest.raises(hoikit.ModelError, match="key 'poses' has a non-finite value at frame 5, column 70"):
        motion.read_amass(tmp_path / "n.npz")


def test_not_an_npz(tmp_path):
    p = tmp_path / "junk.npz"
    p.write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(hoikit.ModelError, match="junk.npz"):
        motion.read_amass(p)


def test_resampled_sequence(tmp_path):
    _amass(tmp_path / "x.npz", frames=121)
    s = motion.read_amass(tmp_path / "x.npz").resampled(30)
    assert (s.num_frames, s.rate) == (31, 30.0) and s.full_pose.shape == (31, 55, 3) and s.trans.shape == (31, 3)
    full = motion.read_amass(tmp_path / "x.npz")
    np.testing.assert_array_equal(s.full_pose[7], full.full_pose[28])  # 120 → 30: every 4th frame
    np.testing.assert_allclose(s.trans[30], full.trans[120], atol=1e-7)


def test_inspect_amass(tmp_path):
    a = _amass(tmp_path / "x.npz")
    info = motion.inspect(tmp_path / "x.npz")
    assert info["kind"] == "amass" and info["frames"] == 7 and info["rate"] == 120.0
    assert info["units"] == "m" and info["subjects"] == [] and info["labels"][22] == "jaw"
    f = motion.inspect(tmp_path / "x.npz", frame=2)
    assert f["model"] == "open" and f["frame"]["valid"] == 55
    _, joints = hoikit.open_body().forward(a["poses"][2].reshape(55, 3), transl=a["trans"][2])
    pts = np.array([f["frame"]["points"][n] for n in info["labels"]])
    np.testing.assert_allclose(pts, joints, atol=1e-6)
    assert np.ptp(pts, axis=0).max() > 0.3


def test_body_kind_says_which_body_the_betas_belong_to(tmp_path):
    # AMASS betas are SMPL(-X) betas; a hoikit fit of the open body records that its betas are
    # the open body's own, so importers know whether they may apply them.
    _amass(tmp_path / "amass.npz")
    _amass(tmp_path / "fit.npz", hoikit_body=np.array("open"))
    assert motion.read_amass(tmp_path / "amass.npz").body_kind == ""
    assert motion.read_amass(tmp_path / "fit.npz").body_kind == "open"
