"""C3D motion-capture files: the Python face of hoikit-core's C3D reader (docs/c3d.md).

``read_c3d(path)`` parses the header and parameters only; frame data is read on request, so a
long recording never has to fit in memory. Errors are ``hoikit.ModelError`` naming the file.
"""
from __future__ import annotations

import numpy as np

from . import _native

ModelError = _native.NativeModelError


def read_c3d(path) -> "C3D":
    """Open a C3D file (Intel, DEC or SGI/MIPS; int16 or float)."""
    return C3D(_native.NativeC3d.open(str(path)))


class C3D:
    """An opened C3D file. Frame indices are 0-based; ``first_frame`` is the file's number for frame 0."""

    def __init__(self, native):
        self._c = native

    def __repr__(self):
        return f"<hoikit.C3D {self.num_points} points × {self.num_frames} frames @ {self.rate:g} Hz from {self.path}>"

    path = property(lambda s: s._c.path)
    labels = property(lambda s: s._c.labels, doc="Point labels without the subject prefix.")
    subjects = property(lambda s: s._c.subjects, doc="Per label: the subject name of its `Name:` prefix, or ''.")
    raw_labels = property(lambda s: s._c.raw_labels, doc="Point labels as stored (with prefix).")
    descriptions = property(lambda s: s._c.descriptions)
    units = property(lambda s: s._c.units, doc="POINT:UNITS ('mm' when the file has none; see warnings).")
    metres_per_unit = property(lambda s: s._c.metres_per_unit, doc="0.001 for mm, 0.01 cm, 1 m; None if unknown.")
    rate = property(lambda s: s._c.rate, doc="Point frames per second.")
    first_frame = property(lambda s: s._c.first_frame)
    num_frames = property(lambda s: s._c.num_frames)
    num_points = property(lambda s: s._c.num_points)
    processor = property(lambda s: s._c.processor, doc="'intel', 'dec' or 'mips'.")
    storage = property(lambda s: s._c.storage, doc="'int16' or 'float'.")
    scale = property(lambda s: s._c.scale, doc="POINT:SCALE (negative for float storage).")
    analog_labels = property(lambda s: s._c.analog_labels)
    analog_units = property(lambda s: s._c.analog_units)
    analog_rate = property(lambda s: s._c.analog_rate)
    analog_samples_per_frame = property(lambda s: s._c.analog_samples_per_frame)
    warnings = property(lambda s: s._c.warnings, doc="What the reader tolerated or assumed, in words.")

    @property
    def events(self) -> list[dict]:
        """``{"label", "context", "time"}`` per event, time in seconds."""
        return [{"label": l, "context": c, "time": t} for l, c, t in self._c.events]

    def _range(self, start, stop) -> tuple[int, int]:
        start, stop, _ = slice(start, stop).indices(self.num_frames)
        return start, max(start, stop)

    def points(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(F, P, 3) float32 in file units and axes; NaN where a marker is missing."""
        return self._c.points(*self._range(start, stop))[0]

    def residuals(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(F, P) float32 residuals in file units; NaN where a marker is missing."""
        return self._c.points(*self._range(start, stop))[1]

    def cameras(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(F, P) uint8 camera masks (bit i: camera i+1 saw the marker)."""
        return self._c.points(*self._range(start, stop))[2]

    def analog(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(F · analog_samples_per_frame, channels) float32 scaled values, for point frames [start, stop)."""
        return self._c.analog(*self._range(start, stop))

    def parameter(self, group: str, name: str):
        """A parameter's value: numbers as a numpy array (C3D dims reversed), chars as str or list of str."""
        value = self._c.parameter(group, name)
        if value is None:
            raise KeyError(f"{self.path}: no parameter {group}:{name}")
        return value

    def parameter_names(self) -> list[tuple[str, str]]:
        return self._c.parameter_names()

    def frame_summary(self, index: int) -> dict:
        """One frame for ``inspect``: visible count, bounding box and each point by label."""
        if not -self.num_frames <= index < self.num_frames:
            raise ModelError(f"{self.path}: frame {index} is out of range (the file has {self.num_frames} frames)")
        index %= self.num_frames
        xyz = self.points(index, index + 1)[0]
        visible = ~np.isnan(xyz[:, 0])
        bbox = None
        if visible.any():
            bbox = [xyz[visible].min(0).tolist(), xyz[visible].max(0).tolist()]
        return {
            "index": index,
            "valid": int(visible.sum()),
            "bbox": bbox,
            "points": {k: (p.tolist() if v else None) for k, p, v in zip(self._point_keys(), xyz, visible)},
        }

    def _point_keys(self) -> list[str]:
        """Labels without subject prefix; a label two subjects share keeps its prefix."""
        counts = {}
        for label in self.labels:
            counts[label] = counts.get(label, 0) + 1
        return [raw if counts[l] > 1 else l for l, raw in zip(self.labels, self.raw_labels)]


def write_c3d(path, labels, points, rate: float, units: str = "mm") -> None:
    """Markers as a C3D file (Intel, float): ``points`` (frames, markers, 3) in ``units``, NaN
    for a gap; written through a temporary file. Read back by ``read_c3d`` like any capture."""
    p = np.ascontiguousarray(points, dtype=np.float32)
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[1] != len(labels):
        raise ValueError(f"points must have shape (frames, {len(labels)}, 3), got {p.shape}")
    _native.c3d_write(str(path), [str(x) for x in labels], p, float(rate), str(units))


def inspect(path, frame: int | None = None) -> dict:
    """A JSON-ready summary of a C3D file (shape documented in docs/c3d.md)."""
    c = read_c3d(path)
    info = {
        "kind": "c3d",
        "path": c.path,
        "processor": c.processor,
        "storage": c.storage,
        "frames": c.num_frames,
        "first_frame": c.first_frame,
        "rate": c.rate,
        "duration_s": c.num_frames / c.rate if c.rate > 0 else None,
        "units": c.units,
        "num_points": c.num_points,
        "labels": c.labels,
        "subjects": c.subjects,
        "analog": {"channels": len(c.analog_labels), "rate": c.analog_rate, "labels": c.analog_labels},
        "events": c.events,
        "warnings": c.warnings,
    }
    if frame is not None:
        info["frame"] = c.frame_summary(frame)
    return info
