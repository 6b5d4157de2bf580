"""hoikit.nets: GRIP's input features (the 4830-wide CNet and 1890-wide RNet inputs), the BPS
bases and the official object-point sampling, checked against the independent numpy brute force
of grip_features_reference.py and against the test vectors printed in official-models.md §5.2
(hard-coded below; the document itself is never opened).

hoikit.nets is imported inside each test, so while the API is missing every test here fails
(never skips) and the rest of the suite still runs.
"""
import re

import numpy as np
import pytest

import grip_features_reference as gref

TOL = 1e-5  # |native − numpy| ≤ TOL · max(1, |numpy|), element-wise


def nets():
    import hoikit.nets

    return hoikit.nets


def assert_features(got, want, blocks, what):
    """``got`` float32 with ``want``'s shape, finite, within TOL; a failure names the block."""
    assert isinstance(got, np.ndarray), type(got)
    assert got.dtype == np.float32, got.dtype
    assert got.shape == want.shape, (got.shape, want.shape)
    assert np.all(np.isfinite(got)), f"{what}: non-finite output"
    err = np.abs(got.astype(np.float64) - want)
    bad = err > TOL * np.maximum(1.0, np.abs(want))
    if bad.any():
        lines = []
        for name, sl in gref.block_slices(blocks).items():
            block_bad = bad[:, sl]
            if block_bad.any():
                row, col = np.argwhere(block_bad)[0]
                worst = float(err[:, sl].max())
                lines.append(f"{name}: {int(block_bad.sum())} bad, max err {worst:.3g}, first at row "
                             f"{row} col {sl.start + col}: native {got[row, sl.start + col]!r} vs "
                             f"numpy {want[row, sl.start + col]!r}")
        raise AssertionError(f"{what}: native features differ from numpy:\n  " + "\n  ".join(lines))


def message_of(excinfo):
    text = str(excinfo.value)
    assert text, "empty error message"
    return text


# ------------------------------------------------------------------------------ the reference


# §5.2's test vectors (float64 before the cast), as printed.
PRINTED = {
    "obj": dict(p0=("-0.06837413", "0.0723453", "-0.00427133"),
                p1=("0.04002497", "0.11915933", "0.04715853"), total="1.024200017"),
    "goal_rh": dict(p0=("-0.0911655", "0.0964604", "-0.00569511"), total="1.365600023"),
    "goal_hd": dict(p0=("-0.03131513", "0.03313391", "-0.00195626"), total="2.808567218"),
    "grip_rh": dict(p0=("0.0115316", "-0.19397129", "0.02079309"),
                    p1=("0.03758469", "-0.19395452", "0.00132642"), total="-78.538174990"),
}
# name → (function name, positional args)
BASES = {
    "obj": ("bps_sphere", (1024, 0.15)),
    "goal_rh": ("bps_sphere", (1024, 0.2)),
    "goal_hd": ("bps_sphere", (2048, 0.15)),
    "grip_rh": ("bps_hemisphere", (1024, 0.2, "-y")),
}


def half_digit(printed):
    """Half a unit of the last printed decimal."""
    return 0.5 * 10.0 ** -len(printed.split(".")[1])


def assert_printed(points, name, point_slack, total_slack):
    points = np.asarray(points, np.float64)
    for key in ("p0", "p1"):
        if key in PRINTED[name]:
            row = points[int(key[1])]
            for axis, printed in enumerate(PRINTED[name][key]):
                tol = half_digit(printed) + point_slack
                assert abs(row[axis] - float(printed)) <= tol, (name, key, axis, row[axis], printed)
    printed = PRINTED[name]["total"]
    total = float(points.sum())
    assert abs(total - float(printed)) <= half_digit(printed) + total_slack, (name, total, printed)


def test_the_reference_reproduces_the_documented_bases_and_sampling():
    """The numpy side itself, without hoikit: §5.2's vectors, legacy choice, feature widths."""
    for name, (function, args) in BASES.items():
        points = getattr(gref, function)(*args, dtype=np.float64)
        assert points.shape == (args[0], 3)
        assert_printed(points, name, point_slack=1e-12, total_slack=1e-9)
        assert np.linalg.norm(points, axis=1).max() <= args[1]
    half = gref.bps_hemisphere(1024, 0.2, "-y", dtype=np.float64)
    assert np.all(np.diff(half[:, 1]) >= 0) and 0 < (half[:, 1] > 0).sum() < 30
    for n, k in [(5000, 2048), (2048, 2048), (3, 2)]:
        ids = gref.sample_ids(n, k)
        np.random.seed(100)
        assert np.array_equal(ids, np.random.choice(n, k, replace=False))
        assert np.array_equal(ids, np.random.RandomState(100).permutation(n)[:k])
    assert sum(w for _, w in gref.CNET_BLOCKS) == 4830
    assert sum(w for _, w in gref.RNET_BLOCKS) == 1890
    rng = np.random.default_rng(0)
    q, p = rng.standard_normal((300, 3)) * 0.1 + 0.8, rng.standard_normal((500, 3)) * 0.05 + 0.8
    np.testing.assert_allclose(gref.nearest_distances(q, p), gref._nearest_distances_plain(q, p),
                               rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------ BPS bases


@pytest.mark.parametrize("name", list(BASES))
def test_bps_basis_equals_numpy_exactly(name):
    function, args = BASES[name]
    got = getattr(nets(), function)(*args)
    assert isinstance(got, np.ndarray) and got.dtype == np.float32, type(got)
    assert got.shape == (args[0], 3)
    want = getattr(gref, function)(*args)
    assert np.array_equal(got, want), (
        f"{name}: {int((got != want).sum())} coordinates differ, max {np.abs(got - want).max():.3g}")


@pytest.mark.parametrize("name", list(BASES))
def test_bps_basis_matches_the_printed_test_vectors(name):
    function, args = BASES[name]
    got = getattr(nets(), function)(*args)
    # the float32 cast moves a coordinate by ≤ 1e-8 and the 1024–2048-point sum by ≤ ~2e-7
    assert_printed(got, name, point_slack=1e-8, total_slack=5e-7)


def test_bps_keyword_arguments_and_other_seeds():
    mod = nets()
    assert np.array_equal(mod.bps_sphere(n=300, radius=1.0, seed=7), gref.bps_sphere(300, 1.0, seed=7))
    assert np.array_equal(mod.bps_sphere(1, 0.5), gref.bps_sphere(1, 0.5))
    assert np.array_equal(mod.bps_hemisphere(n=200, radius=0.3, axis="-y", seed=21),
                          gref.bps_hemisphere(200, 0.3, "-y", seed=21))
    assert np.array_equal(mod.bps_hemisphere(1024, 0.2), gref.bps_hemisphere(1024, 0.2, "-y"))


@pytest.mark.parametrize("axis", ["y", "-w", "", "up"])
def test_bps_hemisphere_bad_axis_is_a_value_error(axis):
    with pytest.raises(ValueError):
        nets().bps_hemisphere(16, 0.2, axis=axis)


# ----------------------------------------------------------------------- object-point sampling


@pytest.mark.parametrize("n, k", [(5000, 2048), (2048, 2048), (70000, 2048), (3, 2), (1, 1)])
def test_sample_ids_equal_numpy_legacy_choice(n, k):
    got = nets().sample_ids(n, k)
    assert isinstance(got, np.ndarray) and got.dtype == np.int64, type(got)
    assert got.shape == (k,)
    assert np.array_equal(got, np.random.RandomState(100).choice(n, k, replace=False))


def test_sample_ids_other_seed():
    got = nets().sample_ids(10000, 500, seed=3)
    assert np.array_equal(got, np.random.RandomState(3).choice(10000, 500, replace=False))


def test_sample_ids_larger_than_the_population_is_a_value_error():
    with pytest.raises(ValueError):
        nets().sample_ids(3, 4)


# -------------------------------------------------------------------------------- CNet features


CNET_ARGS = ("local_rotmats", "betas", "rh_verts", "lh_verts", "obj_points", "rh_wrist_rot",
             "lh_wrist_rot", "rh_middle1", "lh_middle1", "basis_rh", "basis_lh")


@pytest.fixture(scope="module")
def cnet_case():
    """A 14-frame sequence and its numpy features (made once: the brute force takes ~1 s)."""
    kwargs = gref.random_cnet_sequence(14, seed=1)
    return kwargs, gref.cnet_inputs(**kwargs)


def test_cnet_inputs_match_the_reference(cnet_case):
    kwargs, want = cnet_case
    got = nets().grip_cnet_inputs(**kwargs)
    assert_features(got, want, gref.CNET_BLOCKS, "grip_cnet_inputs T=14")


@pytest.mark.parametrize("n_frames", [1, 2, 3])
def test_cnet_inputs_edge_padding_of_short_sequences(n_frames):
    """Windows clamp to the sequence: T=1 repeats the single frame (distance velocity 0), T=2
    uses frame 1 for every later window frame; P other than 2048."""
    kwargs = gref.random_cnet_sequence(n_frames, seed=10 + n_frames, n_points=700)
    got = nets().grip_cnet_inputs(**kwargs)
    assert_features(got, gref.cnet_inputs(**kwargs), gref.CNET_BLOCKS, f"grip_cnet_inputs T={n_frames}")


def test_cnet_inputs_positional_order_and_fps():
    kwargs = gref.random_cnet_sequence(5, seed=4, n_points=600)
    mod = nets()
    positional = mod.grip_cnet_inputs(*(kwargs[name] for name in CNET_ARGS))
    assert_features(positional, gref.cnet_inputs(**kwargs), gref.CNET_BLOCKS, "positional")
    got = mod.grip_cnet_inputs(**kwargs, fps=60)
    assert_features(got, gref.cnet_inputs(**kwargs, fps=60), gref.CNET_BLOCKS, "fps=60")


def test_cnet_inputs_take_float32_and_non_contiguous_arrays():
    kwargs = gref.random_cnet_sequence(4, seed=5, n_points=800)
    args32 = {name: np.asarray(value, np.float32) for name, value in kwargs.items()}
    args32["obj_points"] = np.asfortranarray(args32["obj_points"])
    args32["rh_verts"] = np.ascontiguousarray(args32["rh_verts"][:, ::-1])[:, ::-1]  # negative stride
    args32["local_rotmats"] = np.swapaxes(np.swapaxes(args32["local_rotmats"], 0, 1).copy(), 0, 1)
    want = gref.cnet_inputs(**{name: value.astype(np.float64) for name, value in args32.items()})
    got = nets().grip_cnet_inputs(**args32)
    assert_features(got, want, gref.CNET_BLOCKS, "float32 / non-contiguous")


def _nan_at(array, index, value=np.nan):
    array = np.array(array, np.float64)
    array[index] = value
    return array


CNET_BAD = {
    "obj_points has T+1 frames": ("obj_points", lambda a: np.concatenate([a, a[-1:]])),
    "rh_middle1 has T-1 frames": ("rh_middle1", lambda a: a[:-1]),
    "lh_wrist_rot has T-1 frames": ("lh_wrist_rot", lambda a: a[1:]),
    "lh_verts has 98 vertices": ("lh_verts", lambda a: a[:, :98]),
    "rh_verts has 98 vertices": ("rh_verts", lambda a: a[:, 1:]),
    "NaN in obj_points": ("obj_points", lambda a: _nan_at(a, (2, 100, 1))),
    "inf in rh_verts": ("rh_verts", lambda a: _nan_at(a, (1, 7, 0), np.inf)),
    "basis_lh has 1000 points": ("basis_lh", lambda a: a[:1000]),
    "local_rotmats has 54 joints": ("local_rotmats", lambda a: a[:, :54]),
    "betas has 11 values": ("betas", lambda a: np.concatenate([a, [0.0]])),
    "obj_points has no points": ("obj_points", lambda a: a[:, :0]),
}


@pytest.mark.parametrize("case", list(CNET_BAD))
def test_cnet_bad_input_is_a_value_error_naming_the_argument(case):
    name, spoil = CNET_BAD[case]
    kwargs = gref.random_cnet_sequence(4, seed=6, n_points=300)
    kwargs[name] = spoil(kwargs[name])
    with pytest.raises(ValueError) as excinfo:
        nets().grip_cnet_inputs(**kwargs)
    text = message_of(excinfo)
    assert re.search(rf"\b{name}\b", text), f"{case}: '{name}' not named in: {text}"


# -------------------------------------------------------------------------------- RNet features


def test_rnet_inputs_match_the_reference():
    kwargs = gref.random_rnet_rows(3, seed=2)
    got = nets().grip_rnet_inputs(**kwargs)
    assert_features(got, gref.rnet_inputs(**kwargs), gref.RNET_BLOCKS, "grip_rnet_inputs N=3")


def test_rnet_inputs_positional_order_single_row():
    kwargs = gref.random_rnet_rows(1, seed=3, n_points=500)
    order = ("fullpose_rotmats", "betas", "rh_verts778", "lh_verts778", "obj_points")
    got = nets().grip_rnet_inputs(*(kwargs[name] for name in order))
    assert_features(got, gref.rnet_inputs(**kwargs), gref.RNET_BLOCKS, "grip_rnet_inputs N=1")


RNET_BAD = {
    "rh_verts778 has 777 vertices": ("rh_verts778", lambda a: a[:, :777]),
    "lh_verts778 has N+1 rows": ("lh_verts778", lambda a: np.concatenate([a, a[-1:]])),
    "fullpose_rotmats has 54 joints": ("fullpose_rotmats", lambda a: a[:, 1:]),
    "obj_points has N-1 rows": ("obj_points", lambda a: a[1:]),
    "NaN in lh_verts778": ("lh_verts778", lambda a: _nan_at(a, (0, 5, 2))),
    "betas has 9 values": ("betas", lambda a: a[:9]),
}


@pytest.mark.parametrize("case", list(RNET_BAD))
def test_rnet_bad_input_is_a_value_error_naming_the_argument(case):
    name, spoil = RNET_BAD[case]
    kwargs = gref.random_rnet_rows(2, seed=7, n_points=300)
    kwargs[name] = spoil(kwargs[name])
    with pytest.raises(ValueError) as excinfo:
        nets().grip_rnet_inputs(**kwargs)
    text = message_of(excinfo)
    assert re.search(rf"\b{name}\b", text), f"{case}: '{name}' not named in: {text}"


# -------------------------------------------------------------------------------- ANet features


ANET_ARGS = ("current_rotmats", "noisy_rotmats", "betas", "rh_h", "lh_h", "rh_p", "lh_p",
             "obj_points", "obj_transl")


@pytest.fixture(scope="module")
def anet_case():
    """A 14-frame sequence (the right hand still at frame 5, the left at frame 9: the cosine
    feature's b vector is 0 there, as on row 0) and its numpy features."""
    kwargs = gref.random_anet_sequence(14, seed=1, still={"rh": 5, "lh": 9})
    return kwargs, gref.anet_inputs(**kwargs)


def test_the_anet_reference_itself():
    """The numpy side, without hoikit: the 1162 layout, the window, the still-hand guard, and a
    few entries worked out by hand."""
    assert sum(w for _, w in gref.ANET_BLOCKS) == 1162 == gref.ANET_WIDTH
    assert list(gref.anet_window(0, 14)) == [0, 0, 1, 2, 3, 4, 5, 6]
    assert list(gref.anet_window(12, 14)) == [11, 12, 13, 13, 13, 13, 13, 13]
    assert list(gref.anet_window(0, 1)) == [0] * 8
    kwargs = gref.random_anet_sequence(14, seed=1, still={"rh": 5, "lh": 9})
    got = gref.anet_inputs(**kwargs)
    assert got.shape == (14, 1162) and np.all(np.isfinite(got))
    sl = gref.block_slices(gref.ANET_BLOCKS)
    # b = 0 (row 0 always, rh at 5, lh at 9): cosine 0, not NaN; elsewhere a true cosine
    assert np.all(got[[0, 5], sl["rh_cos"]] == 0) and np.all(got[[0, 9], sl["lh_cos"]] == 0)
    assert np.abs(got[1:5, sl["rh_cos"]]).min() > 0 and np.abs(got[:, sl["rh_cos"]]).max() <= 1
    t, cur, noisy = 12, kwargs["current_rotmats"], kwargs["noisy_rotmats"]
    # window 11, 12, 13, 13, …: frame 1 = 12, frames 2 … 6 = 13
    np.testing.assert_array_equal(got[t, :24], cur[12, 16:20, :2, :].ravel())
    residual = noisy[13, 18] @ cur[12, 18].T  # window frame 4 (= 13), joint 18
    np.testing.assert_allclose(got[t, 24 + (2 * 4 + 2) * 6:24 + (2 * 4 + 3) * 6], residual[:2].ravel(),
                               atol=1e-15)
    d_h = gref._nearest_distances_plain(kwargs["rh_h"][12], kwargs["obj_points"][12])
    d_h_prev = gref._nearest_distances_plain(kwargs["rh_h"][11], kwargs["obj_points"][11])
    d_p = gref._nearest_distances_plain(kwargs["rh_p"][13], kwargs["obj_points"][13])
    np.testing.assert_allclose(got[t, sl["rh2obj_h_exp"]], np.exp(-50 * d_h), rtol=1e-12)
    np.testing.assert_allclose(got[t, sl["rh2obj_p_exp"]], np.exp(-50 * d_p), rtol=1e-12)
    np.testing.assert_allclose(got[t, sl["rh2obj_h_vel"]], (d_h - d_h_prev) * 30, atol=1e-10)
    np.testing.assert_allclose(got[t, sl["rh_p_minus_h"]], (d_p - d_h) * 30, atol=1e-10)
    a = kwargs["rh_p"][13, 7] - kwargs["rh_h"][12, 7]
    b = kwargs["rh_h"][12, 7] - kwargs["rh_h"][11, 7]
    assert abs(got[t, sl["rh_cos"].start + 7] - a @ b / np.linalg.norm(a) / np.linalg.norm(b)) < 1e-12
    step = np.diff(kwargs["obj_transl"][[11, 12, 13, 13, 13, 13, 13]], axis=0) / 30
    np.testing.assert_allclose(got[t, sl["obj_vel"]], step.ravel(), atol=1e-15)
    assert np.all(got[t, sl["obj_vel"]][6:] == 0)
    # the object's step is divided by 30 whatever the fps; the distance terms scale with it
    at60 = gref.anet_inputs(**kwargs, fps=60)
    np.testing.assert_array_equal(at60[:, sl["obj_vel"]], got[:, sl["obj_vel"]])
    np.testing.assert_allclose(at60[:, sl["rh_p_minus_h"]], 2 * got[:, sl["rh_p_minus_h"]], atol=1e-12)
    # a single frame: no motion
    one = gref.anet_inputs(**gref.random_anet_sequence(1, seed=3, n_points=200))
    assert one.shape == (1, 1162)
    for name in ("rh2obj_h_vel", "lh2obj_h_vel", "rh_cos", "lh_cos", "obj_vel"):
        assert np.all(one[:, sl[name]] == 0), name
    # anet_apply: row 6t of each frame, ΔR @ R_current; identity residuals keep the arms
    pose = gref.random_anet_pose_rows(14, seed=2)
    arms = gref.anet_apply(kwargs["current_rotmats"], pose)
    assert arms.shape == (14, 4, 3, 3)
    # orthonormal up to the float32 rounding of the current rotations
    np.testing.assert_allclose(arms @ np.swapaxes(arms, -1, -2), np.broadcast_to(np.eye(3), arms.shape),
                               atol=1e-6)
    delta = gref.rot6d_row_to_matrix(pose[6 * 3, 12:18])
    np.testing.assert_allclose(arms[3, 2], delta @ cur[3, 18], atol=1e-15)
    identity = np.tile(np.array([1.0, 0, 0, 0, 1, 0]), (6 * 14, 4))
    np.testing.assert_allclose(gref.anet_apply(cur, identity), cur[:, 16:20], atol=1e-15)
    rot = gref.rodrigues(np.array([0.1, -0.2, 0.3]))
    np.testing.assert_allclose(gref.rot6d_row_to_matrix(rot[:2].ravel() * 3.0), rot, atol=1e-12)


def test_anet_inputs_match_the_reference(anet_case):
    kwargs, want = anet_case
    got = nets().grip_anet_inputs(**kwargs)
    assert_features(got, want, gref.ANET_BLOCKS, "grip_anet_inputs T=14")


@pytest.mark.parametrize("n_frames", [1, 2])
def test_anet_inputs_edge_padding_of_short_sequences(n_frames):
    """Windows clamp to the sequence: T=1 repeats the single frame (every velocity and cosine 0),
    T=2 uses frame 1 for every later window frame; P other than 2048."""
    kwargs = gref.random_anet_sequence(n_frames, seed=20 + n_frames, n_points=700)
    got = nets().grip_anet_inputs(**kwargs)
    assert_features(got, gref.anet_inputs(**kwargs), gref.ANET_BLOCKS, f"grip_anet_inputs T={n_frames}")


def test_anet_inputs_positional_order_and_fps():
    kwargs = gref.random_anet_sequence(9, seed=4, n_points=600, still={"lh": 3})
    mod = nets()
    positional = mod.grip_anet_inputs(*(kwargs[name] for name in ANET_ARGS))
    assert_features(positional, gref.anet_inputs(**kwargs), gref.ANET_BLOCKS, "positional")
    got = mod.grip_anet_inputs(**kwargs, fps=60)
    assert_features(got, gref.anet_inputs(**kwargs, fps=60), gref.ANET_BLOCKS, "fps=60")


def test_anet_inputs_take_float32_and_non_contiguous_arrays():
    kwargs = gref.random_anet_sequence(5, seed=5, n_points=800)
    args32 = {name: np.asarray(value, np.float32) for name, value in kwargs.items()}
    args32["obj_points"] = np.asfortranarray(args32["obj_points"])
    args32["rh_p"] = np.ascontiguousarray(args32["rh_p"][:, ::-1])[:, ::-1]  # negative stride
    args32["noisy_rotmats"] = np.swapaxes(np.swapaxes(args32["noisy_rotmats"], 0, 1).copy(), 0, 1)
    want = gref.anet_inputs(**{name: value.astype(np.float64) for name, value in args32.items()})
    got = nets().grip_anet_inputs(**args32)
    assert_features(got, want, gref.ANET_BLOCKS, "float32 / non-contiguous")


ANET_BAD = {
    "noisy_rotmats has T-1 frames": ("noisy_rotmats", lambda a: a[1:]),
    "obj_transl has T+1 frames": ("obj_transl", lambda a: np.concatenate([a, a[-1:]])),
    "obj_points has T-1 frames": ("obj_points", lambda a: a[:-1]),
    "lh_p has T-1 frames": ("lh_p", lambda a: a[:-1]),
    "rh_h has 98 vertices": ("rh_h", lambda a: a[:, :98]),
    "lh_h has 98 vertices": ("lh_h", lambda a: a[:, 1:]),
    "rh_p has 98 vertices": ("rh_p", lambda a: a[:, :98]),
    "lh_p has 98 vertices": ("lh_p", lambda a: a[:, 1:]),
    "NaN in rh_p": ("rh_p", lambda a: _nan_at(a, (2, 40, 1))),
    "NaN in obj_transl": ("obj_transl", lambda a: _nan_at(a, (1, 2))),
    "NaN in noisy_rotmats": ("noisy_rotmats", lambda a: _nan_at(a, (0, 17, 1, 2))),
    "inf in lh_h": ("lh_h", lambda a: _nan_at(a, (3, 0, 0), np.inf)),
    "betas has 11 values": ("betas", lambda a: np.concatenate([a, [0.0]])),
    "betas has 9 values": ("betas", lambda a: a[:9]),
    "current_rotmats has 54 joints": ("current_rotmats", lambda a: a[:, :54]),
    "obj_points has no points": ("obj_points", lambda a: a[:, :0]),
}


@pytest.mark.parametrize("case", list(ANET_BAD))
def test_anet_bad_input_is_a_value_error_naming_the_argument(case):
    name, spoil = ANET_BAD[case]
    kwargs = gref.random_anet_sequence(4, seed=6, n_points=300)
    kwargs[name] = spoil(kwargs[name])
    with pytest.raises(ValueError) as excinfo:
        nets().grip_anet_inputs(**kwargs)
    text = message_of(excinfo)
    assert re.search(rf"\b{name}\b", text), f"{case}: '{name}' not named in: {text}"


# ---------------------------------------------------------------------------- ANet output → arms


@pytest.mark.parametrize("n_frames", [1, 3, 14])
def test_anet_apply_matches_the_reference(n_frames):
    """Frame t's arms = row 6t (its window's first output frame), ΔR @ R_current."""
    current = gref.random_anet_sequence(n_frames, seed=30 + n_frames, n_points=50)["current_rotmats"]
    pose = gref.random_anet_pose_rows(n_frames, seed=n_frames)
    want = gref.anet_apply(current, pose)
    got = nets().grip_anet_apply(current, pose)
    assert isinstance(got, np.ndarray), type(got)
    assert got.shape == (n_frames, 4, 3, 3), got.shape
    assert np.all(np.isfinite(got))
    err = np.abs(np.asarray(got, np.float64) - want)
    assert err.max() <= 1e-5, f"max err {err.max():.3g} at {np.unravel_index(err.argmax(), err.shape)}"
    # keyword arguments, float32 in
    again = nets().grip_anet_apply(current_rotmats=current.astype(np.float32),
                                   pose_rows=pose.astype(np.float32))
    assert np.abs(np.asarray(again, np.float64) - want).max() <= 1e-5


ANET_APPLY_BAD = {
    "pose_rows has 6T+1 rows": ("pose_rows", lambda a: np.concatenate([a, a[-1:]])),
    "pose_rows has T rows": ("pose_rows", lambda a: a[:3]),
    "pose_rows has 23 columns": ("pose_rows", lambda a: a[:, :23]),
    "pose_rows is (T, 6, 24)": ("pose_rows", lambda a: a.reshape(3, 6, 24)),
    "current_rotmats has 54 joints": ("current_rotmats", lambda a: a[:, :54]),
    "NaN in pose_rows": ("pose_rows", lambda a: _nan_at(a, (7, 3))),
}


@pytest.mark.parametrize("case", list(ANET_APPLY_BAD))
def test_anet_apply_bad_input_is_a_value_error_naming_the_argument(case):
    name, spoil = ANET_APPLY_BAD[case]
    kwargs = dict(current_rotmats=gref.random_anet_sequence(3, seed=8, n_points=50)["current_rotmats"],
                  pose_rows=gref.random_anet_pose_rows(3, seed=8))
    kwargs[name] = spoil(kwargs[name])
    with pytest.raises(ValueError) as excinfo:
        nets().grip_anet_apply(**kwargs)
    text = message_of(excinfo)
    assert re.search(rf"\b{name}\b", text), f"{case}: '{name}' not named in: {text}"


def test_bps_encode_matches_a_brute_force():
    """BPS distances (GrabNet's and GOAL's object encoding) against all pairs."""
    from hoikit import nets

    rng = np.random.default_rng(3)
    basis = nets.bps_sphere(4096, 0.15)
    points = (rng.standard_normal((2, 3000, 3)) * 0.04).astype(np.float32)
    got = nets.bps_encode(basis, points)
    want = np.stack([np.sqrt(((basis[:, None, :].astype(np.float64) - p[None].astype(np.float64)) ** 2).sum(-1)).min(1)
                     for p in points])
    assert got.shape == (2, 4096) and np.abs(got - want).max() < 1e-6
    np.testing.assert_array_equal(nets.bps_encode(basis, points[0]), got[:1])
    with pytest.raises(ValueError, match="basis"):
        nets.bps_encode(basis[:, :2], points)
