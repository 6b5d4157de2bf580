"""Preparing motion for keyframes: frame rates, quaternion key sequences, reader arrays in key form.

Thin helpers for the Blender importers (which hold no maths) and for scripts. Rotations come from
the Rust core (`hoikit.rotations`); what is left here is bookkeeping over arrays.
"""
from __future__ import annotations

import numpy as np

from . import rotations

# A rate this close (relative) to an integer or an NTSC rate (n/1.001) is taken to be it: file
# formats store rounded values (BVH "Frame Time: .0083333" is 120.0005 Hz).
RATE_TOLERANCE = 5e-5
NTSC = 1.001


def scene_fps(rate: float) -> tuple[int, float]:
    """(fps, fps_base) with fps / fps_base == rate: 120 → (120, 1), 59.94 → (60, 1.001)."""
    if not rate > 0:
        raise ValueError(f"frame rate must be positive, got {rate}")
    for base in (1.0, NTSC):
        fps = round(rate * base)
        if fps >= 1 and abs(rate * base - fps) <= RATE_TOLERANCE * fps:
            return int(fps), base
    fps = max(1, round(rate))
    return int(fps), fps / rate


def continuous_quaternions(quaternions) -> np.ndarray:
    """(N, ..., 4) quaternions with signs flipped so consecutive ones (along axis 0) have dot ≥ 0.

    q and −q are the same rotation, but F-curves interpolate components linearly: a sign change
    between two keys would swing the bone through a near-zero quaternion.
    """
    q = np.array(quaternions, dtype=np.float32)
    if len(q) > 1:
        flips = np.sum(q[1:] * q[:-1], axis=-1) < 0
        parity = np.cumsum(flips, axis=0) % 2
        q[1:] *= np.where(parity, -1.0, 1.0).astype(np.float32)[..., None]
    return q


def key_quaternions_from_aa(axis_angle) -> np.ndarray:
    """(N, J, 3) axis-angle → (N, J, 4) sign-continuous quaternions (w, x, y, z)."""
    return continuous_quaternions(rotations.aa_to_quat(axis_angle))


def key_quaternions_from_matrices(matrices) -> np.ndarray:
    """(N, J, 3, 3) rotation matrices → (N, J, 4) sign-continuous quaternions (w, x, y, z)."""
    return key_quaternions_from_aa(rotations.matrix_to_aa(matrices))


def visibility_keys(valid) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices where `valid` (N,) changes (and 0), with 1.0/0.0 values for CONSTANT keys."""
    valid = np.asarray(valid, dtype=bool)
    if len(valid) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32)
    changes = np.concatenate([[0], np.flatnonzero(valid[1:] != valid[:-1]) + 1])
    return changes, valid[changes].astype(np.float32)


def rest_positions(offsets, parents, scale: float = 1.0) -> np.ndarray:
    """(J, 3) rest-pose joint positions from per-joint offsets to the parent (parents first)."""
    offsets = np.asarray(offsets, dtype=np.float64) * scale
    positions = offsets.copy()
    for j, parent in enumerate(np.asarray(parents).tolist()):
        if parent >= 0:
            positions[j] += positions[parent]
    return positions.astype(np.float32)


def bvh_pose_locations(bvh, start: int = 0, stop: int | None = None, scale: float = 1.0) -> np.ndarray:
    """(F, J, 3) translations of each joint away from its rest offset (bone-local, scaled)."""
    offsets = np.asarray(bvh.offsets, dtype=np.float64)
    moved = np.asarray(bvh.local_translations(start, stop), dtype=np.float64) - offsets
    return (moved * scale).astype(np.float32)


def c3d_points_m(c3d, start: int = 0, stop: int | None = None) -> np.ndarray:
    """(F, P, 3) marker positions in metres (file axes), NaN where missing."""
    if c3d.metres_per_unit is None:
        raise ValueError(f"{c3d.path}: unknown POINT:UNITS {c3d.units!r}; cannot convert to metres")
    return c3d.points(start, stop) * np.float32(c3d.metres_per_unit)


def resample_points(points, src_rate: float, dst_rate: float) -> np.ndarray:
    """(N, P, 3) positions with NaN gaps → (M, P, 3) by linear interpolation (Rust); a sample is
    missing (NaN) unless both source samples around it were seen."""
    from . import motion

    points = np.asarray(points, dtype=np.float32)
    seen = ~np.isnan(points[..., 0])
    positions = motion.resample_linear(np.where(seen[..., None], points, 0.0), src_rate, dst_rate)
    # The interpolated mask is 1 only where both neighbours were seen (up to float32 rounding).
    still_seen = motion.resample_linear(seen.astype(np.float32), src_rate, dst_rate) >= 1.0 - 1e-6
    return np.where(still_seen[..., None], positions, np.float32(np.nan))


def c3d_event_seconds(c3d) -> list[tuple[str, float]]:
    """(name, seconds after the file's first frame) per event; C3D frame 1 is at time 0."""
    first = (c3d.first_frame - 1) / c3d.rate
    return [(" ".join(filter(None, (e["context"], e["label"]))), e["time"] - first) for e in c3d.events]
