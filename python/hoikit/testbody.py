"""Synthetic SMPL-X and MANO models in the official ``.npz`` key layouts (numpy only).

The figure is a mannequin: elliptic tubes with rounded caps along the 55-joint SMPL-X skeleton
(T-pose, metres, Y up, facing +Z, the subject's left at +X, about 1.7 m tall). Everything is
deterministic given ``seed``. These files exist so that loaders, the LBS core and benchmarks can be
tested without the licensed official models; they carry no real anatomy.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

UINT32_MAX = 4294967295

JOINT_NAMES = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "jaw", "left_eye_smplhf", "right_eye_smplhf",
    "left_index1", "left_index2", "left_index3", "left_middle1", "left_middle2", "left_middle3",
    "left_pinky1", "left_pinky2", "left_pinky3", "left_ring1", "left_ring2", "left_ring3",
    "left_thumb1", "left_thumb2", "left_thumb3",
    "right_index1", "right_index2", "right_index3", "right_middle1", "right_middle2",
    "right_middle3", "right_pinky1", "right_pinky2", "right_pinky3", "right_ring1",
    "right_ring2", "right_ring3", "right_thumb1", "right_thumb2", "right_thumb3",
]
PARENTS = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 15, 15, 15,
    20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35, 20, 37, 38,
    21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50, 21, 52, 53,
]
MANO_JOINT_NAMES = [
    "wrist", "index1", "index2", "index3", "middle1", "middle2", "middle3", "pinky1", "pinky2",
    "pinky3", "ring1", "ring2", "ring3", "thumb1", "thumb2", "thumb3",
]
MANO_PARENTS = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
NUM_JOINTS = 55
FULL_VERTICES = 10475
MANO_VERTICES = 778

# Left-hand finger layout relative to the wrist (palm down, fingers along +X, thumb forward +Z):
# (first-knuckle offset, bone lengths 1-2, 2-3, 3-tip, radius at knuckle 1).
_FINGERS = {
    "index": ((0.095, -0.004, 0.024), (0.036, 0.025, 0.022), 0.0095),
    "middle": ((0.098, -0.004, 0.004), (0.040, 0.028, 0.024), 0.0098),
    "pinky": ((0.084, -0.007, -0.033), (0.028, 0.020, 0.019), 0.0082),
    "ring": ((0.093, -0.005, -0.015), (0.036, 0.026, 0.022), 0.0092),
}
_FINGER_ORDER = ["index", "middle", "pinky", "ring", "thumb"]  # SMPL-X / MANO joint order


def _hand_joint(side: str, finger: str, k: int) -> int:
    """SMPL-X index of finger joint k (1..3) of a hand."""
    base = 25 if side == "left" else 40
    return base + 3 * _FINGER_ORDER.index(finger) + (k - 1)


def _thumb_points(side_sign: float) -> list[np.ndarray]:
    """Thumb joints 1..3 and tip, relative to the wrist, for the left hand mirrored by side_sign."""
    start = np.array([0.024, -0.016, 0.026])
    direction = np.array([1.0, -0.25, 0.85]) / np.linalg.norm([1.0, -0.25, 0.85])
    offsets = np.cumsum([0.0, 0.034, 0.030, 0.026])
    pts = [start + o * direction for o in offsets]
    return [p * np.array([side_sign, 1.0, 1.0]) for p in pts]


def _finger_points(finger: str, side_sign: float) -> list[np.ndarray]:
    """Finger joints 1..3 and tip relative to the wrist (mirrored for the right hand)."""
    if finger == "thumb":
        return _thumb_points(side_sign)
    knuckle, lengths, _ = _FINGERS[finger]
    pts = [np.array(knuckle)]
    droop = np.array([1.0, -0.06, 0.0]) / np.linalg.norm([1.0, -0.06, 0.0])
    for length in lengths:
        pts.append(pts[-1] + length * droop)
    return [p * np.array([side_sign, 1.0, 1.0]) for p in pts]


def design_joints() -> np.ndarray:
    """The designed T-pose joint locations (55, 3) in metres."""
    joints = np.zeros((NUM_JOINTS, 3))
    centre = {0: (0, 0.93, 0.0), 3: (0, 1.04, -0.01), 6: (0, 1.17, -0.005), 9: (0, 1.23, 0.0),
              12: (0, 1.46, -0.01), 15: (0, 1.56, 0.0), 22: (0, 1.53, 0.03)}
    left = {1: (0.085, 0.87, 0.0), 4: (0.10, 0.49, 0.01), 7: (0.105, 0.08, -0.03),
            10: (0.115, 0.025, 0.10), 13: (0.075, 1.39, 0.0), 16: (0.185, 1.41, -0.01),
            18: (0.44, 1.41, -0.02), 20: (0.69, 1.41, -0.01), 23: (0.032, 1.625, 0.088)}
    for j, p in centre.items():
        joints[j] = p
    for j, p in left.items():
        joints[j] = p
        joints[j + 1] = (-p[0], p[1], p[2])  # right twin follows its left joint in SMPL-X order
    for side, sign, wrist in (("left", 1.0, 20), ("right", -1.0, 21)):
        for finger in _FINGER_ORDER:
            pts = _finger_points(finger, sign)
            for k in range(1, 4):
                joints[_hand_joint(side, finger, k)] = joints[wrist] + pts[k - 1]
    return joints


# --------------------------------------------------------------------------------------------
# Mesh construction: chains of knots, each knot = (centre, weight dict, radius u, radius v, joint)


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


class _MeshBuilder:
    """Accumulates elliptic tube rings, their skinning weights and faces."""

    def __init__(self, num_joints: int, spacing: float, seg_scale: float):
        self.num_joints = num_joints
        self.spacing = spacing
        self.seg_scale = seg_scale
        self.verts, self.weights, self.centres, self.parts, self.faces = [], [], [], [], []
        self.count = 0
        self.joint_rings: dict[int, np.ndarray] = {}

    def _weight_vector(self, wdict) -> np.ndarray:
        w = np.zeros(self.num_joints)
        for j, x in wdict.items():
            w[j] = x
        return w

    def _add_ring(self, centre, frame, ru, rv, weights, part, segs) -> np.ndarray:
        u, v = frame
        theta = 2.0 * np.pi * np.arange(segs) / segs
        ring = centre + ru * np.cos(theta)[:, None] * u + rv * np.sin(theta)[:, None] * v
        return self._push(ring, weights, centre, part)

    def _push(self, points, weights, centre, part) -> np.ndarray:
        points = np.atleast_2d(points)
        n = len(points)
        self.verts.append(points)
        self.weights.append(np.tile(weights, (n, 1)))
        self.centres.append(np.tile(centre, (n, 1)))
        self.parts.extend([part] * n)
        ids = np.arange(self.count, self.count + n)
        self.count += n
        return ids

    def add_chain(self, knots, u_axis, segs, part, caps=(0.6, 0.6)):
        segs = max(6, int(round(segs * self.seg_scale)))
        samples = self._sample_chain(knots)
        rings = []
        for centre, tangent, ru, rv, w, joint in samples:
            frame = _frame(tangent, u_axis)
            ids = self._add_ring(centre, frame, ru, rv, w, part, segs)
            if joint is not None and joint not in self.joint_rings:
                self.joint_rings[joint] = ids
            rings.append(ids)
        start = self._cap(samples[0], -1.0, caps[0], u_axis, part, segs)
        end = self._cap(samples[-1], 1.0, caps[1], u_axis, part, segs)
        self._stitch(start[::-1] + rings + end)

    def _sample_chain(self, knots):
        """Rings along the polyline of knots: centre, tangent, radii, weights, joint-at-knot."""
        pos = [np.asarray(k[0], float) for k in knots]
        weights = [self._weight_vector(k[1]) for k in knots]
        out = []
        for i in range(len(knots) - 1):
            seg = pos[i + 1] - pos[i]
            n = max(1, int(np.ceil(np.linalg.norm(seg) / self.spacing)))
            for step in range(n):
                t = step / n
                s = _smoothstep(t)
                tangent = _knot_tangent(pos, i) if step == 0 else seg
                radii = (1 - t) * np.array(knots[i][2:4]) + t * np.array(knots[i + 1][2:4])
                w = (1 - s) * weights[i] + s * weights[i + 1]
                out.append((pos[i] + t * seg, tangent, radii[0], radii[1], w,
                            knots[i][4] if step == 0 else None))
        last = knots[-1]
        out.append((pos[-1], _knot_tangent(pos, len(pos) - 1), last[2], last[3], weights[-1],
                    last[4]))
        return out

    def _cap(self, sample, direction, depth_scale, u_axis, part, segs):
        """Rounded end: two shrinking rings and a pole, ordered outward from the tube end."""
        centre, tangent, ru, rv, w, _ = sample
        t = direction * tangent / np.linalg.norm(tangent)
        depth = depth_scale * min(ru, rv)
        frame = _frame(tangent, u_axis)
        rings = []
        for phi in (np.pi / 6, np.pi / 3):
            c = centre + t * depth * np.sin(phi)
            rings.append(self._add_ring(c, frame, ru * np.cos(phi), rv * np.cos(phi), w, part, segs))
        rings.append(self._push(centre + t * depth, w, centre, part))
        return rings

    def _stitch(self, rings):
        """Faces between consecutive rings; single-vertex rings become triangle fans."""
        for a, b in zip(rings[:-1], rings[1:]):
            if len(a) == 1:
                k = np.arange(len(b))
                self.faces.append(np.stack([np.full_like(k, a[0]), b[(k + 1) % len(b)], b[k]], 1))
            elif len(b) == 1:
                k = np.arange(len(a))
                self.faces.append(np.stack([np.full_like(k, b[0]), a[k], a[(k + 1) % len(a)]], 1))
            else:
                k = np.arange(len(a))
                k1 = (k + 1) % len(a)
                self.faces.append(np.stack([a[k], a[k1], b[k1]], 1))
                self.faces.append(np.stack([a[k], b[k1], b[k]], 1))

    def add_band(self, count, centre, ru, rv, height, weights, part):
        """A closed zig-zag ribbon of exactly ``count`` vertices (pads to an exact vertex count)."""
        theta = 2.0 * np.pi * np.arange(count) / count
        dy = np.where(np.arange(count) % 2 == 0, height / 2, -height / 2)
        pts = np.stack([centre[0] + ru * np.cos(theta), centre[1] + dy,
                        centre[2] + rv * np.sin(theta)], 1)
        ids = self._push(pts, self._weight_vector(weights), np.asarray(centre, float), part)
        i = np.arange(count - 2)
        tri = np.stack([ids[i], ids[i + 1], ids[i + 2]], 1)
        tri[0::2] = tri[0::2][:, [1, 0, 2]]  # consistent outward winding along the strip
        self.faces.append(tri)

    def arrays(self):
        weights = np.concatenate(self.weights)
        weights /= weights.sum(1, keepdims=True)
        return (np.concatenate(self.verts), np.concatenate(self.faces), weights,
                np.concatenate(self.centres), np.array(self.parts))


def _knot_tangent(pos, i):
    prev = pos[i] - pos[i - 1] if i > 0 else None
    nxt = pos[i + 1] - pos[i] if i + 1 < len(pos) else None
    parts = [d / np.linalg.norm(d) for d in (prev, nxt) if d is not None]
    return sum(parts)


def _frame(tangent, u_axis):
    t = tangent / np.linalg.norm(tangent)
    u = np.asarray(u_axis, float) - np.dot(u_axis, t) * t
    u /= np.linalg.norm(u)
    return u, np.cross(t, u)


# --------------------------------------------------------------------------------------------
# Body parts


def _blend(a, b):
    return {a: 0.5, b: 0.5}


def _add_torso(mb, J):
    knots = [
        ((0, 0.80, 0.0), {0: 1}, 0.135, 0.10, None),
        (J[0], {0: 1}, 0.155, 0.11, 0),
        (J[3], _blend(0, 3), 0.135, 0.095, 3),
        (J[6], _blend(3, 6), 0.15, 0.10, 6),
        (J[9], _blend(6, 9), 0.16, 0.105, 9),
        ((0, 1.35, 0.0), {9: 1}, 0.165, 0.10, None),
        ((0, 1.41, -0.005), {9: 1}, 0.10, 0.07, None),
        (J[12], _blend(9, 12), 0.055, 0.055, 12),
        ((0, 1.51, -0.005), {12: 1}, 0.05, 0.055, None),
        (J[15], _blend(12, 15), 0.08, 0.09, 15),
        ((0, 1.615, 0.01), {15: 1}, 0.09, 0.10, None),
        ((0, 1.645, 0.01), {15: 1}, 0.085, 0.095, None),
    ]
    mb.add_chain(knots, (1, 0, 0), 24, "torso", caps=(0.45, 0.95))
    jaw = [(J[22], _blend(15, 22), 0.045, 0.03, 22), ((0, 1.50, 0.058), {22: 1}, 0.036, 0.026, None)]
    mb.add_chain(jaw, (1, 0, 0), 10, "jaw", caps=(0.5, 0.8))
    for eye in (23, 24):
        c = J[eye]
        dz = np.array([0, 0, 0.006])
        eye_knots = [(c - dz, {eye: 1}, 0.014, 0.014, None), (c, {eye: 1}, 0.014, 0.014, eye),
                     (c + dz, {eye: 1}, 0.014, 0.014, None)]
        mb.add_chain(eye_knots, (1, 0, 0), 8, "eye", caps=(1.0, 1.0))


def _add_leg(mb, J, side):
    hip, knee, ankle, foot = (1, 4, 7, 10) if side == "left" else (2, 5, 8, 11)
    s = 1.0 if side == "left" else -1.0
    leg = [
        (J[hip], _blend(0, hip), 0.085, 0.085, hip),
        ((s * 0.093, 0.68, 0.005), {hip: 1}, 0.07, 0.072, None),
        (J[knee], _blend(hip, knee), 0.05, 0.052, knee),
        ((s * 0.103, 0.30, 0.0), {knee: 1}, 0.05, 0.055, None),
        (J[ankle], _blend(knee, ankle), 0.035, 0.035, ankle),
        ((s * 0.105, 0.05, -0.03), {ankle: 1}, 0.034, 0.034, None),
    ]
    mb.add_chain(leg, (1, 0, 0), 16, "leg_" + side, caps=(0.5, 0.5))
    foot_knots = [
        ((s * 0.105, 0.04, -0.075), {ankle: 1}, 0.035, 0.03, None),
        ((s * 0.108, 0.035, 0.02), {ankle: 1}, 0.042, 0.035, None),
        (J[foot], _blend(ankle, foot), 0.045, 0.022, foot),
        ((s * 0.118, 0.02, 0.17), {foot: 1}, 0.04, 0.016, None),
    ]
    mb.add_chain(foot_knots, (1, 0, 0), 12, "foot_" + side, caps=(0.9, 0.8))


def _add_arm(mb, J, side):
    collar, shoulder, elbow, wrist = (13, 16, 18, 20) if side == "left" else (14, 17, 19, 21)
    s = 1.0 if side == "left" else -1.0
    arm = [
        (J[collar], _blend(9, collar), 0.05, 0.05, collar),
        (J[shoulder], _blend(collar, shoulder), 0.055, 0.055, shoulder),
        ((s * 0.31, 1.41, -0.015), {shoulder: 1}, 0.045, 0.045, None),
        (J[elbow], _blend(shoulder, elbow), 0.038, 0.038, elbow),
        ((s * 0.56, 1.41, -0.015), {elbow: 1}, 0.036, 0.032, None),
        (J[wrist], _blend(elbow, wrist), 0.028, 0.022, wrist),
        ((s * 0.705, 1.41, -0.01), {wrist: 1}, 0.028, 0.022, None),
    ]
    mb.add_chain(arm, (0, 0, 1), 14, "arm_" + side, caps=(0.5, 0.3))


def _add_hand(mb, J, side, wrist_blend=None):
    """Palm and five fingers; ``wrist_blend`` lets the palm root share weight with the forearm."""
    wrist = 20 if side == "left" else 21
    s = 1.0 if side == "left" else -1.0
    w0 = J[wrist]
    palm = [
        (w0 + (s * 0.005, 0, 0), wrist_blend or {wrist: 1}, 0.034, 0.014, None),
        (w0 + (s * 0.05, -0.004, 0.0), {wrist: 1}, 0.045, 0.016, None),
        (w0 + (s * 0.088, -0.005, -0.004), {wrist: 1}, 0.044, 0.012, None),
    ]
    mb.add_chain(palm, (0, 0, 1), 12, "palm_" + side, caps=(0.5, 0.6))
    for finger in _FINGER_ORDER:
        pts = [w0 + p for p in _finger_points(finger, s)]
        r0 = 0.012 if finger == "thumb" else _FINGERS[finger][2]
        ids = [_hand_joint(side, finger, k) for k in (1, 2, 3)]
        knots = []
        for k in range(3):
            parent = wrist if k == 0 else ids[k - 1]
            knots.append((pts[k], _blend(parent, ids[k]), r0 * (1 - 0.12 * k), r0 * (0.9 - 0.1 * k),
                          ids[k]))
            mid = 0.5 * (pts[k] + pts[k + 1])
            knots.append((mid, {ids[k]: 1}, r0 * (0.94 - 0.12 * k), r0 * (0.85 - 0.1 * k), None))
        knots.append((pts[3], {ids[2]: 1}, r0 * 0.66, r0 * 0.58, None))
        mb.add_chain(knots, (0, 0, 1), 8, f"{finger}_{side}", caps=(0.6, 0.9))


def _build_body_mesh(joints, spacing, seg_scale, band):
    mb = _MeshBuilder(NUM_JOINTS, spacing, seg_scale)
    _add_torso(mb, joints)
    for side in ("left", "right"):
        _add_leg(mb, joints, side)
        _add_arm(mb, joints, side)
        _add_hand(mb, joints, side)
    if band:
        mb.add_band(band, (0.0, 0.985, -0.003), 0.149, 0.106, 0.03, {0: 0.7, 3: 0.3}, "belt")
    return mb


def _body_mesh(size):
    """Mesh for ``size``: "small" (a few thousand vertices) or "full" (exactly 10,475)."""
    joints = design_joints()
    if size == "small":
        return _build_body_mesh(joints, 0.03, 0.8, 48)
    if size != "full":
        raise ValueError(f"size must be 'small' or 'full', not {size!r}")
    for spacing in np.arange(0.0105, 0.03, 0.0005):
        base = _build_body_mesh(joints, spacing, 1.6, 0).count
        if base <= FULL_VERTICES - 64:
            return _build_body_mesh(joints, spacing, 1.6, FULL_VERTICES - base)
    raise AssertionError("no spacing reaches the full vertex count")


# --------------------------------------------------------------------------------------------
# Blend shapes, correctives, regressor, hand PCA


def _rbf_fields(verts, rng, count, sigma, amplitude, mask=None):
    """``count`` smooth random displacement fields (V, 3, count): sums of Gaussian bumps."""
    out = np.zeros((len(verts), 3, count))
    pool = np.arange(len(verts)) if mask is None else np.flatnonzero(mask > 0.5)
    for c in range(count):
        for centre in verts[rng.choice(pool, 3)]:
            bump = np.exp(-np.sum((verts - centre) ** 2, 1) / (2 * sigma ** 2))
            out[:, :, c] += bump[:, None] * rng.normal(0, amplitude, 3)
    if mask is not None:
        out *= mask[:, None, None]
    return out


def _designed_shape_dirs(verts, centres, parts):
    """Ten interpretable directions: height, girth, arm/leg/torso length, shoulders, belly, hips."""
    x, y, z = verts.T
    dirs = np.zeros((len(verts), 3, 8))
    dirs[:, :, 0] = 0.045 * verts                                   # overall scale about ground
    dirs[:, :, 1] = 0.12 * (verts - centres)                        # girth about the bone axis
    is_arm = np.array([p.split("_")[0] in ("arm", "palm", *_FINGER_ORDER) for p in parts], float)
    dirs[:, 0, 2] = is_arm * np.sign(x) * 0.03 * _smoothstep((np.abs(x) - 0.185) / 0.505)
    is_leg = np.array([p.startswith(("leg", "foot")) for p in parts], float)
    dirs[:, 1, 3] = -is_leg * 0.04 * _smoothstep((0.87 - y) / 0.79)
    dirs[:, 1, 4] = 0.04 * _smoothstep((y - 1.04) / 0.26)           # torso length
    dirs[:, 0, 5] = np.sign(x) * 0.025 * _smoothstep((np.abs(x) - 0.03) / 0.155) \
        * _smoothstep((y - 1.2) / 0.1)                               # shoulder width
    front = np.clip((z - centres[:, 2]) / 0.1, 0, None) ** 2
    dirs[:, 2, 6] = (parts == "torso") * 0.03 * front * np.exp(-(y - 1.08) ** 2 / 0.0098)
    dirs[:, 0, 7] = 0.02 * np.tanh(x / 0.05) * np.exp(-(y - 0.9) ** 2 / 0.0128)  # hip width
    return dirs


def _shape_dirs(verts, centres, parts, seed, layout):
    """shapedirs in the v1.0 (V,3,20) or v1.1 (V,3,400) layout; shared leading components."""
    rng = _rng(seed, 1)
    designed = _designed_shape_dirs(verts, centres, parts)
    random_shape = _rbf_fields(verts, rng, 2, 0.15, 0.01)
    head = _smoothstep((verts[:, 1] - 1.47) / 0.05)
    expr = _rbf_fields(verts, rng, 10, 0.03, 0.005, mask=head)
    shape10 = np.concatenate([designed, random_shape], 2)
    if layout == "v1.0":
        return np.concatenate([shape10, expr], 2)
    if layout != "v1.1":
        raise ValueError(f"layout must be 'v1.0' or 'v1.1', not {layout!r}")
    rng = _rng(seed, 2)  # its own stream: the v1.0 arrays stay identical
    more_shape = _rbf_fields(verts, rng, 290, 0.2, 0.002)
    more_expr = _rbf_fields(verts, rng, 90, 0.03, 0.001, mask=head)
    return np.concatenate([shape10, more_shape, expr, more_expr], 2)


def _pose_dirs(verts, joints, parents, rng, scale=0.0025):
    """Correctives (V,3,9(J-1)): a random 3x9 response per joint, fading with distance to it.

    A faint body-wide tail keeps every entry non-zero, as in the official (dense) files, so that
    benchmarks cannot profit from sparsity real models do not have.
    """
    num = len(joints)
    out = np.zeros((len(verts), 3, num - 1, 9))
    for j in range(1, num):
        bone = np.linalg.norm(joints[j] - joints[parents[j]])
        sigma = np.clip(0.5 * bone, 0.01, 0.08)
        dist2 = np.sum((verts - joints[j]) ** 2, 1)
        fade = np.exp(-dist2 / (2 * sigma ** 2)) + 0.02 * np.exp(-dist2 / (2 * 0.4 ** 2))
        out[:, :, j - 1, :] = fade[:, None, None] * rng.normal(0, scale, (3, 9))
    return out.reshape(len(verts), 3, 9 * (num - 1))


def _regressor(joint_rings, num_joints, num_verts, rng):
    """Rows are convex combinations of the ring of vertices placed around each joint."""
    reg = np.zeros((num_joints, num_verts))
    for j in range(num_joints):
        ids = joint_rings[j]
        w = 1.0 + 0.4 * rng.random(len(ids))
        reg[j, ids] = w / w.sum()
    return reg


def _hand_pca(rng, curl_sign):
    """A random orthonormal basis (rows) and a slightly curled, non-zero mean hand pose."""
    q, r = np.linalg.qr(rng.normal(size=(45, 45)))
    components = (q * np.sign(np.diag(r))).T
    mean = rng.normal(0, 0.05, (15, 3))
    mean[:, 2] += curl_sign * 0.2
    return components, mean.reshape(45)


def _kintree(parents):
    parents = np.asarray(parents, np.int64)
    return np.stack([np.where(parents < 0, UINT32_MAX, parents), np.arange(len(parents))])


def _uv(verts):
    """Cylindrical texture coordinates (only an ignored extra)."""
    return np.stack([(np.arctan2(verts[:, 0], verts[:, 2]) / (2 * np.pi)) % 1.0,
                     verts[:, 1] / 1.8], 1)


def _rng(seed, stream):
    """Independent deterministic streams, so one array's options never change another array."""
    return np.random.default_rng([seed, stream])


def build_test_body(seed=0, size="small", layout="v1.0") -> dict:
    """The SMPL-X arrays (float64, int64) of the synthetic body, keyed as in the official files."""
    rng = _rng(seed, 0)
    mb = _body_mesh(size)
    verts, faces, weights, centres, parts = mb.arrays()
    joints = design_joints()
    arrays = {
        "v_template": verts,
        "f": faces,
        "shapedirs": _shape_dirs(verts, centres, parts, seed, layout),
        "posedirs": _pose_dirs(verts, joints, PARENTS, rng),
        "J_regressor": _regressor(mb.joint_rings, NUM_JOINTS, len(verts), rng),
        "weights": weights,
        "kintree_table": _kintree(PARENTS),
    }
    for side, curl in (("l", -1.0), ("r", 1.0)):
        arrays["hands_components" + side], arrays["hands_mean" + side] = _hand_pca(rng, curl)
    arrays.update({
        "joint2num": np.array({n: i for i, n in enumerate(JOINT_NAMES)}, dtype=object),
        "part2num": np.array({p: i for i, p in enumerate(sorted(set(parts)))}, dtype=object),
        "vt": _uv(verts),
        "ft": faces.copy(),
        "lmk_faces_idx": rng.integers(0, len(faces), 51),
        "lmk_bary_coords": rng.dirichlet(np.ones(3), 51),
    })
    return arrays


# --------------------------------------------------------------------------------------------
# MANO


def _mano_mesh(side):
    """One hand (wrist at the origin) plus a short forearm stub, padded to 778 vertices."""
    joints = design_joints()
    wrist = 20 if side == "left" else 21
    s = 1.0 if side == "left" else -1.0
    joints = joints - joints[wrist]
    for scale in (0.7, 0.65, 0.6, 0.55, 0.5):
        mb = _MeshBuilder(NUM_JOINTS, 0.03, scale)
        stub = [((-s * 0.04, 0, -0.002), {wrist: 1}, 0.03, 0.022, None),
                ((0.0, 0.0, 0.0), {wrist: 1}, 0.028, 0.021, wrist)]
        mb.add_chain(stub, (0, 0, 1), 14, "forearm", caps=(0.3, 0.3))
        _add_hand(mb, joints, side)
        if mb.count <= MANO_VERTICES - 16:
            mb.add_band(MANO_VERTICES - mb.count, (-s * 0.02, 0.0, -0.002), 0.027, 0.019, 0.01,
                        {wrist: 1}, "band")
            return mb, joints
    raise AssertionError("hand mesh too fine for the MANO vertex count")


def _mano_joint_ids(side):
    wrist = 20 if side == "left" else 21
    return [wrist] + [_hand_joint(side, f, k) for f in _FINGER_ORDER for k in (1, 2, 3)]


def build_test_mano(side="right", seed=0) -> dict:
    """MANO arrays (float64, int64) of a synthetic hand, keyed as a converted MANO_*.pkl."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', not {side!r}")
    rng = _rng(seed, 3)
    mb, joints55 = _mano_mesh(side)
    ids = _mano_joint_ids(side)
    verts, faces, weights55, centres, parts = mb.arrays()
    weights = weights55[:, ids]
    joints = joints55[ids]
    rings = {m: mb.joint_rings[j] for m, j in enumerate(ids)}
    shapedirs = np.concatenate([0.05 * verts[:, :, None], 0.15 * (verts - centres)[:, :, None],
                                _rbf_fields(verts, rng, 8, 0.03, 0.002)], 2)
    reg = _regressor(rings, 16, len(verts), rng)
    components, mean = _hand_pca(rng, 1.0 if side == "right" else -1.0)
    return {
        "v_template": verts,
        "f": faces,
        "shapedirs": shapedirs,
        "posedirs": _pose_dirs(verts, joints, MANO_PARENTS, rng, scale=0.001),
        "J_regressor": reg,
        "weights": weights,
        "kintree_table": _kintree(MANO_PARENTS),
        "hands_components": components,
        "hands_mean": mean,
        "hands_coeffs": rng.normal(0, 1, (20, 45)),
        "J": reg @ verts,
        "bs_style": np.array("lbs"),
        "bs_type": np.array("lrotmin"),
    }


# --------------------------------------------------------------------------------------------
# Writing with dtype / layout variants

_FLOAT_KEYS = {"v_template", "shapedirs", "posedirs", "J_regressor", "weights",
               "hands_componentsl", "hands_componentsr", "hands_meanl", "hands_meanr",
               "hands_components", "hands_mean"}


def _convert(arrays, float_dtype, face_dtype, kintree_dtype, kintree_root, fortran):
    out = dict(arrays)
    for key in _FLOAT_KEYS & out.keys():
        out[key] = out[key].astype(float_dtype)
    out["f"] = out["f"].astype(face_dtype)
    kt = out["kintree_table"].copy()
    if kintree_root == "-1":
        kt[0, 0] = -1
    elif kintree_root != "uint32max":
        raise ValueError(f"kintree_root must be 'uint32max' or '-1', not {kintree_root!r}")
    if (kintree_dtype == "uint32" and kt[0, 0] < 0) or (kintree_dtype == "int32" and kt[0, 0] > 0):
        raise ValueError(f"a {kintree_dtype} kintree_table cannot hold root {kintree_root}")
    out["kintree_table"] = kt.astype(kintree_dtype)
    if fortran:  # files converted from chumpy/pickles often hold column-major arrays
        out = {k: np.asfortranarray(v) if v.ndim >= 2 else v for k, v in out.items()}
    return out


def _save(path, arrays, compressed):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:  # a file handle keeps numpy from appending ".npz"
        (np.savez_compressed if compressed else np.savez)(fh, **arrays)
    return path


def write_test_body(path, seed=0, size="small", *, layout="v1.0", float_dtype="float64",
                    face_dtype="int32", kintree_dtype="int64", kintree_root="uint32max",
                    compressed=False, fortran=False, extras=True) -> Path:
    """Write the synthetic body as an SMPL-X ``.npz`` (official key layout) and return its path.

    ``layout`` "v1.0": shapedirs (V,3,20) = 10 shape + 10 expression; "v1.1": (V,3,400) = 300 + 100,
    whose first 10 shape and first 10 expression directions equal the v1.0 ones.
    ``float_dtype``, ``face_dtype``, ``kintree_dtype``/``kintree_root`` ("uint32max" or "-1"),
    ``compressed`` (deflate), ``fortran`` (column-major arrays) and ``extras`` (ignored keys such
    as ``joint2num`` object arrays, ``vt``/``ft``) select file variants for loader tests.
    """
    arrays = build_test_body(seed, size, layout)
    if not extras:
        arrays = {k: v for k, v in arrays.items() if k in _FLOAT_KEYS | {"f", "kintree_table"}}
    arrays = _convert(arrays, float_dtype, face_dtype, kintree_dtype, kintree_root, fortran)
    return _save(path, arrays, compressed)


def write_test_mano(path, side="right", seed=0, *, float_dtype="float64", face_dtype="int32",
                    kintree_dtype="int64", kintree_root="uint32max", compressed=False,
                    fortran=False, extras=True) -> Path:
    """Write a synthetic MANO hand (778 vertices, 16 joints) as ``.npz``; options as above."""
    arrays = build_test_mano(side, seed)
    if not extras:
        arrays = {k: v for k, v in arrays.items() if k in _FLOAT_KEYS | {"f", "kintree_table"}}
    arrays = _convert(arrays, float_dtype, face_dtype, kintree_dtype, kintree_root, fortran)
    return _save(path, arrays, compressed)
