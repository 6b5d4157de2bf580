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
