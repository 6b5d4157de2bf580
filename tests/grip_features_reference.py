"""Independent float64 numpy brute-force reference for GRIP's input features and the BPS bases.

Written from the documented behaviour (official-models.md §1.4, §1.5, §4.1, §4.2, §4.4, §5.2),
not from the official code, and never uses hoikit, so the tests compare two independent
implementations.

* ``bps_sphere`` / ``bps_hemisphere``: the BPS basis sampler of the original (MIT) BPS code, as
  used by bps_torch with seed 13. NumPy's own legacy generator (``np.random.RandomState``, the
  same Mersenne-Twister stream as ``np.random.seed``) draws every ``normal`` (row-major, n×3)
  before any ``uniform`` (n×1); each row is made unit length, scaled by ``radius · u^(1/3)`` in
  float64, and the result is cast to float32. The hemisphere draws ``2n`` points that way, sorts
  them by the axis coordinate (ascending) and keeps the first ``n`` ('-' axes) or the last ``n``
  ('+' axes).
* ``sample_ids``: the official object-point sampling of GRIP (and GrabNet's new-object test):
  ``np.random.seed(seed); np.random.choice(N, k, replace=False)`` — NumPy legacy
  ``permutation(N)[:k]``.
* ``cnet_inputs``: the 4830-wide CNet input of every frame of a sequence (§4.1, §4.4).
* ``rnet_inputs``: the 1890-wide RNet input of every row (§4.2).
* ``anet_inputs``: the 1162-wide ANet input of every frame (§4.3, hoikit's sliding-window reading:
  frame t's window index i is frame clamp(t − 1 + i, 0, T − 1)); ``anet_apply``: ANet's row-6D
  residual ``pose`` output applied to the current arm rotations (ΔR @ R_current), each frame
  keeping its own window's first output frame.

Nearest neighbours are plain brute force (every query point against every object point, in
chunks), distances are true Euclidean distances (not squared), as bps_torch's ``dists``.
"""
from __future__ import annotations

import numpy as np

import reference_smplx

# (name, width) of the ten CNet feature blocks, in input order (§4.1).
CNET_BLOCKS = (
    ("fullpose", 2 * 24 * 6),  # 288
    ("betas", 10),
    ("rh2obj_exp", 2 * 99),
    ("lh2obj_exp", 2 * 99),
    ("bps_obj_rh", 2 * 1024),
    ("bps_obj_lh", 2 * 1024),
    ("rh2obj_h", 10),
    ("lh2obj_h", 10),
    ("rh2obj_h_vel", 10),
    ("lh2obj_h_vel", 10),
)
CNET_WIDTH = 4830
# (name, width) of the four RNet feature blocks (§4.2).
RNET_BLOCKS = (("fullpose", 54 * 6), ("betas", 10), ("rh2obj_exp", 778), ("lh2obj_exp", 778))
RNET_WIDTH = 1890
# (name, width) of the fourteen ANet feature blocks (§4.3).
ANET_BLOCKS = (
    ("arm_pose", 4 * 6),  # current arms, window frame 1
    ("arm_residuals", 5 * 4 * 6),  # noisy @ currentᵀ, window frames 2 … 6
    ("betas", 10),
    ("rh2obj_h_exp", 99),
    ("lh2obj_h_exp", 99),
    ("rh2obj_p_exp", 99),
    ("lh2obj_p_exp", 99),
    ("rh2obj_h_vel", 99),
    ("lh2obj_h_vel", 99),
    ("rh_p_minus_h", 99),  # (d_p[w2] − d_h[w1])·fps
    ("lh_p_minus_h", 99),
    ("rh_cos", 99),  # cos∠(v_p[w2] − v_h[w1], v_h[w1] − v_h[w0])
    ("lh_cos", 99),
    ("obj_vel", 6 * 3),
)
ANET_WIDTH = 1162
ANET_ARMS = slice(16, 20)  # SMPL-X 16–19: L/R shoulder, L/R elbow
ANET_OUT_FRAMES = 6
COSINE_EPS = 1e-8
OBJ_VEL_DIVISOR = 30.0  # the official code divides the object's step by 30, whatever the fps

N_JOINTS = 55
N_HAND_SAMPLED = 99  # sampled vertices per hand (of the 400 sampled SMPL-X vertices)
N_HAND_MANO = 778
N_AMBIENT = 1024
N_BETAS = 10
WINDOW = 12  # frames t-1 … t+10
PROXIMITY_EXP = 50.0
AMBIENT_EXP = 5.0

assert sum(w for _, w in CNET_BLOCKS) == CNET_WIDTH
assert sum(w for _, w in RNET_BLOCKS) == RNET_WIDTH
assert sum(w for _, w in ANET_BLOCKS) == ANET_WIDTH


# ----------------------------------------------------------------------------------- BPS bases


def _sphere_float64(n, radius, seed):
    """n points uniform in the ball of ``radius`` (float64, before the float32 cast)."""
    rng = np.random.RandomState(seed)
    x = rng.normal(size=[n, 3])
    norms = np.sqrt(x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1] + x[:, 2] * x[:, 2]).reshape(-1, 1)
    unit = x / norms
    r = rng.uniform(size=[n, 1])
    return radius * unit * np.power(r, 1.0 / 3.0)


_AXES = {"x": 0, "y": 1, "z": 2}


def _hemisphere_float64(n, radius, axis, seed):
    if not (isinstance(axis, str) and len(axis) == 2 and axis[0] in "+-" and axis[1] in _AXES):
        raise ValueError(f"axis must be one of -x, +x, -y, +y, -z, +z, got {axis!r}")
    points = _sphere_float64(2 * n, radius, seed)
    order = np.argsort(points[:, _AXES[axis[1]]])
    keep = order[:n] if axis[0] == "-" else order[n:]
    return points[keep]


def bps_sphere(n, radius, seed=13, dtype=np.float32):
    """(n, 3) float32: the BPS basis of n points uniform in the ball of ``radius`` (§5.2).
    ``dtype=np.float64`` gives the values before the cast (the §5.2 test vectors)."""
    return _sphere_float64(int(n), float(radius), seed).astype(dtype)


def bps_hemisphere(n, radius, axis="-y", seed=13, dtype=np.float32):
    """(n, 3) float32: the half-ball basis (GRIP's ``rh``/``lh`` ambient sensor, n=1024, r=0.2,
    '-y'): 2n ball points, sorted by the axis coordinate, the first n ('-') or last n ('+')."""
    return _hemisphere_float64(int(n), float(radius), axis, seed).astype(dtype)


def sample_ids(n_vertices, k, seed=100):
    """(k,) int64: the official object-point sampling, ``np.random.seed(seed)`` then
    ``np.random.choice(n_vertices, k, replace=False)`` (NumPy legacy ``permutation(N)[:k]``);
    GRIP uses seed 100 and k = 2048 (§4.4)."""
    return np.random.RandomState(seed).choice(n_vertices, k, replace=False).astype(np.int64)


# --------------------------------------------------------------------------- nearest neighbours


def nearest_distances(queries, points, chunk=1024):
    """(Q,) float64: Euclidean distance of each query point to its nearest point, brute force
    over every pair. The candidate is picked with the expanded form |q|² + |p|² − 2 q·p (fast),
    then its distance is recomputed exactly from the coordinate differences; a near-tie can pick
    the other point, whose distance differs by ~1e-13 only."""
    queries = np.asarray(queries, np.float64)
    points = np.asarray(points, np.float64)
    assert queries.ndim == 2 and queries.shape[1] == 3, queries.shape
    assert points.ndim == 2 and points.shape[1] == 3 and len(points) > 0, points.shape
    p_sq = (points * points).sum(axis=1)
    out = np.empty(len(queries))
    for start in range(0, len(queries), chunk):
        q = queries[start:start + chunk]
        nearest = np.argmin(p_sq[None, :] - 2.0 * (q @ points.T), axis=1)
        diff = q - points[nearest]
        out[start:start + chunk] = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2 + diff[:, 2] ** 2)
    return out


def _nearest_distances_plain(queries, points, chunk=128):
    """The same without the expansion: the minimum over all exact pair distances (slow; used to
    check ``nearest_distances``)."""
    queries = np.asarray(queries, np.float64)
    points = np.asarray(points, np.float64)
    out = np.empty(len(queries))
    for start in range(0, len(queries), chunk):
        diff = queries[start:start + chunk, None, :] - points[None, :, :]
        sq = diff[..., 0] ** 2 + diff[..., 1] ** 2 + diff[..., 2] ** 2
        out[start:start + chunk] = np.sqrt(sq.min(axis=1))
    return out


def _per_frame_distances(queries, points):
    """(T, Q, 3), (T, P, 3) → (T, Q): frame f's queries against frame f's points."""
    return np.stack([nearest_distances(q, p) for q, p in zip(queries, points)])


# ------------------------------------------------------------------------------- CNet features


def distance_velocity(d, fps=30.0):
    """GRIP's ``loc2vel`` variant (§1.4) along axis 0: vel[0] = (d[1] − d[0])·fps,
    vel[f] = (d[f] − d[f−1])·fps for f ≥ 1. A single frame has no motion: velocity 0."""
    d = np.asarray(d, np.float64)
    if len(d) < 2:
        return np.zeros_like(d)
    step = (d[1:] - d[:-1]) * fps
    return np.concatenate([step[:1], step], axis=0)


def window_frames(t, n_frames):
    """The 12 dataloader frames around frame t: t−1 … t+10, edge-padded (clamped)."""
    return np.clip(np.arange(t - 1, t - 1 + WINDOW), 0, n_frames - 1)


def _check_shape(name, array, shape):
    array = np.asarray(array, np.float64)
    assert array.shape == shape, f"{name}: shape {array.shape}, expected {shape}"
    assert np.all(np.isfinite(array)), f"{name}: not finite"
    return array


def cnet_inputs(local_rotmats, betas, rh_verts, lh_verts, obj_points, rh_wrist_rot, lh_wrist_rot,
                rh_middle1, lh_middle1, basis_rh, basis_lh, fps=30):
    """(T, 4830) float64: GRIP CNet's input for every frame t of a T-frame sequence.

    local_rotmats (T, 55, 3, 3) SMPL-X local joint rotations; betas (10,); rh_verts / lh_verts
    (T, 99, 3) the 99 sampled hand vertices of the mean-hand ("_h") body; obj_points (T, P, 3) the
    object's sampled points in world; rh_wrist_rot / lh_wrist_rot (T, 3, 3) global rotations of
    joints 21 / 20; rh_middle1 / lh_middle1 (T, 3) positions of joints 43 / 28; basis_rh /
    basis_lh (1024, 3) the ambient-sensor bases, placed at ``R_wrist[f] @ b + middle1[f]``.

    Row t uses the window t−1 … t+10 clamped to [0, T−1]: "frames 1, 2" are t, t+1 and
    "frames 1–10" are t … t+9 (clamped). The distance velocity is taken over the whole sequence
    (``distance_velocity``) before windowing. Blocks in order: ``CNET_BLOCKS``.
    """
    local_rotmats = np.asarray(local_rotmats, np.float64)
    n_frames = local_rotmats.shape[0]
    assert n_frames >= 1
    local_rotmats = _check_shape("local_rotmats", local_rotmats, (n_frames, N_JOINTS, 3, 3))
    betas = _check_shape("betas", betas, (N_BETAS,))
    rh_verts = _check_shape("rh_verts", rh_verts, (n_frames, N_HAND_SAMPLED, 3))
    lh_verts = _check_shape("lh_verts", lh_verts, (n_frames, N_HAND_SAMPLED, 3))
    obj_points = np.asarray(obj_points, np.float64)
    assert obj_points.ndim == 3 and obj_points.shape[1] > 0
    obj_points = _check_shape("obj_points", obj_points, (n_frames, obj_points.shape[1], 3))
    rh_wrist_rot = _check_shape("rh_wrist_rot", rh_wrist_rot, (n_frames, 3, 3))
    lh_wrist_rot = _check_shape("lh_wrist_rot", lh_wrist_rot, (n_frames, 3, 3))
    rh_middle1 = _check_shape("rh_middle1", rh_middle1, (n_frames, 3))
    lh_middle1 = _check_shape("lh_middle1", lh_middle1, (n_frames, 3))
    basis_rh = _check_shape("basis_rh", basis_rh, (N_AMBIENT, 3))
    basis_lh = _check_shape("basis_lh", basis_lh, (N_AMBIENT, 3))

    # per-frame sensors over the whole sequence
    rh_d = _per_frame_distances(rh_verts, obj_points)  # (T, 99)
    lh_d = _per_frame_distances(lh_verts, obj_points)
    rh_amb_pts = np.einsum("fij,bj->fbi", rh_wrist_rot, basis_rh) + rh_middle1[:, None, :]
    lh_amb_pts = np.einsum("fij,bj->fbi", lh_wrist_rot, basis_lh) + lh_middle1[:, None, :]
    rh_amb = _per_frame_distances(rh_amb_pts, obj_points)  # (T, 1024)
    lh_amb = _per_frame_distances(lh_amb_pts, obj_points)
    rh_vel = distance_velocity(rh_d, fps)
    lh_vel = distance_velocity(lh_d, fps)

    rows = []
    for t in range(n_frames):
        w = window_frames(t, n_frames)
        now = w[1:3]  # frames 1, 2 = t, t+1
        future = w[1:11]  # frames 1 … 10 = t … t+9
        parts = [
            local_rotmats[now][:, 1:25, :2, :].reshape(-1),
            betas,
            np.exp(-PROXIMITY_EXP * rh_d[now]).reshape(-1),
            np.exp(-PROXIMITY_EXP * lh_d[now]).reshape(-1),
            np.exp(-AMBIENT_EXP * rh_amb[now]).reshape(-1),
            np.exp(-AMBIENT_EXP * lh_amb[now]).reshape(-1),
            rh_d[future].mean(axis=1),
            lh_d[future].mean(axis=1),
            rh_vel[future].mean(axis=1),
            lh_vel[future].mean(axis=1),
        ]
        for (name, width), part in zip(CNET_BLOCKS, parts):
            assert part.shape == (width,), (name, part.shape, width)
        rows.append(np.concatenate(parts))
    out = np.stack(rows)
    assert out.shape == (n_frames, CNET_WIDTH), out.shape
    return out


# ------------------------------------------------------------------------------- RNet features


def rnet_inputs(fullpose_rotmats, betas, rh_verts778, lh_verts778, obj_points):
    """(N, 1890) float64: GRIP RNet's input for every row.

    fullpose_rotmats (N, 55, 3, 3) the CNet output's full SMPL-X local rotations; betas (10,);
    rh_verts778 / lh_verts778 (N, 778, 3) the MANO-ordered hand vertices; obj_points (N, P, 3).
    Row = cat[fullpose_rotmats[:, 1:55, :2, :] (324), betas (10), exp(−50·d_rh) (778),
    exp(−50·d_lh) (778)] with d = distance of each hand vertex to its nearest object point.
    """
    fullpose_rotmats = np.asarray(fullpose_rotmats, np.float64)
    n = fullpose_rotmats.shape[0]
    fullpose_rotmats = _check_shape("fullpose_rotmats", fullpose_rotmats, (n, N_JOINTS, 3, 3))
    betas = _check_shape("betas", betas, (N_BETAS,))
    rh_verts778 = _check_shape("rh_verts778", rh_verts778, (n, N_HAND_MANO, 3))
    lh_verts778 = _check_shape("lh_verts778", lh_verts778, (n, N_HAND_MANO, 3))
    obj_points = np.asarray(obj_points, np.float64)
    assert obj_points.ndim == 3 and obj_points.shape[1] > 0
    obj_points = _check_shape("obj_points", obj_points, (n, obj_points.shape[1], 3))

    rh_d = _per_frame_distances(rh_verts778, obj_points)
    lh_d = _per_frame_distances(lh_verts778, obj_points)
    out = np.concatenate([
        fullpose_rotmats[:, 1:55, :2, :].reshape(n, -1),
        np.broadcast_to(betas, (n, N_BETAS)),
        np.exp(-PROXIMITY_EXP * rh_d),
        np.exp(-PROXIMITY_EXP * lh_d),
    ], axis=1)
    assert out.shape == (n, RNET_WIDTH), out.shape
    return out


# ------------------------------------------------------------------------------- ANet features


def anet_window(t, n_frames):
    """ANet's window of frame t: index i (0 … 7) is frame clamp(t − 1 + i, 0, T − 1)."""
    return np.clip(np.arange(t - 1, t + 7), 0, n_frames - 1)


def cosine_similarity(a, b, eps=COSINE_EPS):
    """(…,) torch's documented ``cosine_similarity`` along the last axis:
    (a·b) / max(‖a‖·‖b‖, eps) — 0 where either vector is 0."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    dot = (a * b).sum(axis=-1)
    return dot / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), eps)


def anet_inputs(current_rotmats, noisy_rotmats, betas, rh_h, lh_h, rh_p, lh_p, obj_points,
                obj_transl, fps=30):
    """(T, 1162) float64: GRIP ANet's input for every frame t of a T-frame sequence.

    current_rotmats / noisy_rotmats (T, 55, 3, 3) SMPL-X local rotations (the arms' current
    estimate, and the noisy arms); betas (10,); rh_h / lh_h (T, 99, 3) the 99 sampled hand
    vertices of the "_h" body (current arms, mean hands); rh_p / lh_p (T, 99, 3) the same vertices
    of the noisy-arm body; obj_points (T, P, 3); obj_transl (T, 3) the object's translation.

    Row t uses the window w(i) = clamp(t − 1 + i, 0, T − 1), i = 0 … 7 (0 … 6 used). d_h / d_p
    are each hand vertex's distance to its nearest object point in the same frame; the "_h"
    distance velocity is taken over the whole sequence (``distance_velocity``) before windowing.
    Blocks in order: ``ANET_BLOCKS``.
    """
    current_rotmats = np.asarray(current_rotmats, np.float64)
    n_frames = current_rotmats.shape[0]
    assert n_frames >= 1
    current_rotmats = _check_shape("current_rotmats", current_rotmats, (n_frames, N_JOINTS, 3, 3))
    noisy_rotmats = _check_shape("noisy_rotmats", noisy_rotmats, (n_frames, N_JOINTS, 3, 3))
    betas = _check_shape("betas", betas, (N_BETAS,))
    hands = {name: _check_shape(name, value, (n_frames, N_HAND_SAMPLED, 3))
             for name, value in (("rh_h", rh_h), ("lh_h", lh_h), ("rh_p", rh_p), ("lh_p", lh_p))}
    obj_points = np.asarray(obj_points, np.float64)
    assert obj_points.ndim == 3 and obj_points.shape[1] > 0
    obj_points = _check_shape("obj_points", obj_points, (n_frames, obj_points.shape[1], 3))
    obj_transl = _check_shape("obj_transl", obj_transl, (n_frames, 3))

    # per-frame sensors over the whole sequence
    d = {name: _per_frame_distances(verts, obj_points) for name, verts in hands.items()}  # (T, 99)
    vel = {side: distance_velocity(d[side + "_h"], fps) for side in ("rh", "lh")}

    rows = []
    for t in range(n_frames):
        w = anet_window(t, n_frames)
        now = w[1]
        cur = current_rotmats[now][ANET_ARMS]  # (4, 3, 3)
        residuals = np.einsum("ijab,jcb->ijac", noisy_rotmats[w[2:7]][:, ANET_ARMS], cur)  # R_p @ R_curᵀ
        parts = [cur[:, :2, :].reshape(-1), residuals[:, :, :2, :].reshape(-1), betas]
        for side in ("rh", "lh"):
            parts.append(np.exp(-PROXIMITY_EXP * d[side + "_h"][now]))
        for side in ("rh", "lh"):
            parts.append(np.exp(-PROXIMITY_EXP * d[side + "_p"][w[2]]))
        for side in ("rh", "lh"):
            parts.append(vel[side][now])
        for side in ("rh", "lh"):
            parts.append((d[side + "_p"][w[2]] - d[side + "_h"][now]) * fps)
        for side in ("rh", "lh"):
            v_h, v_p = hands[side + "_h"], hands[side + "_p"]
            parts.append(cosine_similarity(v_p[w[2]] - v_h[now], v_h[now] - v_h[w[0]]))
        parts.append(((obj_transl[w[1:7]] - obj_transl[w[0:6]]) / OBJ_VEL_DIVISOR).reshape(-1))
        for (name, width), part in zip(ANET_BLOCKS, parts):
            assert part.shape == (width,), (name, part.shape, width)
        assert len(parts) == len(ANET_BLOCKS)
        rows.append(np.concatenate(parts))
    out = np.stack(rows)
    assert out.shape == (n_frames, ANET_WIDTH), out.shape
    return out


rot6d_row_to_matrix = reference_smplx.rot6d_row_to_matrix  # GOAL/GRIP's row 6D (§1.4)


def anet_apply(current_rotmats, pose_rows):
    """(T, 4, 3, 3) float64: the new arm rotations (SMPL-X joints 16–19) of every frame.

    current_rotmats (T, 55, 3, 3) as given to ``anet_inputs``; pose_rows (6·T, 24) ANet's
    ``pose`` output, row t·6 + k = frame t's window output k (k = 0 … 5), each 4 joints × row 6D
    (joint-major). Frame t keeps its own window's first output frame:
    R[t, j] = rot6d_row_to_matrix(pose_rows[6t, 6j:6j+6]) @ current_rotmats[t, 16 + j].
    """
    current_rotmats = np.asarray(current_rotmats, np.float64)
    n_frames = current_rotmats.shape[0]
    current_rotmats = _check_shape("current_rotmats", current_rotmats, (n_frames, N_JOINTS, 3, 3))
    pose_rows = _check_shape("pose_rows", pose_rows, (ANET_OUT_FRAMES * n_frames, 4 * 6))
    delta = rot6d_row_to_matrix(pose_rows[0::ANET_OUT_FRAMES].reshape(n_frames, 4, 6))
    out = delta @ current_rotmats[:, ANET_ARMS]
    assert out.shape == (n_frames, 4, 3, 3)
    return out


def block_slices(blocks):
    """{name: slice} of a feature layout (CNET_BLOCKS, RNET_BLOCKS or ANET_BLOCKS)."""
    out, start = {}, 0
    for name, width in blocks:
        out[name] = slice(start, start + width)
        start += width
    return out


# ------------------------------------------------------------------------- random test sequences


def rodrigues(aa):
    """(…, 3) axis-angle → (…, 3, 3) rotation matrices (plain Rodrigues, float64)."""
    aa = np.asarray(aa, np.float64)
    theta = np.linalg.norm(aa, axis=-1)[..., None, None]
    k = aa / np.maximum(np.linalg.norm(aa, axis=-1, keepdims=True), 1e-300)
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    K = np.stack([np.stack([zero, -kz, ky], -1),
                  np.stack([kz, zero, -kx], -1),
                  np.stack([-ky, kx, zero], -1)], -2)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + np.sin(theta) * K + (1.0 - np.cos(theta)) * (K @ K)


def random_cnet_sequence(n_frames, seed=0, n_points=2048, origin=(0.3, -0.2, 0.8)):
    """Keyword arguments of ``cnet_inputs`` for a plausible random sequence: a ~10 cm blob of
    ``n_points`` object points drifting slowly near ``origin`` (GRAB's z-up world, table
    height), two hands whose 99-point clouds stay 1–20 cm from it, random local and wrist
    rotations, random betas, and GRIP's half-ball basis (rh) and its x-mirror (lh, so that a
    left/right swap shows)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)
    origin = np.asarray(origin, np.float64)
    centre = origin + 0.004 * np.stack([t, np.sin(0.3 * t), 0.5 * t], axis=1)  # (T, 3)
    blob = rng.standard_normal((n_points, 3)) * np.array([0.03, 0.02, 0.025])
    obj_rot = rodrigues(rng.standard_normal(3) * 0.5 + 0.02 * t[:, None])  # (T, 3, 3)
    obj_points = np.einsum("fij,pj->fpi", obj_rot, blob) + centre[:, None, :]

    def hand(side):
        direction = np.array([side * 1.0, 0.3, 0.2])
        direction /= np.linalg.norm(direction)
        # hand centre 6–24 cm from the blob centre, approaching then leaving
        gap = 0.06 + 0.18 * (0.5 + 0.5 * np.cos(0.5 * t + rng.uniform(0, np.pi)))
        hand_centre = centre + gap[:, None] * direction
        cloud = rng.standard_normal((N_HAND_SAMPLED, 3)) * np.array([0.03, 0.01, 0.04])
        hand_rot = rodrigues(rng.standard_normal(3) + 0.05 * t[:, None] * rng.standard_normal(3))
        verts = np.einsum("fij,vj->fvi", hand_rot, cloud) + hand_centre[:, None, :]
        wrist_rot = rodrigues(rng.standard_normal(3) * 1.5 + 0.03 * t[:, None])
        middle1 = hand_centre + 0.01 * rng.standard_normal((n_frames, 3))
        return verts, wrist_rot, middle1

    rh_verts, rh_wrist_rot, rh_middle1 = hand(-1.0)
    lh_verts, lh_wrist_rot, lh_middle1 = hand(1.0)
    local_rotmats = rodrigues(rng.standard_normal((n_frames, N_JOINTS, 3)) * 0.6)
    basis_rh = bps_hemisphere(N_AMBIENT, 0.2, "-y")
    basis_lh = basis_rh * np.array([-1.0, 1.0, 1.0], np.float32)
    return dict(
        local_rotmats=local_rotmats,
        betas=rng.standard_normal(N_BETAS) * 1.5,
        rh_verts=rh_verts,
        lh_verts=lh_verts,
        obj_points=obj_points,
        rh_wrist_rot=rh_wrist_rot,
        lh_wrist_rot=lh_wrist_rot,
        rh_middle1=rh_middle1,
        lh_middle1=lh_middle1,
        basis_rh=basis_rh,
        basis_lh=basis_lh,
    )


def random_rnet_rows(n_rows, seed=0, n_points=2048, origin=(0.3, -0.2, 0.8)):
    """Keyword arguments of ``rnet_inputs``: random full poses, betas, two 778-vertex hands
    1–20 cm from a ~10 cm blob of object points per row."""
    rng = np.random.default_rng(seed)
    origin = np.asarray(origin, np.float64)
    centre = origin + 0.02 * rng.standard_normal((n_rows, 3))
    blob = rng.standard_normal((n_rows, n_points, 3)) * np.array([0.03, 0.02, 0.025])
    obj_points = blob + centre[:, None, :]

    def hand(side):
        direction = np.array([side * 1.0, 0.2, 0.3])
        direction /= np.linalg.norm(direction)
        gap = rng.uniform(0.06, 0.2, n_rows)
        cloud = rng.standard_normal((N_HAND_MANO, 3)) * np.array([0.03, 0.01, 0.04])
        rot = rodrigues(rng.standard_normal((n_rows, 3)))
        return np.einsum("nij,vj->nvi", rot, cloud) + (centre + gap[:, None] * direction)[:, None]

    return dict(
        fullpose_rotmats=rodrigues(rng.standard_normal((n_rows, N_JOINTS, 3)) * 0.6),
        betas=rng.standard_normal(N_BETAS) * 1.5,
        rh_verts778=hand(-1.0),
        lh_verts778=hand(1.0),
        obj_points=obj_points,
    )


def _float32_exact(value):
    """float64 holding float32-representable values (a float32 implementation then sees exactly
    the inputs the reference sees)."""
    return np.asarray(value, np.float32).astype(np.float64)


def random_anet_sequence(n_frames, seed=0, n_points=2048, origin=(0.3, -0.2, 0.8), still=None):
    """Keyword arguments of ``anet_inputs`` for a plausible random sequence, every value
    float32-representable: the object and the "_h" hands of ``random_cnet_sequence`` (so the
    vertices move, the hands 1–20 cm from the object), the current rotations its random local
    rotations, the noisy rotations those times a small random rotation (~2° per axis) at every
    joint, the noisy body's hand vertices the "_h" ones moved by a per-frame rigid shift of a few
    mm (σ 3 mm) plus per-vertex jitter (σ 0.5 mm), and the object's translation the mean of its
    points. ``still`` = {"rh": f, …}: that hand's "_h" vertices of frame f equal those of frame
    f − 1 (a still hand: the cosine feature's b vector is exactly 0 at row f)."""
    base = random_cnet_sequence(n_frames, seed=seed, n_points=n_points, origin=origin)
    rng = np.random.default_rng(seed + 1000)
    current = _float32_exact(base["local_rotmats"])
    noise = rodrigues(rng.standard_normal((n_frames, N_JOINTS, 3)) * 0.035)
    noisy = _float32_exact(current @ noise)
    hands = {}
    for side in ("rh", "lh"):
        v_h = _float32_exact(base[side + "_verts"])
        if still and side in still:
            f = still[side]
            assert 1 <= f < n_frames, still
            v_h[f] = v_h[f - 1]
        shift = rng.standard_normal((n_frames, 1, 3)) * 0.003
        jitter = rng.standard_normal((n_frames, N_HAND_SAMPLED, 3)) * 0.0005
        hands[side + "_h"] = v_h
        hands[side + "_p"] = _float32_exact(v_h + shift + jitter)
    obj_points = _float32_exact(base["obj_points"])
    return dict(
        current_rotmats=current,
        noisy_rotmats=noisy,
        betas=_float32_exact(base["betas"]),
        rh_h=hands["rh_h"],
        lh_h=hands["lh_h"],
        rh_p=hands["rh_p"],
        lh_p=hands["lh_p"],
        obj_points=obj_points,
        obj_transl=_float32_exact(obj_points.mean(axis=1)),
    )


def random_anet_pose_rows(n_frames, seed=0):
    """(6·T, 24) plausible ANet ``pose`` rows: per joint, the row 6D of a small residual
    rotation (~6°), scaled by a random factor in [0.5, 2] and with 2% noise (raw network output is
    not orthonormal); the rows 6t + 1 … 6t + 5 differ from row 6t."""
    rng = np.random.default_rng(seed)
    n = ANET_OUT_FRAMES * n_frames
    rot = rodrigues(rng.standard_normal((n, 4, 3)) * 0.1)
    d6 = rot[:, :, :2, :].reshape(n, 4, 6)
    d6 = d6 * rng.uniform(0.5, 2.0, (n, 4, 1)) + 0.02 * rng.standard_normal((n, 4, 6))
    return _float32_exact(d6.reshape(n, 24))
