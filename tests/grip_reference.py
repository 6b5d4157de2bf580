"""Independent float64 numpy reimplementation of GRIP's networks in eval mode.

Written from the documented architecture (official-models.md §1.2–1.4, §4.1–4.3 and the
state_dict tables of its appendix A), not from the official code, and never uses hoikit, so the
tests compare two independent implementations:

* CNet = ``hand_net_emb(n_neurons=2048, dec_in=4830, out_frames=2)``, ``embed_dim`` 256;
* RNet = ``hand_net(n_neurons=1024, dec_in=1890, out_frames=1)``;
* ANet = ``arm_net_emb(n_neurons=2048, dec_in=1162, out_frames=6)``, ``embed_dim`` 64.

Building blocks: ``ResBlock(Fin, Fout)`` with hidden width always 256 (fc1, bn1, fc2, bn2, and fc3
only when Fin ≠ Fout); LeakyReLU 0.2 everywhere, including on the fc3 projection of the skip and
after the sum (every call site uses ``final_nl=True``); BatchNorm1d in eval mode with eps 1e-5;
dropout is the identity. Forward of all three: ``X0 = dec_bn1(x)``, ``h = rb1(X0)``,
``h = rb2(cat[X0, h])``; the embedding nets then ``e = leaky(enc_bn(enc(h)))`` reshaped to
``(B, frames, embed_dim)`` — CNet adds frame 0 to the later frames (latent temporal consistency,
``e[:, 1] += e[:, 0]``), ANet takes the cumulative sum over its 6 frames — reshaped to
``(B·frames, embed_dim)`` and decoded by ``leaky(dec_bn(dec(e)))``; then ``rb3``, ``rb4`` and the
linear heads, ``int_field`` through a sigmoid. Output rows are batch-major (row ``b·frames + t``).

Also both 6D → rotation-matrix conventions (§1.4): GrabNet's column 6D and GOAL/GRIP's row 6D
(pytorch3d).
"""
from __future__ import annotations

import collections

import numpy as np

import reference_smplx

KINDS = ("grip_cnet", "grip_rnet", "grip_anet")
RESBLOCK_HIDDEN = 256
BN_EPS = 1e-5
LEAKY = 0.2

# n_neurons, dec_in, out_frames, embed_dim (None: no embedding), heads in registration order
CONFIG = {
    "grip_cnet": dict(n_neurons=2048, dec_in=4830, out_frames=2, embed_dim=256,
                      heads=(("dec_pose", 180), ("dec_dist", 198))),
    "grip_rnet": dict(n_neurons=1024, dec_in=1890, out_frames=1, embed_dim=None,
                      heads=(("dec_pose", 180), ("dec_dist", 198))),
    "grip_anet": dict(n_neurons=2048, dec_in=1162, out_frames=6, embed_dim=64,
                      heads=(("dec_pose", 24), ("dec_xyz", 594), ("dec_dist", 198))),
}
# official output name of each head (int_field = sigmoid of dec_dist)
HEAD_OUTPUT = {"dec_pose": "pose", "dec_dist": "int_field", "dec_xyz": "xyz"}

# The appendix's totals: tensors in the state_dict, trainable parameters (BN running stats and
# num_batches_tracked excluded).
EXPECTED_TENSORS = {"grip_cnet": 85, "grip_rnet": 71, "grip_anet": 87}
EXPECTED_PARAMS = {"grip_cnet": 25_728_310, "grip_rnet": 6_636_094, "grip_anet": 13_144_260}


def input_size(kind) -> int:
    return CONFIG[_check(kind)]["dec_in"]


def frames(kind) -> int:
    """Output rows per input row (CNet 2, RNet 1, ANet 6)."""
    return CONFIG[_check(kind)]["out_frames"]


def output_shapes(kind, batch) -> dict:
    """{output name: shape} of ``forward`` for a batch of ``batch`` rows."""
    cfg = CONFIG[_check(kind)]
    rows = batch * cfg["out_frames"]
    return {HEAD_OUTPUT[name]: (rows, n) for name, n in cfg["heads"]}


def _check(kind):
    if kind not in CONFIG:
        raise ValueError(f"unknown kind {kind!r}; expected one of {KINDS}")
    return kind


# ----------------------------------------------------------------------------------- state_dict


def _linear_spec(name, fin, fout):
    return [(f"{name}.weight", (fout, fin)), (f"{name}.bias", (fout,))]


def _bn_spec(name, n):
    return [(f"{name}.weight", (n,)), (f"{name}.bias", (n,)), (f"{name}.running_mean", (n,)),
            (f"{name}.running_var", (n,)), (f"{name}.num_batches_tracked", ())]


def _resblock_spec(name, fin, fout):
    out = _linear_spec(f"{name}.fc1", fin, RESBLOCK_HIDDEN) + _bn_spec(f"{name}.bn1", RESBLOCK_HIDDEN)
    out += _linear_spec(f"{name}.fc2", RESBLOCK_HIDDEN, fout) + _bn_spec(f"{name}.bn2", fout)
    if fin != fout:
        out += _linear_spec(f"{name}.fc3", fin, fout)
    return out


def _blocks(kind):
    """(name, Fin, Fout) of the four ResBlocks."""
    cfg = CONFIG[kind]
    n, d = cfg["n_neurons"], cfg["dec_in"]
    return [("dec_rb1", d, n), ("dec_rb2", d + n, n // 2), ("dec_rb3", n // 2, n // 2),
            ("dec_rb4", n // 2, n)]


def spec(kind) -> list:
    """[(key, shape)] in state_dict (registration) order."""
    cfg = CONFIG[_check(kind)]
    n, d, e = cfg["n_neurons"], cfg["dec_in"], cfg["embed_dim"]
    (rb1, rb2, rb3, rb4) = _blocks(kind)
    out = _bn_spec("dec_bn1", d) + _resblock_spec(*rb1) + _resblock_spec(*rb2)
    if e is not None:
        out += _linear_spec("enc", n // 2, cfg["out_frames"] * e) + _bn_spec("enc_bn", cfg["out_frames"] * e)
        out += _linear_spec("dec", e, n // 2) + _bn_spec("dec_bn", n // 2)
    out += _resblock_spec(*rb3) + _resblock_spec(*rb4)
    for head, size in cfg["heads"]:
        out += _linear_spec(head, n, size)
    return out


def is_buffer(key) -> bool:
    """BatchNorm running statistics and counters (not trainable parameters)."""
    return key.endswith((".running_mean", ".running_var", ".num_batches_tracked"))


def param_count(kind) -> int:
    return sum(int(np.prod(shape)) for key, shape in spec(kind) if not is_buffer(key))


def random_state_of(items, seed=0) -> "collections.OrderedDict[str, np.ndarray]":
    """A random but well-conditioned state_dict for the (key, shape) ``items``: Linear weights
    ~ N(0, 1/fan_in), biases ~ N(0, 0.05²), BN weight ~ U(0.7, 1.3), bias ~ N(0, 0.05²),
    running_mean ~ N(0, 0.05²), running_var ~ U(0.5, 2) (positive), num_batches_tracked a random
    int64 scalar. float32."""
    rng = np.random.default_rng(seed)
    batchnorms = {key.rsplit(".", 1)[0] for key, _ in items if key.endswith(".running_mean")}
    out = collections.OrderedDict()
    for key, shape in items:
        module, field = key.rsplit(".", 1)
        if field == "num_batches_tracked":
            out[key] = np.array(rng.integers(1, 10**6), dtype=np.int64)
        elif field == "running_var":
            out[key] = rng.uniform(0.5, 2.0, shape).astype(np.float32)
        elif field == "weight" and module in batchnorms:
            out[key] = rng.uniform(0.7, 1.3, shape).astype(np.float32)
        elif field == "weight":
            w = rng.standard_normal(shape, dtype=np.float32)
            w *= np.float32(1.0 / np.sqrt(shape[1]))
            out[key] = w
        else:  # biases, running_mean
            out[key] = (0.05 * rng.standard_normal(shape, dtype=np.float32)).astype(np.float32)
    return out


def random_state(kind, seed=0) -> "collections.OrderedDict[str, np.ndarray]":
    """``random_state_of`` the GRIP network ``kind``'s state dict."""
    return random_state_of(spec(kind), seed)


def random_input(kind, batch, seed=0) -> np.ndarray:
    """(batch, input_size) float64, N(0, 1)."""
    return np.random.default_rng(seed).standard_normal((batch, input_size(kind)))


# ------------------------------------------------------------------------------------- forward


def _leaky(x):
    return np.where(x >= 0, x, LEAKY * x)


def _sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class _Net:
    def __init__(self, state):
        self.state = state

    def p(self, key):
        return np.asarray(self.state[key], np.float64)

    def linear(self, name, x):
        return x @ self.p(f"{name}.weight").T + self.p(f"{name}.bias")

    def bn(self, name, x):
        mean, var = self.p(f"{name}.running_mean"), self.p(f"{name}.running_var")
        return (x - mean) / np.sqrt(var + BN_EPS) * self.p(f"{name}.weight") + self.p(f"{name}.bias")

    def resblock(self, name, fin, fout, x):
        assert x.shape[1] == fin, (name, x.shape, fin)
        skip = x if fin == fout else _leaky(self.linear(f"{name}.fc3", x))
        h = _leaky(self.bn(f"{name}.bn1", self.linear(f"{name}.fc1", x)))
        h = self.bn(f"{name}.bn2", self.linear(f"{name}.fc2", h))
        return _leaky(skip + h)


def forward(kind, state, x) -> dict:
    """Eval-mode forward pass in float64. ``x``: (B, input_size). Returns {name: array}:
    CNet pose (B·2, 180), int_field (B·2, 198); RNet pose (B, 180), int_field (B, 198);
    ANet pose (B·6, 24), int_field (B·6, 198), xyz (B·6, 594)."""
    cfg = CONFIG[_check(kind)]
    x = np.asarray(x, np.float64)
    if x.ndim != 2 or x.shape[1] != cfg["dec_in"]:
        raise ValueError(f"{kind}: x must be (B, {cfg['dec_in']}), got {x.shape}")
    net = _Net(state)
    rb1, rb2, rb3, rb4 = _blocks(kind)
    batch = x.shape[0]
    x0 = net.bn("dec_bn1", x)
    h = net.resblock(*rb1, x0)
    h = net.resblock(*rb2, np.concatenate([x0, h], axis=1))
    if cfg["embed_dim"] is not None:
        nf, dim = cfg["out_frames"], cfg["embed_dim"]
        e = _leaky(net.bn("enc_bn", net.linear("enc", h))).reshape(batch, nf, dim)
        if kind == "grip_cnet":
            e = e.copy()
            e[:, 1:] += e[:, :1]  # e_t ← e_t + e_0 for t ≥ 1 (nf = 2: e[:, 1] += e[:, 0])
        else:
            e = np.cumsum(e, axis=1)  # ANet: e_t ← Σ_{k ≤ t} e_k
        e = e.reshape(batch * nf, dim)
        h = _leaky(net.bn("dec_bn", net.linear("dec", e)))
    h = net.resblock(*rb3, h)
    h = net.resblock(*rb4, h)
    out = {}
    for head, _ in cfg["heads"]:
        y = net.linear(head, h)
        out[HEAD_OUTPUT[head]] = _sigmoid(y) if head == "dec_dist" else y
    return out


# ------------------------------------------------------------------------------------ rotations


# the 6D conventions (official-models.md §1.4) as the SMPL-X reference implements them
rot6d_column_to_matrix = reference_smplx.rot6d_col_to_matrix  # GrabNet: the first two columns
rot6d_row_to_matrix = reference_smplx.rot6d_row_to_matrix  # GOAL / GRIP (pytorch3d): the first two rows
