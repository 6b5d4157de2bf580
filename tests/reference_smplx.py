"""Independent float64 numpy implementation of the smplx / MANO forward pass.

Written from the published description (the SMPL-X/MANO papers and the documented model-file
layout: LBS with pose correctives, PCA hands), not from the official code. It reads the ``.npz``
itself and never uses hoikit, so that the tests compare two independent implementations.
"""
from __future__ import annotations

import numpy as np

MANO_JOINTS = 16


# ----------------------------------------------------------------------------------- rotations


def _skew(k):
    zero = np.zeros(k.shape[:-1])
    x, y, z = k[..., 0], k[..., 1], k[..., 2]
    return np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(k.shape[:-1] + (3, 3))


def batch_rodrigues(aa):
    """smplx semantics: theta = |r + 1e-8| (1e-8 added to each component), k = r / theta,
    R = I + sin K + (1 - cos) K²."""
    aa = np.asarray(aa, np.float64)
    angle = np.linalg.norm(aa + 1e-8, axis=-1, keepdims=True)
    k = _skew(aa / angle)
    s, c = np.sin(angle)[..., None], np.cos(angle)[..., None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _normalize(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _gram_schmidt(a1, a2):
    b1 = _normalize(a1)
    b2 = _normalize(a2 - np.sum(b1 * a2, -1, keepdims=True) * b1)
    return b1, b2, np.cross(b1, b2)


def rot6d_row_to_matrix(d6):
    """pytorch3d / GOAL / GRIP: the 6 numbers are the first two ROWS; R = rows [b1; b2; b3]."""
    d6 = np.asarray(d6, np.float64)
    return np.stack(_gram_schmidt(d6[..., 0:3], d6[..., 3:6]), -2)


def rot6d_col_to_matrix(d6):
    """GrabNet: a 3x2 matrix [[a,b],[c,d],[e,f]] holding the first two COLUMNS; R = [b1 b2 b3]."""
    d6 = np.asarray(d6, np.float64)
    m = d6.reshape(d6.shape[:-1] + (3, 2))
    return np.stack(_gram_schmidt(m[..., 0], m[..., 1]), -1)


def matrix_to_rot6d_row(R):
    R = np.asarray(R, np.float64)
    return R[..., :2, :].reshape(R.shape[:-2] + (6,))


def matrix_to_rot6d_col(R):
    R = np.asarray(R, np.float64)
    return R[..., :, :2].reshape(R.shape[:-2] + (6,))


def pose_features(R):
    """(N,J,3,3) -> (N, 9(J-1)): (R_j - I) flattened row-major for joints 1..J-1."""
    R = np.asarray(R, np.float64)
    return (R[:, 1:] - np.eye(3)).reshape(R.shape[0], -1)


# ----------------------------------------------------------------------------------- the model


class ReferenceModel:
    """An SMPL-X or MANO model read straight from its ``.npz`` (official key layout)."""

    def __init__(self, path, v_template=None):
        with np.load(path, allow_pickle=False) as data:  # object extras are never touched
            arr = {k: data[k] for k in data.files if k != "joint2num" and k != "part2num"}
        self.v_template = np.asarray(arr["v_template"] if v_template is None else v_template,
                                     np.float64)
        self.faces = arr["f"].astype(np.int64)
        self.j_regressor = arr["J_regressor"].astype(np.float64)
        self.weights = arr["weights"].astype(np.float64)
        parents = arr["kintree_table"][0].astype(np.int64)
        parents[0] = -1  # the file stores uint32 max (or -1) for the root
        self.parents = parents
        self.kind = "mano" if len(parents) == MANO_JOINTS else "smplx"
        self._split_shapedirs(arr["shapedirs"].astype(np.float64))
        posedirs = arr["posedirs"].astype(np.float64)
        self.posedirs = posedirs.reshape(-1, posedirs.shape[-1]).T  # (P, V*3) as smplx stores it
        self._read_hands(arr)

    def _split_shapedirs(self, dirs):
        n = dirs.shape[-1]
        if self.kind == "mano":
            num_betas = n
        elif n == 400:
            num_betas = 300  # v1.1: 300 shape + 100 expression
        else:
            num_betas = n // 2  # v1.0: 10 + 10
        self.shapedirs, self.exprdirs = dirs[:, :, :num_betas], dirs[:, :, num_betas:]

    def _read_hands(self, arr):
        if self.kind == "mano":
            self.hand_components = {"hand": arr["hands_components"].astype(np.float64)}
            self.hand_mean = {"hand": arr["hands_mean"].astype(np.float64)}
        else:
            self.hand_components = {s: arr["hands_components" + s[0]].astype(np.float64)
                                    for s in ("left", "right")}
            self.hand_mean = {s: arr["hands_mean" + s[0]].astype(np.float64)
                              for s in ("left", "right")}

    @property
    def num_joints(self):
        return len(self.parents)

    # -------------------------------------------------------------------- shape

    @staticmethod
    def _coeffs(values, n, dirs_count):
        """(N, dirs_count) coefficients; missing trailing components are zero."""
        out = np.zeros((n, dirs_count))
        if values is not None:
            values = np.atleast_2d(np.asarray(values, np.float64))
            out[:, : values.shape[1]] = values
        return out

    def shaped_vertices(self, betas=None, expression=None, n=1):
        b = self._coeffs(betas, n, self.shapedirs.shape[-1])
        e = self._coeffs(expression, n, self.exprdirs.shape[-1])
        offsets = np.einsum("nl,vcl->nvc", b, self.shapedirs)
        if self.exprdirs.shape[-1]:
            offsets += np.einsum("nl,vcl->nvc", e, self.exprdirs)
        return self.v_template[None] + offsets

    def joints_rest(self, betas=None, n=1):
        return self.j_regressor @ self.shaped_vertices(betas, None, n)

    # -------------------------------------------------------------------- LBS

    def _kinematic_chain(self, R, J):
        """World transforms G (N,J,4,4) from local rotations and rest joints."""
        n, nj = R.shape[:2]
        rel = J.copy()
        rel[:, 1:] -= J[:, self.parents[1:]]
        T = np.zeros((n, nj, 4, 4))
        T[:, :, :3, :3] = R
        T[:, :, :3, 3] = rel
        T[:, :, 3, 3] = 1.0
        G = np.empty_like(T)
        G[:, 0] = T[:, 0]
        for j in range(1, nj):
            G[:, j] = G[:, self.parents[j]] @ T[:, j]
        return G

    def forward_rotmats(self, R, betas=None, expression=None, transl=None, correctives=True):
        """Rotation matrices (N,J,3,3) -> vertices (N,V,3), posed joints (N,J,3)."""
        R = np.asarray(R, np.float64)
        n = R.shape[0]
        v_shaped = self.shaped_vertices(betas, expression, n)
        J = self.j_regressor @ v_shaped
        v_posed = v_shaped
        if correctives:
            v_posed = v_shaped + (pose_features(R) @ self.posedirs).reshape(v_shaped.shape)
        G = self._kinematic_chain(R, J)
        A = G.copy()
        A[:, :, :3, 3] -= np.einsum("njab,njb->nja", G[:, :, :3, :3], J)
        T = (self.weights @ A.reshape(n, -1, 16)).reshape(n, -1, 4, 4)
        verts = np.einsum("nvab,nvb->nva", T[:, :, :3, :3], v_posed) + T[:, :, :3, 3]
        joints = G[:, :, :3, 3].copy()
        if transl is not None:
            t = np.broadcast_to(np.asarray(transl, np.float64), (n, 3))[:, None]
            verts, joints = verts + t, joints + t
        return verts, joints

    def forward(self, pose, rot="aa", **kwargs):
        return self.forward_rotmats(to_matrices(pose, rot), **kwargs)

    # -------------------------------------------------------------------- full pose

    def _hand(self, side, pose, n, use_pca, k, flat_hand_mean):
        width = k if use_pca else 45
        coeffs = self._coeffs(pose, n, width)
        aa = coeffs @ self.hand_components[side][:k] if use_pca else coeffs
        return aa if flat_hand_mean else aa + self.hand_mean[side]

    def full_pose_smplx(self, global_orient, body_pose, jaw_pose=None, leye_pose=None,
                        reye_pose=None, left_hand_pose=None, right_hand_pose=None, use_pca=True,
                        num_pca_comps=6, flat_hand_mean=False):
        """smplx ``SMPLX.forward`` assembly: parts in joint order, + pose_mean (hand means)."""
        n = np.atleast_2d(global_orient).shape[0]
        parts = [self._coeffs(global_orient, n, 3), self._coeffs(body_pose, n, 63),
                 self._coeffs(jaw_pose, n, 3), self._coeffs(leye_pose, n, 3),
                 self._coeffs(reye_pose, n, 3),
                 self._hand("left", left_hand_pose, n, use_pca, num_pca_comps, flat_hand_mean),
                 self._hand("right", right_hand_pose, n, use_pca, num_pca_comps, flat_hand_mean)]
        return np.concatenate(parts, 1).reshape(n, -1, 3)

    def full_pose_mano(self, global_orient, hand_pose, use_pca=True, num_pca_comps=6,
                       flat_hand_mean=False):
        """MANO layer assembly; ``num_pca_comps == 45`` switches PCA off as the MANO layer does."""
        n = np.atleast_2d(global_orient).shape[0]
        use_pca = use_pca and num_pca_comps != 45
        hand = self._hand("hand", hand_pose, n, use_pca, num_pca_comps, flat_hand_mean)
        return np.concatenate([self._coeffs(global_orient, n, 3), hand], 1).reshape(n, -1, 3)


def to_matrices(pose, rot):
    """Any supported rotation form -> (..., 3, 3) float64."""
    pose = np.asarray(pose, np.float64)
    if rot == "aa":
        return batch_rodrigues(pose)
    if rot == "matrix":
        return pose
    if rot == "6d_row":
        return rot6d_row_to_matrix(pose)
    if rot == "6d_col":
        return rot6d_col_to_matrix(pose)
    raise ValueError(rot)
