"""Independent float64 numpy reimplementation of GrabNet's and GOAL's networks in eval mode.

Written from the documented architecture (official-models.md §1.2–1.4, §2.1, §2.2, §3.1, §3.2 and
the state_dict tables of its appendix A), not from the official code, and never uses hoikit, so the
tests compare two independent implementations:

* GrabNet CoarseNet ``CoarseNet()`` (n_neurons 512, latentD 16, in_bps 4096, in_pose 12): the
  decoder. ``X0 = cat[z, dec_bn1(bps_object)]`` (z first), ``h = dec_rb1(X0)``,
  ``h = dec_rb2(cat[X0, h])``, ``pose_6d = dec_pose(h)`` (16 joints × column 6D), ``trans =
  dec_trans(h)``. The state dict also holds the encoder and the never-used ``enc_bn0``.
* GrabNet RefineNet (in 877, h 512): ONE refinement iteration (the first, whose ``h2o`` distances
  the caller supplies; the later iterations need MANO and the object, outside the network).
  ``pose = cat[R_glob[..., :2], R_fingers[..., :2]]`` (column 6D: the first two columns, flattened
  row-major per joint, ``r00 r01 r10 r11 r20 r21``), ``X0 = cat[bn1(h2o), pose, t]``,
  ``h = rb1(X0)``, ``h = rb2(cat[h, X0])``, ``h = rb3(cat[h, X0])`` (hidden first, input second),
  then ``pose + out_p(h)``, ``t + out_t(h)``. A checkpoint written by the official trainer may also
  carry ``rhm_train.*`` MANO tensors (``rhm_train_state``), to be ignored.
* GOAL GNet ``gnet_model`` (n_neurons 256, enc_in 3770, dec_in 1053 incl. z): the decoder.
  ``X0 = dec_bn1(x)``, ``h = dec_rb1(X0)``, ``h = dec_rb2(cat[X0, h])``, ``h = dec_rb3(h)``, heads
  ``dec_pose`` 330, ``dec_trans`` 3, ``dec_dist`` 297, ``dec_gaze`` 3 (no activation). The state dict
  also holds the encoder.
* GOAL MNet ``mnet_model`` (n_neurons 2048, dec_in 7543, 10 output frames): ``X0 = dec_bn1(x)``,
  ``h = dec_rb1(X0)``, ``h = dec_rb2(cat[X0, h])``, ``h = dec_rb3(h)``, ``h = dec_rb4(h)``, heads
  ``dec_pose`` 3300, ``dec_trans`` 30, ``dec_xyz`` 12000, ``dec_dist`` 2970 (returned as
  ``rh2last``), no activation (the sigmoid is declared but not applied).

Building blocks (shared with grip_reference.py): ``ResBlock(Fin, Fout)`` with hidden width always
256 (fc1, bn1, fc2, bn2, and fc3 only when Fin ≠ Fout); LeakyReLU 0.2, including on the fc3
projection of the skip and after the sum; BatchNorm1d in eval mode with eps 1e-5; dropout is the
identity.
"""
from __future__ import annotations

import collections

import numpy as np

import grip_reference as _grip
import reference_smplx

KINDS = ("grabnet_coarsenet", "grabnet_refinenet", "goal_gnet", "goal_mnet")
RESBLOCK_HIDDEN = _grip.RESBLOCK_HIDDEN  # 256
BN_EPS = _grip.BN_EPS

# The appendix's totals: tensors in the state_dict (the rhm_train.* extras not counted), trainable
# parameters (BN running stats and num_batches_tracked excluded).
EXPECTED_TENSORS = {"grabnet_coarsenet": 87, "grabnet_refinenet": 57, "goal_gnet": 114,
                    "goal_mnet": 75}
EXPECTED_PARAMS = {"grabnet_coarsenet": 14_039_707, "grabnet_refinenet": 3_261_047,
                   "goal_gnet": 5_915_975, "goal_mnet": 71_388_266}

# widths of the inputs of each net's inference call, in argument order (per row; RefineNet's
# rotations are (15, 3, 3) and (3, 3))
INPUTS = {
    "grabnet_coarsenet": (("z", (16,)), ("bps_object", (4096,))),
    "grabnet_refinenet": (("h2o_dist", (778,)), ("fpose_rhand_rotmat", (15, 3, 3)),
                          ("global_orient_rhand_rotmat", (3, 3)), ("trans_rhand", (3,))),
    "goal_gnet": (("dec_x", (1053,)),),
    "goal_mnet": (("dec_x", (7543,)),),
}
# output name → width of each net's inference call
OUTPUTS = {
    "grabnet_coarsenet": {"pose_6d": 96, "trans": 3},
    "grabnet_refinenet": {"pose_6d": 96, "trans": 3},
    "goal_gnet": {"pose": 330, "trans": 3, "dist": 297, "gaze": 3},
    "goal_mnet": {"pose": 3300, "trans": 30, "xyz": 12000, "rh2last": 2970},
}


def _check(kind):
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; expected one of {KINDS}")
    return kind


def output_shapes(kind, batch) -> dict:
    """{output name: shape} of the inference call for a batch of ``batch`` rows."""
    return {name: (batch, n) for name, n in OUTPUTS[_check(kind)].items()}


# ----------------------------------------------------------------------------------- state_dict

_linear = _grip._linear_spec
_bn = _grip._bn_spec
_rb = _grip._resblock_spec


def spec(kind) -> list:
    """[(key, shape)] in state_dict (registration) order, as in official-models.md appendix A."""
    _check(kind)
    if kind == "grabnet_coarsenet":
        return (_bn("enc_bn0", 4096) + _bn("enc_bn1", 4108)
                + _rb("enc_rb1", 4108, 512) + _rb("enc_rb2", 4108 + 512, 512)
                + _linear("enc_mu", 512, 16) + _linear("enc_var", 512, 16)
                + _bn("dec_bn1", 4096)
                + _rb("dec_rb1", 16 + 4096, 512) + _rb("dec_rb2", 4112 + 512, 512)
                + _linear("dec_pose", 512, 96) + _linear("dec_trans", 512, 3))
    if kind == "grabnet_refinenet":
        return (_bn("bn1", 778)
                + _rb("rb1", 877, 512) + _rb("rb2", 512 + 877, 512) + _rb("rb3", 512 + 877, 512)
                + _linear("out_p", 512, 96) + _linear("out_t", 512, 3))
    if kind == "goal_gnet":
        return (_bn("enc_bn1", 3770)
                + _rb("enc_rb1", 3770, 256) + _rb("enc_rb2", 3770 + 256, 256) + _rb("enc_rb3", 256, 256)
                + _linear("enc_mu", 256, 16) + _linear("enc_var", 256, 16)
                + _bn("dec_bn1", 1053)
                + _rb("dec_rb1", 1053, 256) + _rb("dec_rb2", 1053 + 256, 256) + _rb("dec_rb3", 256, 256)
                + _linear("dec_pose", 256, 330) + _linear("dec_trans", 256, 3)
                + _linear("dec_dist", 256, 297) + _linear("dec_gaze", 256, 3))
    # goal_mnet
    return (_bn("dec_bn1", 7543)
            + _rb("dec_rb1", 7543, 2048) + _rb("dec_rb2", 7543 + 2048, 1024)
            + _rb("dec_rb3", 1024, 1024) + _rb("dec_rb4", 1024, 2048)
            + _linear("dec_pose", 2048, 3300) + _linear("dec_trans", 2048, 30)
            + _linear("dec_xyz", 2048, 12000) + _linear("dec_dist", 2048, 2970))


is_buffer = _grip.is_buffer


def param_count(kind) -> int:
    """Trainable parameters (BN running stats and counters excluded)."""
    return sum(int(np.prod(shape)) for key, shape in spec(kind) if not is_buffer(key))


def random_state(kind, seed=0) -> "collections.OrderedDict[str, np.ndarray]":
    """A random but well-conditioned state_dict (``grip_reference.random_state_of``)."""
    return _grip.random_state_of(spec(kind), seed)


# the rhm_train.* entries an official RefineNet checkpoint may carry (appendix A), bs = batch
def rhm_train_spec(batch=256) -> list:
    """[(key, shape, dtype)] of the MANO layer the official trainer attaches as ``rhm_train``."""
    f32, i64 = np.float32, np.int64
    return [("rhm_train.betas", (batch, 10), f32), ("rhm_train.global_orient", (batch, 3), f32),
            ("rhm_train.transl", (batch, 3), f32), ("rhm_train.hand_pose", (batch, 45), f32),
            ("rhm_train.faces_tensor", (1538, 3), i64), ("rhm_train.v_template", (778, 3), f32),
            ("rhm_train.shapedirs", (778, 3, 10), f32), ("rhm_train.J_regressor", (16, 778), f32),
            ("rhm_train.posedirs", (135, 2334), f32), ("rhm_train.parents", (16,), i64),
            ("rhm_train.lbs_weights", (778, 16), f32), ("rhm_train.hand_mean", (45,), f32),
            ("rhm_train.pose_mean", (48,), f32)]


def rhm_train_state(seed=0, batch=256) -> "collections.OrderedDict[str, np.ndarray]":
    """Random stand-ins for the ``rhm_train.*`` tensors (shapes and dtypes as the official ones;
    int64 faces in [0, 778), parents a valid tree with parents[0] = -1)."""
    rng = np.random.default_rng(seed)
    out = collections.OrderedDict()
    for key, shape, dtype in rhm_train_spec(batch):
        if key == "rhm_train.faces_tensor":
            out[key] = rng.integers(0, 778, shape).astype(np.int64)
        elif key == "rhm_train.parents":
            out[key] = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], np.int64)
        else:
            out[key] = rng.standard_normal(shape).astype(dtype)
    return out


# ---------------------------------------------------------------------------------------- inputs


def random_rotmats(shape, seed=0, scale=0.6) -> np.ndarray:
    """Proper rotation matrices ``shape + (3, 3)`` (float64) from random axis-angles N(0, scale²)."""
    aa = scale * np.random.default_rng(seed).standard_normal(tuple(shape) + (3,))
    return reference_smplx.batch_rodrigues(aa)


def random_inputs(kind, batch, seed=0) -> dict:
    """{argument name: float64 array} for the inference call of ``kind`` (argument order kept):
    N(0, 1) vectors; for RefineNet, distances |N(0, 0.02²)|, real rotations and N(0, 0.1²)
    translations."""
    rng = np.random.default_rng(seed)
    if kind == "grabnet_refinenet":
        return {"h2o_dist": np.abs(0.02 * rng.standard_normal((batch, 778))),
                "fpose_rhand_rotmat": random_rotmats((batch, 15), seed=seed + 1),
                "global_orient_rhand_rotmat": random_rotmats((batch,), seed=seed + 2, scale=1.5),
                "trans_rhand": 0.1 * rng.standard_normal((batch, 3))}
    return {name: rng.standard_normal((batch,) + shape) for name, shape in INPUTS[_check(kind)]}


def _as_input(kind, name, x, shape):
    x = np.asarray(x, np.float64)
    if x.ndim != 1 + len(shape) or x.shape[1:] != shape:
        raise ValueError(f"{kind}: {name} must be (B, {', '.join(map(str, shape))}), got {x.shape}")
    return x


def _inputs(kind, *args):
    arrays = [_as_input(kind, name, x, shape) for (name, shape), x in zip(INPUTS[kind], args)]
    if len({a.shape[0] for a in arrays}) != 1:
        raise ValueError(f"{kind}: the inputs' batch sizes differ: {[a.shape[0] for a in arrays]}")
    return arrays


# ------------------------------------------------------------------------------------- forward

_Net = _grip._Net  # p(key) as float64, linear(name, x), bn(name, x), resblock(name, fin, fout, x)


def _cat(*xs):
    return np.concatenate(xs, axis=1)


def coarsenet_decode(state, z, bps_object) -> dict:
    """GrabNet CoarseNet's decoder: z (B, 16), bps_object (B, 4096) →
    {"pose_6d": (B, 96) column 6D of 16 joints (0 = global orientation), "trans": (B, 3)}."""
    z, bps = _inputs("grabnet_coarsenet", z, bps_object)
    net = _Net(state)
    x0 = _cat(z, net.bn("dec_bn1", bps))  # z first
    h = net.resblock("dec_rb1", 4112, 512, x0)
    h = net.resblock("dec_rb2", 4624, 512, _cat(x0, h))  # input first, hidden second
    return {"pose_6d": net.linear("dec_pose", h), "trans": net.linear("dec_trans", h)}


def refinenet_pose_6d(fpose_rhand_rotmat, global_orient_rhand_rotmat) -> np.ndarray:
    """(B, 96): cat[R_glob[..., :2] (6), R_fingers[..., :, :2] (15·6)], each joint's first two
    COLUMNS flattened row-major (r00 r01 r10 r11 r20 r21)."""
    fingers = np.asarray(fpose_rhand_rotmat, np.float64)
    glob = np.asarray(global_orient_rhand_rotmat, np.float64)
    batch = fingers.shape[0]
    return _cat(glob[..., :2].reshape(batch, 6), fingers[..., :2].reshape(batch, 90))


def refinenet_step(state, h2o_dist, fpose_rhand_rotmat, global_orient_rhand_rotmat,
                   trans_rhand) -> dict:
    """ONE GrabNet RefineNet iteration: h2o_dist (B, 778), fpose_rhand_rotmat (B, 15, 3, 3),
    global_orient_rhand_rotmat (B, 3, 3), trans_rhand (B, 3) → {"pose_6d": (B, 96) = pose +
    out_p(h), "trans": (B, 3) = t + out_t(h)}."""
    h2o, fingers, glob, t = _inputs("grabnet_refinenet", h2o_dist, fpose_rhand_rotmat,
                                    global_orient_rhand_rotmat, trans_rhand)
    net = _Net(state)
    pose = refinenet_pose_6d(fingers, glob)
    x0 = _cat(net.bn("bn1", h2o), pose, t)  # 877
    h = net.resblock("rb1", 877, 512, x0)
    h = net.resblock("rb2", 1389, 512, _cat(h, x0))  # hidden first, input second
    h = net.resblock("rb3", 1389, 512, _cat(h, x0))
    return {"pose_6d": pose + net.linear("out_p", h), "trans": t + net.linear("out_t", h)}


def gnet_decode(state, dec_x) -> dict:
    """GOAL GNet's decoder: dec_x (B, 1053) = cat[betas, transl_obj, bps_obj, z] →
    {"pose": (B, 330), "trans": (B, 3), "dist": (B, 297), "gaze": (B, 3)}."""
    (x,) = _inputs("goal_gnet", dec_x)
    net = _Net(state)
    x0 = net.bn("dec_bn1", x)
    h = net.resblock("dec_rb1", 1053, 256, x0)
    h = net.resblock("dec_rb2", 1309, 256, _cat(x0, h))
    h = net.resblock("dec_rb3", 256, 256, h)
    return {"pose": net.linear("dec_pose", h), "trans": net.linear("dec_trans", h),
            "dist": net.linear("dec_dist", h), "gaze": net.linear("dec_gaze", h)}


def mnet_forward(state, dec_x) -> dict:
    """GOAL MNet: dec_x (B, 7543) → {"pose": (B, 3300), "trans": (B, 30), "xyz": (B, 12000),
    "rh2last": (B, 2970)} (10 future frames each, frame-major within a row)."""
    (x,) = _inputs("goal_mnet", dec_x)
    net = _Net(state)
    x0 = net.bn("dec_bn1", x)
    h = net.resblock("dec_rb1", 7543, 2048, x0)
    h = net.resblock("dec_rb2", 9591, 1024, _cat(x0, h))
    h = net.resblock("dec_rb3", 1024, 1024, h)
    h = net.resblock("dec_rb4", 1024, 2048, h)
    return {"pose": net.linear("dec_pose", h), "trans": net.linear("dec_trans", h),
            "xyz": net.linear("dec_xyz", h), "rh2last": net.linear("dec_dist", h)}


def run(kind, state, inputs) -> dict:
    """The inference call of ``kind`` on ``inputs`` ({argument name: array}, as random_inputs)."""
    fn = {"grabnet_coarsenet": coarsenet_decode, "grabnet_refinenet": refinenet_step,
          "goal_gnet": gnet_decode, "goal_mnet": mnet_forward}[_check(kind)]
    return fn(state, *(inputs[name] for name, _ in INPUTS[kind]))
