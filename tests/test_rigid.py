"""Rigid objects from markers (hoikit.rigid): checked against a numpy weighted Kabsch written from
the published algorithm (Kabsch 1976 / Umeyama 1991 without scale), numpy quaternion slerp, and
the real box and ART tools captures (acceptance: per-frame RMS ≤ 2 mm in ≥ 99 % of the frames
with ≥ 3 visible markers)."""
import numpy as np
import pytest

import hoikit
from hoikit import rigid
from hoikit.animation import c3d_points_m

BOX = "c3d/ezc3d_vicon_nexus_box_prop.c3d"
ART_TOOLS = "c3d/c3dorg_art_human_tools_int16.c3d"
RMS_LIMIT_M = 0.002


# ------------------------------------------------------------------------ numpy references

def kabsch_reference(source, target, weights):
    """R, t minimising Σ w |R s + t − q|² (SVD of the weighted cross-covariance)."""
    w = weights / weights.sum()
    cs, ct = w @ source, w @ target
    h = ((source - cs) * w[:, None]).T @ (target - ct)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1, 1, d]) @ u.T
    return r, ct - r @ cs


def axis_angle_matrix(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def quat_of(r):
    """Unit quaternion (w, x, y, z) of a rotation matrix (w ≥ 0 branch; fine away from 180°)."""
    w = np.sqrt(max(1e-12, 1 + np.trace(r))) / 2
    return np.array([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w)])


def slerp(q0, q1, s):
    if q0 @ q1 < 0:
        q1 = -q1
    omega = np.arccos(np.clip(q0 @ q1, -1, 1))
    return (np.sin((1 - s) * omega) * q0 + np.sin(s * omega) * q1) / np.sin(omega)


def matrix_of(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@pytest.fixture
def box_motion():
    """An 8-marker box (unequal sides) on a known tumbling path, with 0.5 mm noise."""
    rng = np.random.default_rng(7)
    shape = np.array([[x, y, z] for x in (-0.15, 0.12) for y in (-0.05, 0.07) for z in (-0.1, 0.09)])
    frames = 60
    rotations = np.stack([axis_angle_matrix([0.3, 1.0, -0.2], 3.0 * f / frames) for f in range(frames)])
    translations = np.stack([[f / frames, 0.9, -0.5 * f / frames] for f in range(frames)])
    markers = np.einsum("fij,mj->fmi", rotations, shape) + translations[:, None]
    noisy = markers + rng.normal(0, 0.0005, markers.shape)
    return shape, rotations, translations, noisy.astype(np.float32)


# ----------------------------------------------------------------------------- synthetic

def test_each_frame_is_the_weighted_kabsch_solution(box_motion):
    shape, _, _, markers = box_motion
    weights = np.linspace(0.5, 2.0, 8)
    fit = rigid.fit_rigid(markers, reference=shape, weights=weights)
    for f in range(0, len(markers), 7):
        r, t = kabsch_reference(shape, markers[f].astype(np.float64), weights)
        np.testing.assert_allclose(fit.rotations[f], r, atol=2e-6)
        np.testing.assert_allclose(fit.translations[f], t, atol=2e-6)
        residuals = np.linalg.norm(shape @ r.T + t - markers[f], axis=1)
        np.testing.assert_allclose(fit.residuals[f], residuals, atol=2e-6)
        np.testing.assert_allclose(fit.rms[f], np.sqrt(np.mean(residuals ** 2)), atol=2e-6)
    assert fit.fitted.all() and (fit.used == 8).all()


def test_estimated_reference_is_the_box_up_to_a_rigid_motion(box_motion):
    shape, rotations, translations, markers = box_motion
    fit = rigid.fit_rigid(markers)
    r, t = kabsch_reference(fit.reference.astype(np.float64), shape, np.ones(8))
    assert np.abs(fit.reference @ r.T + t - shape).max() < 0.0005  # well under the noise
    np.testing.assert_allclose(fit.reference.mean(axis=0), 0, atol=1e-6)  # centred
    # The fitted motion puts the estimated reference onto the markers at least as well as the truth.
    truth = np.einsum("fij,mj->fmi", rotations, shape) + translations[:, None]
    truth_rms = np.sqrt(np.mean(np.sum((truth - markers) ** 2, axis=-1), axis=1))
    assert np.median(fit.rms) <= np.median(truth_rms)


def test_gaps_are_slerped_held_and_flagged(box_motion):
    shape, rotations, translations, markers = box_motion
    markers = markers.copy()
    markers[20:26, 2:] = np.nan  # 2 markers left: a gap
    markers[0:3, 1:] = np.nan  # 1 left at the start: held
    markers[40] = np.inf  # non-finite samples are missing markers
    fit = rigid.fit_rigid(markers, reference=shape)
    assert (fit.flags[20:26] == rigid.BRIDGED).all() and fit.flags[40] == rigid.BRIDGED
    assert (fit.flags[0:3] == rigid.HELD).all() and (fit.used[0:3] == 0).all()
    np.testing.assert_array_equal(fit.rotations[0], fit.rotations[3])
    q0, q1 = quat_of(fit.rotations[19].astype(np.float64)), quat_of(fit.rotations[26].astype(np.float64))
    for f in range(20, 26):
        s = (f - 19) / 7
        np.testing.assert_allclose(fit.rotations[f], matrix_of(slerp(q0, q1, s)), atol=1e-5)
        expected_t = (1 - s) * fit.translations[19] + s * fit.translations[26]
        np.testing.assert_allclose(fit.translations[f], expected_t, atol=1e-6)
    assert np.isnan(fit.rms[40]) and np.isfinite(fit.rms[22])  # the 2 visible markers still count
    assert fit.fitted.sum() == len(markers) - 10


def test_collinear_markers_are_a_degenerate_gap():
    reference = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0, 0.1, 0]], dtype=np.float32)
    markers = np.repeat(reference[None], 5, axis=0).copy()
    markers[2, 3] = np.nan  # the three left are on a line
    fit = rigid.fit_rigid(markers, reference=reference)
    assert fit.flags[2] == rigid.BRIDGED | rigid.DEGENERATE
    assert fit.flags[1] == 0


def test_outliers_are_left_out_when_asked(box_motion):
    shape, _, _, markers = box_motion
    markers = markers.copy()
    markers[10, 4] += [0.03, 0, 0]  # a swapped / ghost marker 3 cm off
    kept = rigid.fit_rigid(markers, reference=shape)
    dropped = rigid.fit_rigid(markers, reference=shape, outlier_distance=0.01)
    assert kept.flags[10] == 0 and kept.rms[10] > 0.008
    assert dropped.flags[10] == rigid.OUTLIERS and dropped.used[10] == 7
    assert dropped.rms[10] < 0.0015 and dropped.residuals[10, 4] > 0.025


def test_art_axes_give_the_body_frame():
    shape = np.array([[0, 0, 0], [0, 0.02, 0], [0, 0, 0.02]])
    rotations = [axis_angle_matrix([1, 2, 3], a) for a in np.linspace(0, 2, 10)]
    markers = np.stack([shape @ r.T + [0.5, 1, 0.2] for r in rotations]).astype(np.float32)
    labels = ["Tools:TOOL1", "Tools:TOOL1Y", "Tools:TOOL1Z"]
    ids, axes = rigid.select_markers(labels, ["Tools"] * 3, art_body="tool1")
    fit = rigid.fit_rigid(markers[:, ids], axes=axes)
    np.testing.assert_allclose(fit.reference, shape, atol=1e-6)
    np.testing.assert_allclose(fit.rotations, np.stack(rotations), atol=1e-5)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="at least 3 markers"):
        rigid.fit_rigid(np.zeros((4, 2, 3)))
    with pytest.raises(ValueError, match=r"shape \(F, M, 3\)"):
        rigid.fit_rigid(np.zeros((4, 5)))
    with pytest.raises(ValueError, match="no frame shows all 4 markers"):
        rigid.fit_rigid(np.full((4, 4, 3), np.nan))
    with pytest.raises(ValueError, match="no frame has 3 or more"):
        rigid.fit_rigid(np.full((4, 4, 3), np.nan), reference=np.eye(4, 3))
    with pytest.raises(ValueError, match="weights"):
        rigid.fit_rigid(np.zeros((2, 3, 3)), reference=np.eye(3), weights=[1, -1, 1])
    with pytest.raises(ValueError, match="3 points for 4 markers"):
        rigid.fit_rigid(np.zeros((2, 4, 3)), reference=np.eye(3))


def test_marker_selection_names_what_there_is():
    labels = ["boite:a", "boite:b", "boite:c", "Daphnee:STER", "Tools:T1", "Tools:T1Y", "Tools:T1Z",
              "Tools:T2", "Tools:T2Y", "Tools:T2Z"]
    subjects = [l.split(":")[0] for l in labels]
    assert rigid.select_markers(labels, subjects, subject="BOITE") == ([0, 1, 2], None)
    assert rigid.select_markers(labels, subjects, names=["c", "a", "Boite:b"]) == ([2, 0, 1], None)
    with pytest.raises(ValueError, match=r"no subject 'nobody'; subjects are \['Daphnee', 'Tools', 'boite'\]"):
        rigid.select_markers(labels, subjects, subject="nobody")
    with pytest.raises(ValueError, match=r"2 ART bodies \(T1, T2\)"):
        rigid.select_markers(labels, subjects, subject="Tools")
    with pytest.raises(ValueError, match="at least 3 markers, 1 selected"):
        rigid.select_markers(labels, subjects, subject="Daphnee")
    with pytest.raises(ValueError, match=r"no ART body 'T3'.*\['T1', 'T2'\]"):
        rigid.select_markers(labels, subjects, art_body="T3")
    assert rigid.art_bodies(labels) == {"T1": (4, 5, 6), "T2": (7, 8, 9)}


# ----------------------------------------------------------------------- real captures

def acceptance(fit, markers):
    """Fraction of the frames with ≥ 3 visible markers whose RMS is within the limit."""
    visible = np.isfinite(markers).all(axis=-1).sum(axis=1) >= 3
    assert visible.sum() > 0
    return np.mean(fit.rms[visible] <= RMS_LIMIT_M), visible.sum()


def test_box_prop_capture(data_dir):
    c3d = hoikit.read_c3d(data_dir / BOX)
    ids, axes = rigid.select_markers(c3d.labels, c3d.subjects, subject="boite")
    assert len(ids) == 8 and axes is None
    markers = c3d_points_m(c3d)[:, ids]
    fit = rigid.fit_rigid(markers)
    share, frames = acceptance(fit, markers)
    assert frames == 580 and share >= 0.99, share
    # The box is rigid: each marker's residual is sub-millimetre almost always.
    assert np.nanpercentile(fit.residuals, 95) < 0.001
    # Its estimated shape is a flat box, about 46 × 33 × 4 cm along its principal axes.
    spans = np.sort(np.ptp(fit.reference @ np.linalg.svd(fit.reference)[2].T, axis=0))
    np.testing.assert_allclose(spans, [0.044, 0.328, 0.460], atol=0.002)


@pytest.mark.parametrize("tool", ["TOOL1", "TOOL2"])
def test_art_tools_capture(data_dir, tool):
    c3d = hoikit.read_c3d(data_dir / ART_TOOLS)
    ids, axes = rigid.select_markers(c3d.labels, c3d.subjects, art_body=tool)
    markers = c3d_points_m(c3d)[:, ids]
    fit = rigid.fit_rigid(markers, axes=axes)
    share, frames = acceptance(fit, markers)
    assert frames == 1162 and share >= 0.99, share
    # ART's axis points lie 20 mm along +Y and +Z of the body origin.
    np.testing.assert_allclose(fit.reference, [[0, 0, 0], [0, 0.02, 0], [0, 0, 0.02]], atol=2e-4)
