"""Marker layouts: which surface point of a body each mocap label sits on (docs/layouts.md).

A layout is a user-editable JSON file, parsed and validated by the Rust core
(``hoikit_fit::layout``). Shipped layouts live in ``hoikit/data/layouts/`` and load by name::

    import hoikit.layouts as layouts
    cmu = layouts.load("cmu41")                 # or a path to your own .json
    match = cmu.match(c3d.labels)                # subject prefixes and case ignored
    match.unknown                                # labels the layout does not know (ignored)

This module also holds the bridge between a capture's world (Z-up or Y-up, metres) and the body
fitters' model coordinates (Y up), used by ``hoikit fit`` and the Blender operator.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _native

LAYOUT_DIR = Path(__file__).resolve().parent / "data" / "layouts"
FORMAT, VERSION = "hoikit-marker-layout", 1
SUIT_OFFSET_M = 0.0095  # body-suit markers sit ~9.5 mm off the skin (thesis); glued ones at 0


@dataclass(frozen=True)
class Marker:
    label: str
    vertex: int | None  # a vertex, or
    face: int | None  # a face with barycentric weights
    barycentric: tuple | None
    offset_m: float  # along the surface normal (the layout default already applied)
    part: str = ""
    aliases: tuple = ()
    segment: str = ""  # the rigid segment it is a landmark of ("head", "thorax", "pelvis") or ""
    free: bool = False  # placed per subject (asymmetric limb markers), not on a landmark


@dataclass(frozen=True)
class LayoutMatch:
    """How a capture's labels relate to a layout."""
    labels: list  # the capture's labels
    layout_index: list  # per capture label: its layout marker index, or None
    unknown: list = field(default_factory=list)  # capture labels the layout does not know
    duplicate: list = field(default_factory=list)  # capture labels naming a marker already taken
    missing: list = field(default_factory=list)  # layout labels the capture does not have

    @property
    def capture_indices(self) -> list[int]:
        """Capture label indices that matched, in capture order."""
        return [k for k, i in enumerate(self.layout_index) if i is not None]

    @property
    def marker_indices(self) -> list[int]:
        """Their layout marker indices (aligned with ``capture_indices``)."""
        return [i for i in self.layout_index if i is not None]

    def report(self) -> str:
        parts = [f"{len(self.capture_indices)} of {len(self.labels)} labels matched"]
        for what, names in (("unknown (ignored)", self.unknown), ("duplicate (ignored)", self.duplicate),
                            ("not in the capture", self.missing)):
            if names:
                parts.append(f"{what}: {', '.join(names)}")
        return "; ".join(parts)


@dataclass(frozen=True)
class ResolvedLayout:
    """A layout checked against a model: per marker its vertex (for a face point, the corner with
    the largest weight), offset, and face (−1: a vertex marker) + barycentric weights, or None
    for both when every marker is a vertex."""
    labels: list
    vertices: np.ndarray  # (M,) int32
    offsets: np.ndarray  # (M,) float32 metres
    faces: np.ndarray | None  # (M,) int32
    barycentric: np.ndarray | None  # (M, 3) float32
    segments: np.ndarray | None = None  # (M,) int32 segment index, −1 none
    free: np.ndarray | None = None  # (M,) bool: free markers (not landmarks)


class Layout:
    """A validated marker layout (wraps ``hoikit._native.NativeLayout``)."""

    def __init__(self, native):
        self._n = native

    def __repr__(self):
        return f"<hoikit.Layout {self.name!r}: {len(self.markers)} markers on {self.model_kind} ({self.num_vertices} vertices)>"

    source = property(lambda s: s._n.source, doc="File (or name) the layout came from; errors name it.")
    name = property(lambda s: s._n.name)
    description = property(lambda s: s._n.description)
    model_kind = property(lambda s: s._n.model_kind)
    num_vertices = property(lambda s: s._n.model_vertices)
    default_offset_m = property(lambda s: s._n.default_offset_m)

    @property
    def markers(self) -> list[Marker]:
        return [Marker(label, None if v < 0 else v, None if f < 0 else f, None if f < 0 else tuple(b),
                       offset, part, tuple(aliases), segment, free)
                for label, v, f, b, offset, part, aliases, segment, free in self._n.entries()]

    @property
    def labels(self) -> list[str]:
        return [m.label for m in self.markers]

    def match(self, labels) -> LayoutMatch:
        """Match capture labels (``Subject:`` prefixes and case ignored, aliases accepted)."""
        labels = [str(label) for label in labels]
        of, unknown, duplicate, missing = self._n.match_labels(labels)
        own = self.labels
        return LayoutMatch(labels, [None if i < 0 else i for i in of], [labels[k] for k in unknown],
                           [labels[k] for k in duplicate], [own[i] for i in missing])

    def check(self, model) -> None:
        """Raise ValueError (naming the layout file) unless the layout fits ``model``."""
        self._n.check_model(model.num_vertices, model.num_faces)

    def specs(self, model, marker_indices=None) -> dict:
        """Arrays for the body fitters: ``vertex`` (M,) int32, ``offset_m`` (M,) float32, ``face``
        (M,) int32 (−1: a vertex marker), ``barycentric`` (M, 3) float32, ``segment`` (M,) int32
        (the index of the marker's segment among the layout's, −1: none), ``free`` (M,) bool."""
        self.check(model)
        which = list(range(len(self.markers))) if marker_indices is None else [int(i) for i in marker_indices]
        vertex, offset, face, bary, segment, free = self._n.specs(which, np.ascontiguousarray(model.faces, dtype=np.int32))
        return {"vertex": vertex, "offset_m": offset, "face": face, "barycentric": bary, "segment": segment,
                "free": free.astype(bool)}

    def resolve(self, model, marker_indices=None) -> "ResolvedLayout":
        """The layout on ``model`` in the form the body fitters take (``hoikit.fit.fit_body``)."""
        which = list(range(len(self.markers))) if marker_indices is None else [int(i) for i in marker_indices]
        specs = self.specs(model, which)
        has_faces = bool((specs["face"] >= 0).any())
        return ResolvedLayout([self.labels[i] for i in which], specs["vertex"], specs["offset_m"],
                              specs["face"] if has_faces else None, specs["barycentric"] if has_faces else None,
                              specs["segment"], specs["free"])

    def surface_points(self, vertices, faces, marker_indices=None) -> np.ndarray:
        """(M, 3) marker positions on a mesh in the layout's pose (vertex or face point + offset · normal)."""
        which = list(range(len(self.markers))) if marker_indices is None else [int(i) for i in marker_indices]
        return self._n.surface_points(which, np.ascontiguousarray(vertices, dtype=np.float32),
                                      np.ascontiguousarray(faces, dtype=np.int32))

    def to_json(self) -> str:
        return self._n.to_json()

    def to_dict(self) -> dict:
        return json.loads(self.to_json())

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(self.to_json(), encoding="utf-8")
        return path


def from_json(text: str, source: str = "<layout>") -> Layout:
    return Layout(_native.NativeLayout.from_json(text, source))


def from_dict(data: dict, source: str = "<layout>") -> Layout:
    return from_json(json.dumps(data), source)


def new(name: str, model, markers, *, default_offset_m: float = SUIT_OFFSET_M, description: str = "") -> Layout:
    """A layout for ``model`` (a Model, or (kind, vertex count)) from marker dicts with ``label``
    and ``vertex`` (or ``face`` + ``barycentric``), optionally ``offset_m``, ``part``, ``aliases``,
    ``segment``, ``free``."""
    kind, count = (model.kind, model.num_vertices) if hasattr(model, "num_vertices") else model
    return from_dict({"format": FORMAT, "version": VERSION, "name": name, "description": description,
                      "model": {"kind": kind, "vertices": int(count)}, "default_offset_m": default_offset_m,
                      "markers": [dict(m) for m in markers]}, source=name)


def available() -> list[str]:
    """Names of the shipped layouts."""
    return sorted(p.stem for p in LAYOUT_DIR.glob("*.json"))


def load(name_or_path) -> Layout:
    """A shipped layout by name (``available()``) or a layout file."""
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        path = LAYOUT_DIR / f"{name_or_path}.json"
        if not path.is_file():
            raise ValueError(f"{name_or_path}: no such layout (shipped: {', '.join(available())}; or give a .json file)")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read the layout ({err})") from None
    return from_json(text, str(path))


# ----------------------------------------------------------------------- capture world ↔ model

def world_to_model(points, up: str = "z") -> np.ndarray:
    """Capture coordinates → model coordinates (Y up). ``up="z"``: (x, y, z) → (x, z, −y), the
    inverse of the add-on's model → Blender mapping; ``up="y"``: unchanged."""
    p = np.asarray(points, dtype=np.float32)
    if up == "y":
        return p.copy()
    if up != "z":
        raise ValueError(f"up must be 'z' or 'y', not {up!r}")
    return np.ascontiguousarray(np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1))


def model_to_world(points, up: str = "z") -> np.ndarray:
    """Inverse of ``world_to_model``."""
    p = np.asarray(points, dtype=np.float32)
    if up == "y":
        return p.copy()
    if up != "z":
        raise ValueError(f"up must be 'z' or 'y', not {up!r}")
    return np.ascontiguousarray(np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1))


# Rotation taking model axes to a Z-up world (model_to_world as a matrix): +90° about X.
_MODEL_TO_Z_UP = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float64)


def pose_to_world(full_pose, transl, pelvis_rest, up: str = "z"):
    """A body motion fitted in model coordinates, re-expressed in the capture's world as AMASS
    stores it: the world rotation goes into the global orient (joint 0), and trans is chosen so
    that skinning about the rest pelvis ``pelvis_rest`` (J_0 for the fit's betas) gives the same
    vertices. Returns (full_pose (F, J, 3) axis-angle, trans (F, 3))."""
    from . import rotations

    full_pose = np.array(full_pose, dtype=np.float32)
    transl = np.asarray(transl, dtype=np.float64)
    if up == "y":
        return full_pose, transl.astype(np.float32)
    if up != "z":
        raise ValueError(f"up must be 'z' or 'y', not {up!r}")
    a = _MODEL_TO_Z_UP
    root = rotations.aa_to_matrix(full_pose[:, 0]).astype(np.float64)
    full_pose[:, 0] = rotations.matrix_to_aa((a @ root).astype(np.float32))
    j0 = np.asarray(pelvis_rest, dtype=np.float64)
    trans = (j0 + transl) @ a.T - j0
    return full_pose, trans.astype(np.float32)


@dataclass(frozen=True)
class BodyMarkers:
    """A capture's markers prepared for a body fit with a layout."""
    markers: np.ndarray  # (F, M, 3) float32, model coordinates (metres, Y up), NaN where missing
    labels: list  # (M,) the layout labels, in layout order
    marker_indices: list  # (M,) layout marker indices
    subject: str  # the subject whose markers were used ('' when unprefixed)
    match: LayoutMatch


def body_markers(labels, subjects, positions_m, layout: Layout, *, subject: str | None = None,
                 up: str = "z", source: str = "markers") -> BodyMarkers:
    """Pick one subject's markers that the layout knows, in layout order, in model coordinates.

    ``positions_m`` (F, P, 3) are metres in the capture's axes. With several subjects and no
    ``subject``, the one with most layout markers is used. Raises ValueError naming ``source``
    when no label matches or the subject does not exist.
    """
    positions_m = np.asarray(positions_m, dtype=np.float32)
    subjects = list(subjects) if subjects is not None else [""] * len(labels)
    names = sorted(set(subjects))
    if subject is not None and subject.lower() not in [s.lower() for s in names]:
        raise ValueError(f"{source}: no subject '{subject}'; subjects are {[s for s in names if s] or 'none'}")
    candidates = [s for s in names if subject is None or s.lower() == subject.lower()]
    matches = {s: layout.match([l if t == s else "" for l, t in zip(labels, subjects)]) for s in candidates}
    best = max(candidates, key=lambda s: len(matches[s].capture_indices))
    own = [k for k, t in enumerate(subjects) if t == best]
    match = layout.match([labels[k] for k in own])
    if not match.capture_indices:
        raise ValueError(f"{source}: no label matches the layout '{layout.name}' ({layout.source}); "
                         f"the file has {', '.join(map(str, labels[:12]))}{' …' if len(labels) > 12 else ''}")
    order = np.argsort(match.marker_indices, kind="stable")
    capture = [own[match.capture_indices[i]] for i in order]
    marker_indices = [match.marker_indices[i] for i in order]
    points = world_to_model(positions_m[:, capture], up)
    points[~np.isfinite(points).all(axis=-1)] = np.nan
    return BodyMarkers(np.ascontiguousarray(points), [layout.labels[i] for i in marker_indices], marker_indices,
                       best, match)


def amass_arrays(fit, model, *, rate: float, up: str = "z", gender: str = "neutral", source_start: int = 0,
                 source_frames: int | None = None) -> dict:
    """An AMASS-style npz dict (``poses`` (F, 165), ``trans``, ``betas``, ``mocap_framerate``,
    ``gender``, ``surface_model_type``) of a body fit made in model coordinates, in the capture's
    world (``up``), so the AMASS importer reads it back onto the same markers. ``source_start``
    and ``source_frames`` (the fit's first frame in its source and the source's frame count) let
    ``hoikit compare`` line the fit up with another solve of the same take."""
    poses = np.asarray(fit.poses, dtype=np.float32)
    if poses.ndim != 3 or poses.shape[1] != 55:
        raise ValueError(f"an AMASS file holds the 55 SMPL-X joints; this fit has shape {poses.shape}")
    betas = np.asarray(fit.betas, dtype=np.float32).ravel()
    pelvis = model.joints_rest(betas[:model.num_betas] if len(betas) and model.num_betas else None)[0]
    poses, trans = pose_to_world(poses, fit.transl, pelvis, up)
    arrays = {"poses": poses.reshape(len(poses), -1), "trans": trans, "betas": betas,
              "mocap_framerate": np.float64(rate), "gender": str(gender), "surface_model_type": "smplx",
              "hoikit_body": model.kind, "hoikit_source_start": np.int64(source_start)}
    if source_frames is not None:
        arrays["hoikit_source_frames"] = np.int64(source_frames)
    placement = getattr(fit, "placement", None)
    if placement is not None:  # the subject's fitted marker places (Stage I), for checks and renders
        arrays.update({"hoikit_marker_labels": np.array(placement.labels),
                       "hoikit_marker_vertex": np.asarray(placement.vertex, dtype=np.int32),
                       "hoikit_marker_face": np.asarray(placement.face, dtype=np.int32),
                       "hoikit_marker_barycentric": np.asarray(placement.bary, dtype=np.float32),
                       "hoikit_marker_offset": np.asarray(placement.offset, dtype=np.float32)})
    return arrays


def from_placement(labels, vertex, face, barycentric, offset, model, name: str = "fitted") -> Layout:
    """A layout from fitted marker places (``BodyFit.placement`` or the ``hoikit_marker_*`` keys
    of a ``hoikit fit`` result): face points where ``face`` ≥ 0, else vertices."""
    markers = []
    for label, v, f, b, o in zip(labels, vertex, face, barycentric, offset):
        place = {"face": int(f), "barycentric": [float(x) for x in np.asarray(b) / np.sum(b)]} if f >= 0 \
            else {"vertex": int(v)}
        markers.append({"label": str(label), **place, "offset_m": float(o)})
    return new(name, model, markers, description="Marker places fitted to one subject (hoikit fit, Stage I).")


def body_fit_report(fit, markers: BodyMarkers, layout: Layout, model, *, rate: float, seconds: float,
                    source: str) -> dict:
    """The ``hoikit fit`` report: frames, speed, marker residuals in mm (overall and per marker,
    ``median``/``p95``/``max``), labels matched / unknown / missing, frames flagged."""
    from .fit import FLAG_NAMES
    from .rigid import flag_counts, residual_stats_mm

    frames = len(fit.residuals)
    return {
        "kind": "body", "file": str(source), "body": {"kind": model.kind, "path": model.path},
        "layout": {"name": layout.name, "source": layout.source}, "subject": markers.subject,
        "frames": frames, "rate": float(rate), "seconds": seconds,
        "frames_per_second": frames / seconds if seconds > 0 else None,
        "timings": {k: float(v) for k, v in getattr(fit, "timings", {}).items()},
        "labels": {"fitted": list(markers.labels), "unknown": markers.match.unknown,
                   "duplicate": markers.match.duplicate, "missing": markers.match.missing},
        "residual_mm": {
            "overall": residual_stats_mm(fit.residuals),
            "per_marker": {label: residual_stats_mm(fit.residuals[:, k]) for k, label in enumerate(markers.labels)},
        },
        "frames_flagged": flag_counts(fit.flags, FLAG_NAMES),
        "betas": np.asarray(fit.betas, dtype=float).ravel().tolist(),
    }
