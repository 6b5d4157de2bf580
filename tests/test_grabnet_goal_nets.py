"""hoikit.nets: GrabNet's CoarseNet and RefineNet and GOAL's GNet and MNet loaded from PyTorch
checkpoints and run on the native side, checked against the independent numpy reimplementation in
grabnet_goal_reference.py.

The inference calls (official-models.md §2.1, §2.2, §3.1, §3.2):

* ``load("grabnet_coarsenet", path).decode(z (B, 16), bps_object (B, 4096))`` →
  ``{"pose_6d": (B, 96), "trans": (B, 3)}``;
* ``load("grabnet_refinenet", path).refine_step(h2o_dist (B, 778), fpose_rhand_rotmat
  (B, 15, 3, 3), global_orient_rhand_rotmat (B, 3, 3), trans_rhand (B, 3))`` → one iteration,
  ``{"pose_6d": (B, 96), "trans": (B, 3)}``;
* ``load("goal_gnet", path).decode(dec_x (B, 1053))`` →
  ``{"pose": (B, 330), "trans": (B, 3), "dist": (B, 297), "gaze": (B, 3)}``;
* ``load("goal_mnet", path).forward(dec_x (B, 7543))`` →
  ``{"pose": (B, 3300), "trans": (B, 30), "xyz": (B, 12000), "rh2last": (B, 2970)}``.

Checkpoints are random but well-conditioned state dicts written by tests/torch_format.py (torch's
ZIP format, safetensors, and for GrabNet, whose 2020 files may predate it, the legacy stream). A
RefineNet checkpoint from the official trainer carries ``rhm_train.*`` MANO tensors, which must load
and be ignored. The MNet (71 M parameters, ~272 MB as float32) is made once per module and at most
one of its files exists at a time. No torch is needed. hoikit.nets is imported inside each test, so
while it is missing every test here fails (it is never skipped) and the rest of the suite still runs.
"""
import re
import shutil

import numpy as np
import pytest

import grabnet_goal_reference as ref
import reference_smplx
import torch_format as tf

KINDS = ref.KINDS
SMALL_KINDS = ("grabnet_coarsenet", "grabnet_refinenet", "goal_gnet")  # the error paths
BATCH = 2
SEEDS = {"grabnet_coarsenet": 21, "grabnet_refinenet": 22, "goal_gnet": 23, "goal_mnet": 24}
METHOD = {"grabnet_coarsenet": "decode", "grabnet_refinenet": "refine_step", "goal_gnet": "decode",
          "goal_mnet": "forward"}
SUFFIX = {"zip": ".pt", "legacy": ".pt", "safetensors": ".safetensors"}
PARITY = [(kind, container) for kind in KINDS for container in ("zip", "safetensors")]
PARITY += [(kind, "legacy") for kind in ("grabnet_coarsenet", "grabnet_refinenet")]


def nets():
    import hoikit.nets

    return hoikit.nets


def write(container, path_stem, state, **options):
    path = path_stem.with_suffix(SUFFIX[container])
    if container == "zip":
        return tf.write_pt_zip(path, state, **options)
    if container == "legacy":
        return tf.write_pt_legacy(path, state, **options)
    if container == "safetensors":
        return tf.write_safetensors(path, state, **options)
    raise ValueError(container)


class Cases:
    """Random states, inputs, numpy reference outputs and checkpoint files, made once per module and
    per kind. At most one checkpoint file per kind is kept (the MNet's are ~272 MB each)."""

    def __init__(self, folder):
        self.folder = folder
        self._states, self._inputs, self._expected, self._files = {}, {}, {}, {}

    def state(self, kind):
        if kind not in self._states:
            self._states[kind] = ref.random_state(kind, seed=SEEDS[kind])
        return self._states[kind]

    def inputs(self, kind):
        if kind not in self._inputs:
            self._inputs[kind] = ref.random_inputs(kind, BATCH, seed=SEEDS[kind] + 100)
        return self._inputs[kind]

    def expected(self, kind):
        if kind not in self._expected:
            self._expected[kind] = ref.run(kind, self.state(kind), self.inputs(kind))
        return self._expected[kind]

    def file(self, kind, container=None):
        """The checkpoint of ``kind`` in ``container`` (None: whichever is on disk, else ZIP)."""
        held = self._files.get(kind)
        if held is not None and container in (None, held[0]):
            return held[1]
        if held is not None:
            held[1].unlink()
        container = container or "zip"
        path = write(container, self.folder / kind, self.state(kind))
        self._files[kind] = (container, path)
        return path

    def close(self):
        shutil.rmtree(self.folder, ignore_errors=True)
        self._states.clear()


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    made = Cases(tmp_path_factory.mktemp("grabnet_goal_nets"))
    yield made
    made.close()


@pytest.fixture
def scratch(tmp_path):
    """tmp_path, emptied after the test (the CoarseNet files are ~54 MB each)."""
    yield tmp_path
    for path in tmp_path.iterdir():
        if path.is_file():
            path.unlink()


def call(net, kind, inputs, **options):
    """The net's inference call on ``inputs`` ({argument name: array}), arguments in order."""
    return getattr(net, METHOD[kind])(*(inputs[name] for name, _ in ref.INPUTS[kind]), **options)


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


def message_of(excinfo):
    text = str(excinfo.value)
    assert text and "\n" not in text.strip(), f"not a one-line message: {text!r}"
    return text


# ------------------------------------------------------------------------------- the reference


def test_the_reference_matches_the_documented_sizes():
    """The numpy side itself: tensor and parameter counts of the official state dicts (appendix A)."""
    for kind in KINDS:
        keys = [key for key, _ in ref.spec(kind)]
        assert len(keys) == len(set(keys)) == ref.EXPECTED_TENSORS[kind], kind
        assert ref.param_count(kind) == ref.EXPECTED_PARAMS[kind], kind
    coarse = dict(ref.spec("grabnet_coarsenet"))
    assert coarse["enc_bn0.running_var"] == (4096,) and coarse["dec_rb1.fc1.weight"] == (256, 4112)
    assert dict(ref.spec("goal_gnet"))["enc_rb2.fc3.weight"] == (256, 4026)
    assert dict(ref.spec("goal_mnet"))["dec_rb2.fc1.weight"] == (256, 9591)
    assert ref.output_shapes("grabnet_refinenet", BATCH) == {"pose_6d": (2, 96), "trans": (2, 3)}


def test_the_reference_refinenet_pose_is_column_6d():
    """RefineNet's pose input: per joint the first two columns, row-major — GrabNet's 6D."""
    fingers = ref.random_rotmats((3, 15), seed=1)
    glob = ref.random_rotmats((3,), seed=2)
    pose = ref.refinenet_pose_6d(fingers, glob)
    assert pose.shape == (3, 96)
    np.testing.assert_array_equal(pose[:, :6], glob[:, :, :2].reshape(3, 6))
    np.testing.assert_array_equal(pose[0, 6:12], [fingers[0, 0, i, j] for i in range(3) for j in range(2)])
    both = np.concatenate([glob[:, None], fingers], axis=1)
    np.testing.assert_allclose(reference_smplx.rot6d_col_to_matrix(pose.reshape(3, 16, 6)), both,
                               atol=1e-7)


def test_the_reference_random_states_are_finite():
    for kind in SMALL_KINDS:
        state = ref.random_state(kind, seed=SEEDS[kind])
        assert [(k, v.shape) for k, v in state.items()] == ref.spec(kind)
        assert all(np.all(np.isfinite(v)) for v in state.values())
        out = ref.run(kind, state, ref.random_inputs(kind, BATCH, seed=1))
        assert {k: v.shape for k, v in out.items()} == ref.output_shapes(kind, BATCH)
        assert all(np.all(np.isfinite(v)) and np.abs(v).max() < 100 for v in out.values())


# ---------------------------------------------------------------------------------------- parity


@pytest.mark.parametrize("kind, container", PARITY)
def test_inference_matches_the_reference(kind, container, cases):
    net = nets().load(kind, cases.file(kind, container))
    assert net.kind == kind
    assert_matches(kind, call(net, kind, cases.inputs(kind)), cases.expected(kind))


@pytest.mark.parametrize("kind", KINDS)
def test_inference_takes_float32_input(kind, cases):
    net = nets().load(kind, cases.file(kind))
    x32 = {name: x.astype(np.float32) for name, x in cases.inputs(kind).items()}
    assert_matches(kind, call(net, kind, x32), ref.run(kind, cases.state(kind), x32))


@pytest.mark.parametrize("container", ["zip", "legacy"])
def test_refinenet_checkpoint_with_its_mano_layer_loads(container, cases, scratch):
    """The official trainer attaches MANO as ``rhm_train``, so its refinenet.pt carries
    ``rhm_train.*`` tensors (floats and int64 faces/parents) after the network's: loaded, ignored."""
    kind = "grabnet_refinenet"
    state = dict(cases.state(kind))
    state.update(ref.rhm_train_state(seed=5))
    assert state["rhm_train.faces_tensor"].dtype == np.int64
    assert state["rhm_train.v_template"].shape == (778, 3) and state["rhm_train.betas"].shape == (256, 10)
    net = nets().load(kind, write(container, scratch / "refinenet", state))
    assert net.kind == kind
    assert_matches(kind, call(net, kind, cases.inputs(kind)), cases.expected(kind))


def test_refine_step_takes_keyword_arguments(cases):
    kind = "grabnet_refinenet"
    net = nets().load(kind, cases.file(kind))
    x = cases.inputs(kind)
    got = net.refine_step(trans_rhand=x["trans_rhand"], h2o_dist=x["h2o_dist"],
                          global_orient_rhand_rotmat=x["global_orient_rhand_rotmat"],
                          fpose_rhand_rotmat=x["fpose_rhand_rotmat"])
    assert_matches(kind, got, cases.expected(kind))


# ---------------------------------------------------------------------------------- bad checkpoints

MISSING = {"grabnet_coarsenet": "dec_rb2.bn1.running_var", "grabnet_refinenet": "rb3.fc3.weight",
           "goal_gnet": "dec_gaze.bias"}


@pytest.mark.parametrize("container", ["zip", "safetensors"])
@pytest.mark.parametrize("kind", SMALL_KINDS)
def test_missing_key_is_named(kind, container, cases, scratch):
    key = MISSING[kind]
    state = {k: v for k, v in cases.state(kind).items() if k != key}
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(kind, write(container, scratch / "missing", state))
    assert key in message_of(excinfo)


@pytest.mark.parametrize("container", ["zip", "safetensors"])
@pytest.mark.parametrize("kind", SMALL_KINDS)
def test_unexpected_key_is_named(kind, container, cases, scratch):
    key = "extra.weight"
    state = dict(cases.state(kind))
    state[key] = np.zeros((4, 4), np.float32)
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load(kind, write(container, scratch / "extra", state))
    assert key in message_of(excinfo)


def test_gnet_checkpoint_loaded_as_mnet_is_refused(cases):
    with pytest.raises(nets().CheckpointError) as excinfo:
        nets().load("goal_mnet", cases.file("goal_gnet"))
    assert "goal_gnet" in message_of(excinfo)  # names the kind the file holds, as GRIP's do


# ------------------------------------------------------------------------------------ bad inputs

# kind, argument, the shape given (per row), the width expected, the width given
WRONG_WIDTHS = [
    ("grabnet_coarsenet", "z", (15,), 16, 15),
    ("grabnet_coarsenet", "bps_object", (4095,), 4096, 4095),
    ("grabnet_refinenet", "h2o_dist", (777,), 778, 777),
    ("grabnet_refinenet", "fpose_rhand_rotmat", (16, 3, 3), 15, 16),
    ("grabnet_refinenet", "trans_rhand", (4,), 3, 4),
    ("goal_gnet", "dec_x", (1052,), 1053, 1052),
    ("goal_mnet", "dec_x", (7542,), 7543, 7542),
]


@pytest.mark.parametrize("kind, argument, shape, want, given", WRONG_WIDTHS)
def test_wrong_input_width_names_both_widths(kind, argument, shape, want, given, cases):
    net = nets().load(kind, cases.file(kind))
    inputs = dict(cases.inputs(kind))
    inputs[argument] = np.zeros((BATCH,) + shape, np.float32)
    with pytest.raises(ValueError) as excinfo:
        call(net, kind, inputs)
    text = str(excinfo.value)
    assert re.search(rf"\b{want}\b", text) and re.search(rf"\b{given}\b", text), text


@pytest.mark.parametrize("kind, argument", [("grabnet_coarsenet", "bps_object"),
                                            ("grabnet_refinenet", "global_orient_rhand_rotmat")])
def test_inputs_of_different_batch_sizes_are_refused(kind, argument, cases):
    net = nets().load(kind, cases.file(kind))
    inputs = dict(cases.inputs(kind))
    inputs[argument] = np.concatenate([inputs[argument], inputs[argument][:1]])
    with pytest.raises(ValueError):
        call(net, kind, inputs)
