"""Spatial queries on triangle meshes (``hoikit-contact``'s ``spatial``): closest points with
triangle ids and barycentrics, generalized winding numbers, signed distances and exact
triangle-triangle intersection, all over one BVH and parallel over the query points.

Units are those of the positions (metres in hoikit). Meshes may be open, non-manifold, degenerate
or empty: results stay defined (see ``MeshIndex``) and are never NaN, except ``points`` of queries
that found nothing.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import _native


class ClosestPoints(NamedTuple):
    points: np.ndarray        # (N, 3) float32; NaN where nothing was within max_distance
    triangles: np.ndarray     # (N,) int32 triangle index; -1 where nothing was found
    barycentrics: np.ndarray  # (N, 3) float32 weights of the triangle's corners (0 where none)
    distances: np.ndarray     # (N,) float32; inf where nothing was found


def _points(points, what="points") -> np.ndarray:
    p = np.ascontiguousarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{what} must have shape (N, 3), got {p.shape}")
    return p


def _triangles(triangles) -> np.ndarray:
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles must have shape (F, 3), got {t.shape}")
    if t.size and (not np.issubdtype(t.dtype, np.integer) or t.min() < 0):
        raise ValueError("triangles must hold non-negative integer vertex indices")
    return np.ascontiguousarray(t, dtype=np.uint32)


class MeshIndex:
    """A bounding-volume hierarchy over ``triangles`` (F, 3) of ``positions`` (V, 3).

    Triangles should be counter-clockwise seen from outside (the sign of winding numbers and
    signed distances depends on it). Triangles with an out-of-range index or a non-finite corner
    are left out (``dropped_triangles`` counts them); degenerate ones take part in closest-point
    queries but intersect nothing. Build once per pose: a body-sized mesh takes about a millisecond.

    ``within=(lo, hi)`` indexes only the triangles whose bounding box meets that box (triangle
    numbers stay those of ``triangles``): the cheap way to query the part of a body near an object.
    Winding numbers and signed distances then are those of that open part.
    """

    def __init__(self, positions, triangles, within=None):
        p, t = _points(positions, "positions"), _triangles(triangles)
        if within is None:
            self._native = _native.NativeMeshIndex(p, t)
        else:
            lo, hi = (np.asarray(b, dtype=np.float32).reshape(3).tolist() for b in within)
            self._native = _native.NativeMeshIndex.within_box(p, t, lo, hi)

    @property
    def num_triangles(self) -> int:
        return self._native.num_triangles

    @property
    def dropped_triangles(self) -> int:
        return self._native.dropped_triangles

    @property
    def is_closed(self) -> bool:
        """Every edge, after welding bitwise-equal positions, is matched by its reverse."""
        return self._native.is_closed

    @property
    def bounds(self):
        """``(min (3,), max (3,))`` float32 arrays, or ``None`` for an empty mesh."""
        b = self._native.bounds
        return None if b is None else (np.array(b[0], np.float32), np.array(b[1], np.float32))

    def closest_points(self, points, max_distance: float = np.inf) -> ClosestPoints:
        """Closest surface point of each query; queries farther than ``max_distance`` find nothing
        (they are rejected early, which makes a small ``max_distance`` fast)."""
        return ClosestPoints(*self._native.closest_points(_points(points), float(max_distance)))

    def winding_numbers(self, points) -> np.ndarray:
        """(N,) generalized winding numbers: 1 inside, 0 outside a closed mesh; fractional near the
        holes of an open one; 0 for an empty mesh."""
        return self._native.winding_numbers(_points(points))

    def signed_distances(self, points, max_distance: float = np.inf) -> np.ndarray:
        """(N,) distance to the surface, negative inside (winding number > 0.5). Points farther than
        ``max_distance`` get ±inf; an empty mesh gives +inf."""
        return self._native.signed_distances(_points(points), float(max_distance))

    def intersecting_triangle_pairs(self, other: "MeshIndex") -> np.ndarray:
        """(K, 2) int32 pairs ``(triangle of self, triangle of other)`` whose closed triangles share
        a point (exact test; touching counts), sorted."""
        return self._native.intersecting_triangle_pairs(other._native)


EQUAL_MOMENTS = 1e-9  # eigenvalues this close (relative to the largest) have no axes of their own


def principal_axes(m) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and unit eigenvectors (columns) of a symmetric 3 × 3 ``m``, as
    ``np.linalg.eigh`` gives them, except that each group of equal eigenvalues (a cube's or a
    sphere's three, a cylinder's or a square box's two across) gets the world axes projected into
    its subspace, in x, y, z order (``canonical_axes``)."""
    m = np.asarray(m, np.float64)
    w, axes = np.linalg.eigh(0.5 * (m + m.T))
    return w, canonical_axes(w, axes)


def canonical_axes(moments: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """``axes`` (eigenvectors of ascending ``moments``) with every group of equal moments given
    the world axes projected into the group's subspace, in x, y, z order.

    Within such a group eigh's axes are whatever the last bits of the matrix make them, and those
    differ between CPUs (OpenBLAS picks its kernels at run time): a cube's body frame in the
    physics check, a square box's axes in a prop swap's alignment, a cylinder's in a grasp's
    placement would then differ by machine. Distinct eigenvalues keep eigh's axes."""
    axes = np.array(axes, np.float64)
    tol = EQUAL_MOMENTS * max(float(np.max(np.abs(moments))), 1e-300)
    start = 0
    for end in range(1, 4):
        if end < 3 and moments[end] - moments[end - 1] <= tol:
            continue
        if end - start > 1:
            basis = axes[:, start:end]
            chosen = []
            for _ in range(end - start):
                left = basis @ basis.T  # each world axis in the subspace, then
                for c in chosen:         # less what the chosen axes already span
                    left -= np.outer(c, c @ left)
                lengths = np.round(np.linalg.norm(left, axis=0), 6)  # ties go to the first axis
                k = int(np.argmax(lengths))
                chosen.append(left[:, k] / np.linalg.norm(left[:, k]))
            axes[:, start:end] = np.stack(chosen, axis=1)
        start = end
    return axes
