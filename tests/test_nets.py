"""hoikit.nets: GRIP's CNet, RNet and ANet loaded from PyTorch checkpoints and run on the native
side (issue 12), checked against the independent numpy reimplementation in grip_reference.py.

Checkpoints are random but well-conditioned state dicts written by tests/torch_format.py in the
three containers a user can have: torch's ZIP format (torch >= 1.6), the legacy pickle stream
(torch <= 1.5) and safetensors. No torch is needed. hoikit.nets is imported inside each test, so
while it is missing every test here fails (it is never skipped) and the rest of the suite still runs.
"""
import re

import numpy as np
import pytest

import grip_reference as ref
import torch_format as tf

KINDS = ref.KINDS
CONTAINERS = ("zip", "legacy", "safetensors")
BATCH = 3
SMALL = "grip_rnet"  # the smallest net (6.6 M params), for the loader's error paths
SEEDS = {"grip_cnet": 11, "grip_rnet": 12, "grip_anet": 13}


def nets():
    import hoikit.nets

    return hoikit.nets


class Cases:
    """Random states, inputs and numpy reference outputs, made once per module and per kind."""

    def __init__(self):
        self._states, self._x, self._expected = {}, {}, {}

    def state(self, kind):
        if kind not in self._states:
            self._states[kind] = ref.random_state(kind, seed=SEEDS[kind])
        return self._states[kind]

    def x(self, kind):
        if kind not in self._x:
            self._x[kind] = ref.random_input(kind, BATCH, seed=SEEDS[kind] + 100)
        return self._x[kind]

    def expected(self, kind):
        if kind not in self._expected:
            self._expected[kind] = ref.forward(kind, self.state(kind), self.x(kind))
        return self._expected[kind]


@pytest.fixture(scope="module")
def cases():
    return Cases()


@pytest.fixture
def scratch(tmp_path):
    """tmp_path, emptied after the test: the CNet files are ~100 MB each."""
    yield tmp_path
    for path in tmp_path.iterdir():
        if path.is_file():
            path.unlink()


def write(container, path_stem, state, **options):
    if container == "zip":
        return tf.write_pt_zip(path_stem.with_suffix(".pt"), state, **options)
    if container == "legacy":
        return tf.write_pt_legacy(path_stem.with_suffix(".pt"), state, **options)
    if container == "safetensors":
        return tf.write_safetensors(path_stem.with_suffix(".safetensors"), state, **options)
    raise ValueError(container)


def assert_matches(kind, got, expected):
    assert isinstance(got, dict), type(got)
    assert set(got) == set(expected), f"{kind}: outputs {sorted(got)}, expected {sorted(expected)}"
    for name, want in expected.items():
        have = got[name]
        assert isinstance(have, np.ndarray), (name, type(have))
        assert have.dtype == np.float32, (name, have.dtype)
        assert have.shape == want.shape, (name, have.shape, want.shape)
        assert np.all(np.isfinite(have)), name
        err = float(np.abs(have.astype(np.float64) - want).max())
        tol = 1e-4 * max(1.0, float(np.abs(want).max()))
        assert err <= tol, f"{kind} {name}: max |native - numpy| = {err:.3g} > {tol:.3g}"
    field = got["int_field"]
    assert field.min() > 0.0 and field.max() < 1.0, (float(field.min()), float(field.max()))


def message_of(excinfo):
    text = str(excinfo.value)
    assert text and "\n" not in text.strip(), f"not a one-line message: {text!r}"
    return text


def test_the_reference_matches_the_documented_sizes():
    """The numpy side itself: tensor and parameter counts of the official state dicts."""
    for kind in KINDS:
        assert len(ref.spec(kind)) == ref.EXPECTED_TENSORS[kind]
        assert ref.param_count(kind) == ref.EXPECTED_PARAMS[kind]
    assert ref.output_shapes("grip_cnet", BATCH) == {"pose": (6, 180), "int_field": (6, 198)}
    assert ref.output_shapes("grip_rnet", BATCH) == {"pose": (3, 180), "int_field": (3, 198)}
    assert ref.output_shapes("grip_anet", BATCH) == {"pose": (18, 24), "int_field": (18, 198),
                                                      "xyz": (18, 594)}


def test_checkpoint_error_is_a_value_error():
    assert issubclass(nets().CheckpointError, ValueError)


# ---------------------------------------------------------------------------------------- parity


@pytest.mark.parametrize("container", CONTAINERS)
@pytest.mark.parametrize("kind", KINDS)
def test_forward_matches_the_reference(kind, container, cases, scratch):
    path = write(container, scratch / kind, cases.state(kind))
    net = nets().load(kind, path)
    assert net.kind == kind
    assert net.input_size == ref.input_size(kind)
    assert isinstance(net.input_size, int)
    assert_matches(kind, net.forward(cases.x(kind)), cases.expected(kind))


@pytest.mark.parametrize("kind", KINDS)
def test_forward_takes_float32_input(kind, cases, scratch):
    net = nets().load(kind, write("zip", scratch / kind, cases.state(kind)))
    x32 = cases.x(kind).astype(np.float32)
    assert_matches(kind, net.forward(x32), ref.forward(kind, cases.state(kind), x32))


def test_batch_rows_are_independent(cases, scratch):
    """Row b of the input gives output rows b·6 … b·6+5 of the ANet, whatever the batch."""
    kind = "grip_anet"
    net = nets().load(kind, write("zip", scratch / kind, cases.state(kind)))
    full = net.forward(cases.x(kind))
    single = net.forward(cases.x(kind)[1:2])
    for name in full:
        np.testing.assert_allclose(single[name], full[name][6:12], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("container", CONTAINERS)
def test_module_prefix_is_accepted(container, cases, scratch):
    """Checkpoints saved from an nn.DataParallel wrapper have 'module.' on every key."""
    prefixed = {f"module.{key}": value for key, value in cases.state(SMALL).items()}
    net = nets().load(SMALL, write(container, scratch / "prefixed", prefixed))
    assert_matches(SMALL, net.forward(cases.x(SMALL)), cases.expected(SMALL))


@pytest.mark.parametrize("container", ["zip", "legacy"])
def test_non_contiguous_tensor_loads(container, cases, scratch):
    """A tensor stored as a transposed view (stride (1, rows)) of its storage."""
    key = "dec_rb1.fc3.weight"  # [1024, 1890]
    path = write(container, scratch / "strided", cases.state(SMALL), non_contiguous_key=key)
    net = nets().load(SMALL, path)
    assert_matches(SMALL, net.forward(cases.x(SMALL)), cases.expected(SMALL))


def test_zip_prefix_other_than_archive(cases, scratch):
    """torch names the ZIP's top folder after the file (e.g. 'rnet/data.pkl')."""
    path = tf.write_pt_zip(scratch / "rnet.pt", cases.state(SMALL), prefix="rnet")
    net = nets().load(SMALL, path)
    assert_matches(SMALL, net.forward(cases.x(SMALL)), cases.expected(SMALL))


# ---------------------------------------------------------------------------------- bad checkpoints


@pytest.mark.parametrize("container", CONTAINERS)
def test_missing_key_is_named(container, cases, scratch):
    key = "dec_rb2.bn1.running_var"
    state = {k: v for k, v in cases.state(SMALL).items() if k != key}
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(SMALL, write(container, scratch / "missing", state))
    assert key in message_of(excinfo)


@pytest.mark.parametrize("container", CONTAINERS)
def test_unexpected_key_is_named(container, cases, scratch):
    key = "dec_rb9.fc1.weight"
    state = dict(cases.state(SMALL))
    state[key] = np.zeros((4, 4), np.float32)
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(SMALL, write(container, scratch / "extra", state))
    assert key in message_of(excinfo)


@pytest.mark.parametrize("container", CONTAINERS)
def test_wrong_shape_names_the_key_and_both_shapes(container, cases, scratch):
    key = "dec_rb3.fc1.weight"  # [256, 512]
    state = dict(cases.state(SMALL))
    state[key] = np.zeros((256, 500), np.float32)
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(SMALL, write(container, scratch / "shape", state))
    text = message_of(excinfo)
    assert key in text
    assert re.search(r"256\D{1,4}512\b", text), f"expected shape [256, 512] not in: {text}"
    assert re.search(r"256\D{1,4}500\b", text), f"found shape [256, 500] not in: {text}"


def test_checkpoint_of_another_net_is_refused(cases, scratch):
    path = write("zip", scratch / "anet", cases.state("grip_anet"))
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(SMALL, path)
    assert "it holds a GRIP ANet (load it as grip_anet)" in message_of(excinfo)


@pytest.mark.parametrize("container", CONTAINERS)
def test_truncated_file_is_named(container, cases, scratch):
    path = write(container, scratch / "cut", cases.state(SMALL))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(SMALL, path)
    assert path.name in message_of(excinfo)


@pytest.mark.parametrize("module, name", [("os", "system"), ("builtins", "exec")])
def test_pickled_global_is_refused_and_never_run(module, name, scratch):
    sentinel = scratch / "pwned"
    if module == "os":
        args = (f"touch '{sentinel}'",)
    else:
        args = (f"open({str(sentinel)!r}, 'w').close()",)
    path = tf.write_pt_with_global(scratch / "evil.pt", module, name, args)
    assert not sentinel.exists()  # writing it ran nothing
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(SMALL, path)
    text = message_of(excinfo)
    assert re.search(rf"{module}\W{{0,4}}{name}", text), f"the global {module}.{name} not in: {text}"
    assert not sentinel.exists(), "loading the checkpoint executed the pickled call"


def test_missing_file_is_an_error(scratch):
    path = scratch / "nothing.pt"
    with pytest.raises((nets().CheckpointError, FileNotFoundError, OSError)) as excinfo:
        nets().load(SMALL, path)
    assert path.name in str(excinfo.value)


def test_unknown_kind_is_a_value_error(cases, scratch):
    path = write("zip", scratch / "rnet", cases.state(SMALL))
    with pytest.raises(ValueError, match="grip_xnet"):
        nets().load("grip_xnet", path)


def test_wrong_input_width_names_both_widths(cases, scratch):
    net = nets().load(SMALL, write("zip", scratch / "rnet", cases.state(SMALL)))
    with pytest.raises(ValueError) as excinfo:
        net.forward(np.zeros((BATCH, 1889), np.float32))
    text = str(excinfo.value)
    assert re.search(r"\b1889\b", text) and re.search(r"\b1890\b", text), text


# ------------------------------------------------------------------------------------- rotations


@pytest.mark.parametrize("convention, reference", [("row", ref.rot6d_row_to_matrix),
                                                    ("column", ref.rot6d_column_to_matrix)])
def test_rot6d_to_matrix(convention, reference):
    d6 = np.random.default_rng(5).standard_normal((200, 6))
    got = np.asarray(nets().rot6d_to_matrix(d6, convention))
    assert got.shape == (200, 3, 3)
    np.testing.assert_allclose(got, reference(d6), atol=1e-6, rtol=0)
    eye = np.broadcast_to(np.eye(3), got.shape)
    np.testing.assert_allclose(got @ np.swapaxes(got, -1, -2), eye, atol=1e-6)
    np.testing.assert_allclose(np.linalg.det(got.astype(np.float64)), 1.0, atol=1e-6)


def test_rot6d_conventions_differ():
    """Row 6D (GOAL/GRIP) and column 6D (GrabNet) read the same six numbers differently."""
    d6 = np.random.default_rng(6).standard_normal((50, 6))
    row = np.asarray(nets().rot6d_to_matrix(d6, "row"))
    column = np.asarray(nets().rot6d_to_matrix(d6, "column"))
    assert np.abs(row - column).max() > 0.1
    # the first two rows of R are the row-6D vector; the first two columns, interleaved, the column one
    np.testing.assert_allclose(ref.rot6d_row_to_matrix(row[:, :2, :].reshape(-1, 6)), row, atol=1e-6)
    np.testing.assert_allclose(ref.rot6d_column_to_matrix(column[:, :, :2].reshape(-1, 6)), column,
                               atol=1e-6)


def test_forward_of_some_outputs_only(cases, scratch):
    net = nets().load("grip_anet", write("safetensors", scratch / "anet", cases.state("grip_anet")))
    x, full = cases.x("grip_anet"), None
    full = net.forward(x)
    pose = net.forward(x, outputs=("pose",))
    assert set(pose) == {"pose"} and np.array_equal(pose["pose"], full["pose"])
    with pytest.raises(ValueError, match="no output 'color'"):
        net.forward(x, outputs=("color",))
