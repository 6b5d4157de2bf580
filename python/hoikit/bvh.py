"""BVH motion files: the Python face of ``hoikit-core``'s ``bvh`` module.

Conventions (proved by tests/test_bvh.py against an independent numpy evaluation):
- local rotation = product of the per-axis rotations in the order the joint's CHANNELS list them,
  degrees, acting on column vectors (``Zrotation Yrotation Xrotation`` → ``Rz @ Ry @ Rx``);
- local translation = OFFSET with each position channel replacing (``positions="replace"``, as
  Blender's importer does) or added to (``"add"``, as MakeHuman's reader does) its axis; ``"auto"``
  picks per file (``"add"`` when non-root position channels sit nearer zero than their OFFSET);
- world = parent world @ [R | t]. Coordinate arrays are float64 in file units (BVH has no unit);
  rotation matrices are float32.
"""
from __future__ import annotations

import numpy as np

from . import _native


class BVH:
    """A parsed BVH file: skeleton, channels, raw motion and forward kinematics."""

    def __init__(self, native):
        self._b = native

    def __repr__(self):
        return f"<hoikit.bvh.BVH J={len(self.joint_names)} F={self.num_frames} at {self.rate:g} Hz from {self.path}>"

    path = property(lambda s: s._b.source)
    joint_names = property(lambda s: s._b.joint_names)
    parents = property(lambda s: s._b.parents, doc="(J,) int32, −1 for the root")
    offsets = property(lambda s: s._b.offsets, doc="(J, 3) float64 OFFSETs")
    channels = property(lambda s: s._b.channels, doc="per joint, channel names such as 'Zrotation'")
    frame_time = property(lambda s: s._b.frame_time)
    rate = property(lambda s: s._b.rate, doc="frames per second, 1 / frame_time")
    num_frames = property(lambda s: s._b.num_frames)
    positions = property(lambda s: s._b.positions, doc="how position channels were applied: 'replace' or 'add'")
    motion = property(lambda s: s._b.motion, doc="(F, C) float64 channel values as written")

    @property
    def end_sites(self) -> list[tuple[int, np.ndarray]]:
        """(parent joint index, (3,) float64 offset) for each End Site."""
        return [(parent, np.array(offset)) for parent, offset in self._b.end_sites]

    def _frames(self, start: int, stop: int | None) -> tuple[int, int]:
        start, stop, _ = slice(start, stop).indices(self.num_frames)
        return start, max(start, stop)

    def local_rotations(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(F, J, 3, 3) float32 local rotation matrices of frames start..stop (Python slice rules)."""
        return self._b.local_rotations(*self._frames(start, stop))

    def local_translations(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(F, J, 3) float64 local translations (OFFSET combined with the position channels)."""
        return self._b.local_translations(*self._frames(start, stop))

    def world_positions(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(F, J, 3) float64 world joint positions, in file units."""
        return self._b.world_positions(*self._frames(start, stop))


def read_bvh(path, positions: str = "auto") -> BVH:
    """Read a ``.bvh`` file; raises ``hoikit.ModelError`` naming the file, line and problem."""
    return BVH(_native.NativeBvh.read(str(path), positions))


def inspect(path, frame: int | None = None) -> dict:
    """The ``hoikit inspect`` description; with ``frame`` (0-based), that frame's world joints."""
    b = read_bvh(path)
    info = {"kind": "bvh", "frames": b.num_frames, "rate": b.rate, "units": None, "labels": b.joint_names, "subjects": []}
    if frame is not None:
        if not 0 <= frame < b.num_frames:
            raise ValueError(f"{path}: frame {frame} is outside 0..{b.num_frames - 1}")
        p = b.world_positions(frame, frame + 1)[0]
        info["frame"] = {
            "index": frame,
            "valid": len(p),
            "bbox": [p.min(axis=0).tolist(), p.max(axis=0).tolist()],
            "points": {name: xyz.tolist() for name, xyz in zip(b.joint_names, p)},
        }
    return info
