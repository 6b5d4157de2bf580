"""Rotation conversions (computed in Rust). Any leading shape is kept.

Axis-angle follows smplx ``batch_rodrigues``; ``"row"`` 6D is pytorch3d's (GOAL, GRIP), ``"col"``
6D is GrabNet's (official-models.md §1.4). Quaternions are (w, x, y, z).
"""
from __future__ import annotations

import numpy as np

from . import _native


def _apply(fn, a, width_in, shape_out, *extra):
    a = np.ascontiguousarray(a, dtype=np.float32)
    lead = a.shape[: a.ndim - len(width_in)]
    if a.shape[a.ndim - len(width_in):] != tuple(width_in):
        raise ValueError(f"expected trailing shape {tuple(width_in)}, got {a.shape}")
    return fn(a.reshape(-1), *extra).reshape(*lead, *shape_out)


def aa_to_matrix(aa):
    return _apply(_native.aa_to_matrix, aa, (3,), (3, 3))


def matrix_to_aa(m):
    return _apply(_native.matrix_to_aa, m, (3, 3), (3,))


def rot6d_to_matrix(d6, convention: str = "row"):
    return _apply(_native.rot6d_to_matrix, d6, (6,), (3, 3), convention)


def matrix_to_rot6d(m, convention: str = "row"):
    return _apply(_native.matrix_to_rot6d, m, (3, 3), (6,), convention)


def aa_to_quat(aa):
    return _apply(_native.aa_to_quat, aa, (3,), (4,))


def quat_to_aa(q):
    return _apply(_native.quat_to_aa, q, (4,), (3,))


def quat_to_matrix(q):
    return _apply(_native.quat_to_matrix, q, (4,), (3, 3))


def pose_features(rotmats):
    """(N, J, 3, 3) local rotations → (N, 9·(J−1)) smplx pose features ``R_j − I``."""
    r = np.ascontiguousarray(rotmats, dtype=np.float32)
    if r.ndim == 3:
        return _native.pose_features(r[None])[0]
    return _native.pose_features(r)
