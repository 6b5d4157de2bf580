"""Interaction metrics of the thesis (``hoikit-contact``'s ``metrics``; definitions, thesis sections
and the choices made where the thesis leaves details open: docs/metrics.md).

Distances are metres, volumes cm³. Body vertices are in model coordinates (Y up); pass the object's
per-frame pose to measure against a moving object.
"""
from __future__ import annotations

import numpy as np

from . import _native
from .spatial import MeshIndex, _points


def _index(mesh) -> MeshIndex:
    """A MeshIndex, or one built from ``(vertices, triangles)``."""
    return mesh if isinstance(mesh, MeshIndex) else MeshIndex(*mesh)


def _frames(vertices, what="vertices") -> np.ndarray:
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    if v.ndim not in (2, 3) or v.shape[-1] != 3:
        raise ValueError(f"{what} must have shape (N, V, 3) or (V, 3), got {v.shape}")
    return v


def penetration(object, body_vertices, object_rotations=None, object_translations=None) -> dict:
    """Per-frame penetration of body vertices into the object (thesis §2.5.6): ``{"vertices",
    "max", "mean", "median"}``, each (N,) (or scalars for one (V, 3) frame); depths in metres, 0
    where no vertex is inside. ``object`` is a MeshIndex or ``(vertices, triangles)`` in the
    object's frame; with ``object_rotations`` (N, 3, 3) and ``object_translations`` (N, 3)
    (``x_world = R x_object + t``) the body vertices are world coordinates."""
    v = _frames(body_vertices, "body_vertices")
    single = v.ndim == 2
    rot = None if object_rotations is None else np.ascontiguousarray(object_rotations, np.float32).reshape(-1, 3, 3)
    tr = None if object_translations is None else np.ascontiguousarray(object_translations, np.float32).reshape(-1, 3)
    out = _native.penetration(_index(object)._native, v[None] if single else v, rot, tr)
    return {k: a[0].item() for k, a in out.items()} if single else out


def penetration_volume(mesh_a, mesh_b, voxel: float = 0.001) -> float:
    """Volume (cm³) of the intersection of two meshes (thesis §4.5.2, Tab. 5.5), on vertical
    columns ``voxel`` metres apart (exact along each column for closed meshes; about 0.3 % error
    at 1 mm for a few-cm³ overlap, see docs/metrics.md). Both meshes in the same coordinates."""
    return _native.penetration_volume(_index(mesh_a)._native, _index(mesh_b)._native, float(voxel))


def contact_ratio(ground_truth, generated) -> float | None:
    """Fraction of the ground truth's contact frames in which the generated motion is in contact
    too (thesis §4.5.2, after [81]); ``None`` without ground-truth contact. Per-frame bools."""
    gt, gen = (np.ascontiguousarray(a, dtype=bool).ravel() for a in (ground_truth, generated))
    return _native.contact_ratio(gt, gen)


class FootSliding:
    """Foot sliding (thesis §4.5.2) over frames pushed in chunks: a frame slides when its lowest
    vertex (along ``up_axis``, Y by default) moves more than ``threshold`` metres to the next frame."""

    def __init__(self, threshold: float = 0.01, up_axis: int = 1):
        self._native = _native.NativeFootSliding(float(threshold), int(up_axis))

    def push(self, vertices) -> None:
        """Appends frames (N, V, 3) or one frame (V, 3)."""
        self._native.push(_frames(vertices))

    def result(self) -> dict:
        """``{"share": sliding / judged or None, "sliding_frames", "frames"}`` (N frames judge N − 1)."""
        sliding, judged = self._native.counts()
        return {"share": sliding / judged if judged else None, "sliding_frames": sliding, "frames": judged}


def foot_sliding(vertices, threshold: float = 0.01, up_axis: int = 1) -> dict:
    """``FootSliding`` over all frames of ``vertices`` (N, V, 3) at once."""
    fs = FootSliding(threshold, up_axis)
    fs.push(vertices)
    return fs.result()


def contact_consistency(object_vertices, ground_truth, generated) -> dict:
    """Contact consistency (thesis §5.5.1): the mean, over grasp frames (frames with ground-truth
    contact), of the symmetric mean closest-point distance between the generated and the ground
    truth contact vertices on the object, in the object's frame. ``ground_truth`` and ``generated``
    are (N, V_object) bool masks. Returns ``{"cc": metres or None, "grasp_frames",
    "frames_without_contact"}``."""
    obj = _points(object_vertices, "object_vertices")
    gt, gen = (np.ascontiguousarray(a, dtype=bool) for a in (ground_truth, generated))
    if gt.shape != gen.shape or gt.ndim != 2 or gt.shape[1] != len(obj):
        raise ValueError(f"contact masks must both be (N, {len(obj)}), got {gt.shape} and {gen.shape}")
    cc, frames, without = _native.contact_consistency(obj, gt.ravel(), gen.ravel())
    return {"cc": cc, "grasp_frames": frames, "frames_without_contact": without}


def _mean_error(estimated, ground_truth) -> float | None:
    e, g = _frames(estimated, "estimated"), _frames(ground_truth, "ground_truth")
    return _native.mean_position_error(e, g)


def mpjpe(estimated, ground_truth) -> float | None:
    """Mean per-joint position error (thesis §5.5.1): mean Euclidean distance, metres, over all
    joints of all frames; (N, J, 3) or (J, 3). ``None`` for no joints."""
    return _mean_error(estimated, ground_truth)


def mpvpe(estimated, ground_truth) -> float | None:
    """Mean per-vertex position error (thesis §5.5.1), as ``mpjpe`` over vertices."""
    return _mean_error(estimated, ground_truth)
