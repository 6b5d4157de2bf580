"""The thesis' networks on the native side (candle), loaded from the official checkpoints.

``load(kind, path)`` reads a PyTorch checkpoint (``torch.save(state_dict)``: the ZIP format of
torch ≥ 1.6 or the legacy stream of torch ≤ 1.5) or a safetensors file, checks every key and
shape against the network (official-models.md Appendix A) and returns the network with its
official module's method, in eval mode, returning the outputs under the official names:

=====================  ===============================================  ==========================================
kind                   method (inputs, per row)                         outputs (rows = batch × frames)
=====================  ===============================================  ==========================================
``grip_cnet``          ``forward(x)`` (4830)                            ``pose`` (2B, 180), ``int_field`` (2B, 198)
``grip_rnet``          ``forward(x)`` (1890)                            ``pose`` (B, 180), ``int_field`` (B, 198)
``grip_anet``          ``forward(x)`` (1162)                            ``pose``, ``int_field``, ``xyz`` (6B, …)
``grabnet_coarsenet``  ``decode(z (16), bps_object (4096))``            ``pose_6d`` (B, 96), ``trans`` (B, 3)
``grabnet_refinenet``  ``refine_step(h2o_dist, fpose_rhand_rotmat,      ``pose_6d`` (B, 96), ``trans`` (B, 3)
                       global_orient_rhand_rotmat, trans_rhand)``
``goal_gnet``          ``decode(dec_x)`` (1053)                         ``pose`` 330, ``trans`` 3, ``dist`` 297,
                                                                        ``gaze`` 3
``goal_mnet``          ``forward(dec_x)`` (7543)                        ``pose`` 3300, ``trans`` 30, ``xyz`` 12000,
                                                                        ``rh2last`` 2970
=====================  ===============================================  ==========================================

A RefineNet checkpoint's ``rhm_train.*`` entries (the MANO layer its trainer saved along) are
accepted and ignored. Loading never runs code from the file: pickles go through hoikit's own VM, which knows only
tensors, storages and plain containers. A bad file raises ``CheckpointError`` (a ValueError)
with a one-line message naming the file and what is missing, unexpected or mis-shaped.
"""
from __future__ import annotations

import numpy as np

from . import _native
from . import rotations

CheckpointError = _native.CheckpointError
KINDS = ("grip_cnet", "grip_rnet", "grip_anet", "grabnet_coarsenet", "grabnet_refinenet", "goal_gnet", "goal_mnet")


def _rows(name: str, x, shape: tuple) -> np.ndarray:
    """``x`` as C-contiguous float32 (B, width): ``shape`` is the per-row shape."""
    a = np.ascontiguousarray(x, dtype=np.float32)
    if a.ndim != 1 + len(shape) or a.shape[1:] != shape:
        raise ValueError(f"{name} must have shape (B, {', '.join(map(str, shape))}), got {a.shape}")
    return a.reshape(len(a), -1)


class Net:
    """A loaded network: ``kind``, ``input_size`` and its official method."""

    def __init__(self, native):
        self._n = native

    @property
    def kind(self) -> str:
        return self._n.kind

    @property
    def input_size(self) -> int:
        return self._n.input_size

    def _call(self, named: dict, outputs=None) -> dict:
        rows = {len(v) for v in named.values()}
        if len(rows) != 1:
            raise ValueError(f"{self.kind}: the inputs have different batch sizes "
                             f"({', '.join(f'{k} {len(v)}' for k, v in named.items())})")
        return dict(self._n.call(list(named.values()), None if outputs is None else list(outputs)))

    def forward(self, x, outputs=None) -> dict:
        """``x`` (B, input_size) → {output name: float32 array}; ``outputs``: only these (a
        pipeline that needs ``pose`` alone skips the other heads). GRIP's three and GOAL's MNet."""
        if self.kind not in ("grip_cnet", "grip_rnet", "grip_anet", "goal_mnet"):
            raise TypeError(f"{self.kind} has no forward; see its own method")
        x = np.ascontiguousarray(x, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.input_size:
            raise ValueError(f"{self.kind}: the input must have shape (B, {self.input_size}), got {x.shape}")
        return self._call({"x": x}, outputs)

    def __repr__(self) -> str:
        return f"<hoikit.nets.{type(self).__name__} {self.kind}, input {self.input_size}>"


class CoarseNet(Net):
    """GrabNet's CoarseNet at inference: its cVAE decoder."""

    def decode(self, z, bps_object) -> dict:
        """``z`` (B, 16), ``bps_object`` (B, 4096) BPS distances → ``pose_6d`` (B, 96: 16 joints,
        GrabNet's column 6D, joint 0 the global orientation) and ``trans`` (B, 3)."""
        return self._call({"z": _rows("z", z, (16,)), "bps_object": _rows("bps_object", bps_object, (4096,))})


class RefineNet(Net):
    """GrabNet's RefineNet, one refinement iteration (the official forward runs three, posing the
    MANO hand and measuring its distances to the object in between)."""

    def refine_step(self, h2o_dist, fpose_rhand_rotmat, global_orient_rhand_rotmat, trans_rhand) -> dict:
        """``h2o_dist`` (B, 778), ``fpose_rhand_rotmat`` (B, 15, 3, 3), ``global_orient_rhand_rotmat``
        (B, 3, 3), ``trans_rhand`` (B, 3) → the refined ``pose_6d`` (B, 96) and ``trans`` (B, 3)."""
        return self._call({"h2o_dist": _rows("h2o_dist", h2o_dist, (778,)),
                           "fpose_rhand_rotmat": _rows("fpose_rhand_rotmat", fpose_rhand_rotmat, (15, 3, 3)),
                           "global_orient_rhand_rotmat": _rows("global_orient_rhand_rotmat",
                                                               global_orient_rhand_rotmat, (3, 3)),
                           "trans_rhand": _rows("trans_rhand", trans_rhand, (3,))})


class GNet(Net):
    """GOAL's GNet at inference: its cVAE decoder."""

    def decode(self, dec_x) -> dict:
        """``dec_x`` (B, 1053) = [betas, object translation, object BPS, z] → ``pose`` (B, 330),
        ``trans`` (B, 3), ``dist`` (B, 297), ``gaze`` (B, 3)."""
        return self._call({"dec_x": _rows("dec_x", dec_x, (1053,))})


_CLASSES = {"grabnet_coarsenet": CoarseNet, "grabnet_refinenet": RefineNet, "goal_gnet": GNet}


def load(kind: str, path) -> Net:
    """The network ``kind`` (one of ``KINDS``) with the weights of the checkpoint at ``path``."""
    if kind not in KINDS:
        raise ValueError(f"unknown network '{kind}' (one of {', '.join(KINDS)})")
    return _CLASSES.get(kind, Net)(_native.nets_load(kind, str(path)))


def rot6d_to_matrix(d6, convention: str = "row") -> np.ndarray:
    """(…, 6) → (…, 3, 3): ``row`` = GOAL/GRIP (pytorch3d, the first two rows), ``column`` =
    GrabNet (the first two columns, row-interleaved), official-models.md §1.4."""
    names = {"row": "row", "column": "col", "col": "col"}
    if convention not in names:
        raise ValueError(f"unknown 6D convention '{convention}' (row, column)")
    return rotations.rot6d_to_matrix(np.asarray(d6, np.float32), names[convention])


# ------------------------------------------------------------------------ bases and sampling

_AXES = {"x": 0, "y": 1, "z": 2}


def bps_sphere(n: int, radius: float, seed: int = 13) -> np.ndarray:
    """(n, 3) float32 points uniform in a ball, exactly as the official bases were made (NumPy's
    legacy RNG, official-models.md §5.2): GOAL/GRIP ``obj`` = ``bps_sphere(1024, 0.15)``."""
    return _native.bps_sphere(int(n), float(radius), int(seed))


def bps_hemisphere(n: int, radius: float, axis: str = "-y", seed: int = 13) -> np.ndarray:
    """(n, 3) float32 points of a half ball on the ``axis`` side ('-y', '+x', …): GRIP's hand
    bases (the ambient sensor) = ``bps_hemisphere(1024, 0.2, '-y')``."""
    if len(axis) != 2 or axis[0] not in "+-" or axis[1] not in _AXES:
        raise ValueError(f"axis '{axis}' is not one of ±x, ±y, ±z")
    return _native.bps_hemisphere(int(n), float(radius), _AXES[axis[1]], axis[0] == "-", int(seed))


def bps_encode(basis, points) -> np.ndarray:
    """(B, N) BPS distances (bps_torch ``encode``, feature ``dists``): for each of the basis'
    N points (N, 3), the distance to the nearest of a row's points (B, P, 3) or (P, 3)."""
    b = _array("basis", basis, (None, 3))
    p = np.asarray(points, dtype=np.float64)
    p = _array("points", p[None] if p.ndim == 2 else p, ("T", None, 3), len(p) if p.ndim == 3 else 1)
    if p.shape[1] < 1:
        raise ValueError("points holds no points")
    return _native.bps_encode(b, p)


class PointIndex:
    """Points (P, 3) in a kd-tree, for many nearest-distance queries against the same points."""

    def __init__(self, points):
        p = _array("points", points, (None, 3))
        if len(p) < 1:
            raise ValueError("points holds no points")
        self._i = _native.PointIndex(p)

    def distances(self, queries) -> np.ndarray:
        """(…, 3) queries → (…) distances to the nearest indexed point."""
        q = np.asarray(queries, dtype=np.float64)
        flat = _array("queries", q.reshape(-1, 3) if q.ndim >= 1 and q.shape[-1] == 3 else q, (None, 3))
        return self._i.distances(flat).reshape(q.shape[:-1])

    def nearest(self, queries) -> np.ndarray:
        """(…, 3) queries → (…) index of the nearest indexed point (int64)."""
        q = np.asarray(queries, dtype=np.float64)
        flat = _array("queries", q.reshape(-1, 3) if q.ndim >= 1 and q.shape[-1] == 3 else q, (None, 3))
        return self._i.nearest(flat).astype(np.int64).reshape(q.shape[:-1])


def sample_ids(n_vertices: int, k: int, seed: int = 100) -> np.ndarray:
    """``k`` distinct vertex ids as ``np.random.RandomState(seed).choice(n, k, replace=False)``
    draws them: the official object-point sampling (seed 100, k = 2048)."""
    return _native.sample_ids(int(n_vertices), int(k), int(seed))


def surface_samples(vertices, faces, n: int, seed: int = 100) -> np.ndarray:
    """``n`` area-weighted points on a triangle mesh (float64), as NumPy draws them with
    ``rng = RandomState(seed)``: ``rng.choice(F, n, p=area / area.sum())``, then
    ``a, b = rng.random_sample((2, n, 1))`` folded into the triangle, ``v0 + a·e1 + b·e2``."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or (f.size and f.min() < 0):
        raise ValueError(f"vertices (V, 3) and faces (F, 3) of non-negative indices expected, got {v.shape}, {f.shape}")
    return _native.surface_samples(v, np.ascontiguousarray(f, dtype=np.uint32), int(n), int(seed))


# ---------------------------------------------------------------------------- GRIP's inputs

HAND_SAMPLES = 99  # sampled vertices per hand (GRIP's 400-vertex subset)
BASIS_POINTS = 1024


def _array(name, x, shape, frames=None):
    """``x`` as a C-contiguous float32 array of ``shape`` (None = any, 'T' = the frame count)."""
    a = np.asarray(x, dtype=np.float64)
    want = tuple(frames if s == "T" else s for s in shape)
    if a.ndim != len(want) or any(w is not None and w != d for w, d in zip(want, a.shape)):
        raise ValueError(f"{name} must have shape {tuple('T' if s == 'T' else ('P' if s is None else s) for s in shape)}"
                         f" with T = {frames}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or infinite values")
    return np.ascontiguousarray(a, dtype=np.float32)


def grip_cnet_inputs(local_rotmats, betas, rh_verts, lh_verts, obj_points, rh_wrist_rot, lh_wrist_rot,
                     rh_middle1, lh_middle1, basis_rh, basis_lh, fps: float = 30.0) -> np.ndarray:
    """(T, 4830) CNet inputs, one per frame, from a sequence of T frames (official-models.md
    §4.1): ``local_rotmats`` (T, 55, 3, 3) SMPL-X local rotations, ``betas`` (10,), the 99
    sampled vertices per hand of the mean-hand body (T, 99, 3), the object's points (T, P, 3),
    each wrist's global rotation (T, 3, 3) and middle1 joint (T, 3), and each hand's ambient basis
    (1024, 3). Frame t's window is t−1 … t+10, clamped to the sequence."""
    t = np.asarray(local_rotmats).shape[0] if np.ndim(local_rotmats) else 0
    if t < 1:
        raise ValueError("local_rotmats must hold at least one frame (T, 55, 3, 3)")
    a = dict(local_rotmats=_array("local_rotmats", local_rotmats, ("T", 55, 3, 3), t),
             betas=_array("betas", np.ravel(betas), (10,)),
             rh_verts=_array("rh_verts", rh_verts, ("T", HAND_SAMPLES, 3), t),
             lh_verts=_array("lh_verts", lh_verts, ("T", HAND_SAMPLES, 3), t),
             obj_points=_array("obj_points", obj_points, ("T", None, 3), t),
             rh_wrist_rot=_array("rh_wrist_rot", rh_wrist_rot, ("T", 3, 3), t),
             lh_wrist_rot=_array("lh_wrist_rot", lh_wrist_rot, ("T", 3, 3), t),
             rh_middle1=_array("rh_middle1", rh_middle1, ("T", 3), t),
             lh_middle1=_array("lh_middle1", lh_middle1, ("T", 3), t),
             basis_rh=_array("basis_rh", basis_rh, (BASIS_POINTS, 3)),
             basis_lh=_array("basis_lh", basis_lh, (BASIS_POINTS, 3)))
    if a["obj_points"].shape[1] < 1:
        raise ValueError("obj_points holds no points")
    return _native.grip_cnet_inputs(*a.values(), float(fps))


def grip_rnet_inputs(fullpose_rotmats, betas, rh_verts778, lh_verts778, obj_points) -> np.ndarray:
    """(N, 1890) RNet inputs (official-models.md §4.2): per row, the full pose's 54 non-root
    rotations (N, 55, 3, 3), ``betas`` (10,), and each of the 778 MANO-order vertices per hand
    (N, 778, 3) against the object's points (N, P, 3)."""
    n = np.asarray(fullpose_rotmats).shape[0] if np.ndim(fullpose_rotmats) else 0
    if n < 1:
        raise ValueError("fullpose_rotmats must hold at least one row (N, 55, 3, 3)")
    a = (_array("fullpose_rotmats", fullpose_rotmats, ("T", 55, 3, 3), n), _array("betas", np.ravel(betas), (10,)),
         _array("rh_verts778", rh_verts778, ("T", 778, 3), n), _array("lh_verts778", lh_verts778, ("T", 778, 3), n),
         _array("obj_points", obj_points, ("T", None, 3), n))
    if a[-1].shape[1] < 1:
        raise ValueError("obj_points holds no points")
    return _native.grip_rnet_inputs(*a)


def grip_anet_inputs(current_rotmats, noisy_rotmats, betas, rh_h, lh_h, rh_p, lh_p, obj_points, obj_transl,
                     fps: float = 30.0) -> np.ndarray:
    """(T, 1162) ANet inputs (official-models.md §4.3), read as a sliding window: for frame t,
    the current arms (``current_rotmats`` (T, 55, 3, 3)) and "_h" body (``rh_h``/``lh_h``
    (T, 99, 3)) at t, the noisy arms (``noisy_rotmats``) and their body (``rh_p``/``lh_p``) at
    t+1 … t+5, the object's points (T, P, 3) and translation (T, 3); frames clamped at the ends."""
    t = np.asarray(current_rotmats).shape[0] if np.ndim(current_rotmats) else 0
    if t < 1:
        raise ValueError("current_rotmats must hold at least one frame (T, 55, 3, 3)")
    a = (_array("current_rotmats", current_rotmats, ("T", 55, 3, 3), t),
         _array("noisy_rotmats", noisy_rotmats, ("T", 55, 3, 3), t),
         _array("betas", np.ravel(betas), (10,)),
         _array("rh_h", rh_h, ("T", HAND_SAMPLES, 3), t), _array("lh_h", lh_h, ("T", HAND_SAMPLES, 3), t),
         _array("rh_p", rh_p, ("T", HAND_SAMPLES, 3), t), _array("lh_p", lh_p, ("T", HAND_SAMPLES, 3), t),
         _array("obj_points", obj_points, ("T", None, 3), t), _array("obj_transl", obj_transl, ("T", 3), t))
    if a[7].shape[1] < 1:
        raise ValueError("obj_points holds no points")
    return _native.grip_anet_inputs(*a, float(fps))


def grip_anet_apply(current_rotmats, pose_rows) -> np.ndarray:
    """(T, 4, 3, 3) shoulders and elbows (SMPL-X 16–19) of each frame corrected by its own
    window's first ANet output frame: ``ΔR · R_current`` (``pose_rows``: ANet's (6T, 24))."""
    t = np.asarray(current_rotmats).shape[0] if np.ndim(current_rotmats) else 0
    if t < 1:
        raise ValueError("current_rotmats must hold at least one frame (T, 55, 3, 3)")
    return _native.grip_anet_apply(_array("current_rotmats", current_rotmats, ("T", 55, 3, 3), t),
                                   _array("pose_rows", pose_rows, (6 * t, 24)))
