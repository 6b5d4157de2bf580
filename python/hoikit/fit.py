"""Fitting a body model to mocap markers or joint positions (MoSh++-style, on ``hoikit-fit``).

Stage I (per subject) solves the shape (betas), each marker's placement on the skin and the poses
of ``stage1_frames`` well-spread frames; Stage II solves pose, translation (and expression when
markers sit on the face) per frame, warm-started, robust to missing and swapped markers. Inputs
are in model coordinates (metres, Y up); convert C3D Z-up millimetres before calling.

Per-frame ``flags`` (bit set): ``MISSING`` (no marker: pose held), ``FEW`` (under half the
markers), ``OUTLIERS`` (markers the robust loss left out, e.g. swapped labels),
``NOT_CONVERGED``, ``RESTARTED`` (tracking lost and re-initialised).

Joint limits (soft, in per-joint anatomical frames: knees bend back, elbows forward, fingers to
the palm) are documented in ``native/hoikit-fit/src/limits.rs``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _native
from ._model import Model

MISSING, FEW, OUTLIERS, NOT_CONVERGED, RESTARTED = 1, 2, 4, 8, 16
FLAG_NAMES = {MISSING: "missing", FEW: "few", OUTLIERS: "outliers", NOT_CONVERGED: "not_converged",
              RESTARTED: "restarted"}
FitCancelled = _native.FitCancelled

# Defaults that differ between fitting markers and fitting joints of another skeleton, whose
# joint centres sit centimetres from the model's by definition.
_JOINT_DEFAULTS = {"sigma": 0.1, "outlier_m": 0.15, "restart_m": 0.1}


def normalise_label(label: str) -> str:
    """Label matching ignores subject prefixes (``Subject:LFHD``) and case."""
    return str(label).rsplit(":", 1)[-1].strip().lower()


@dataclass
class Placement:
    """Where each fitted marker sits: a face point (``face`` −1 = the vertex alone), pushed
    ``offset`` metres along the interpolated vertex normal."""
    labels: list
    face: np.ndarray
    vertices: np.ndarray
    bary: np.ndarray
    vertex: np.ndarray
    offset: np.ndarray


@dataclass
class BodyFit:
    betas: np.ndarray
    poses: np.ndarray          # (F, J, 3) axis-angle
    transl: np.ndarray         # (F, 3)
    expression: np.ndarray     # (F, E), E = 0 without face markers
    placement: Placement       # per fitted marker (``labels``)
    residuals: np.ndarray      # (F, M) metres, capture column order, NaN where missing/unmatched
    flags: np.ndarray          # (F,) uint8
    labels: list               # the capture's labels (columns of ``residuals``)
    unmatched: list            # capture labels the layout does not know (ignored)
    absent: list               # layout labels the capture does not have
    active_joints: list        # names of the solved joints
    stage1: dict | None
    timings: dict = field(default_factory=dict)

    def residual_stats(self) -> dict:
        """Median, 95th percentile and max residual in mm over all visible samples."""
        return _stats_mm(self.residuals)


@dataclass
class JointFit:
    betas: np.ndarray
    poses: np.ndarray
    transl: np.ndarray
    errors: np.ndarray         # (F, N) metres per mapped target, NaN where missing
    names: list                # mapped target names (columns of ``errors``)
    joints: list               # model joint of each target
    per_joint: dict            # name -> {"mean_mm", "median_mm", "max_mm"}
    unmapped: list
    flags: np.ndarray
    stage1: dict | None
    timings: dict = field(default_factory=dict)

    def error_stats(self) -> dict:
        """Median, 95th percentile, max and mean error in mm over all mapped targets."""
        return _stats_mm(self.errors)

    def joint_stats(self) -> dict:
        """Per mapped target: median, 95th percentile, max and mean error in mm."""
        return {n: _stats_mm(self.errors[:, k]) for k, n in enumerate(self.names)}


class FitJob:
    """A fit running on a Rust thread (for Blender's modal operators): poll ``progress()``,
    ``cancel()`` at will, ``result()`` blocks and returns the fit (raises ``FitCancelled``)."""

    def __init__(self, native, finish):
        self._job, self._finish, self._result = native, finish, None

    def progress(self) -> tuple[int, int]:
        return self._job.progress()

    def cancel(self) -> None:
        self._job.cancel()

    def done(self) -> bool:
        return self._job.done()

    def result(self):
        if self._result is None:
            self._result = self._finish(self._job.result())
        return self._result


def _stats_mm(d) -> dict:
    v = np.asarray(d, float)
    v = v[np.isfinite(v)] * 1e3
    if not len(v):
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan"), "mean": float("nan")}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "max": float(v.max()),
            "mean": float(v.mean())}


def _frames(a, name) -> np.ndarray:
    a = np.asarray(a, dtype=np.float32)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{name} must have shape (F, M, 3), got {a.shape}")
    return a


def _layout_arrays(layout):
    """(labels, vertex, offset, face or None, bary or None, segment or None, free or None) from a
    layout object or spec list (segment: index of the marker's rigid segment, −1 none; free: the
    marker is not a landmark)."""
    if hasattr(layout, "labels") and hasattr(layout, "vertices"):
        labels = [str(x) for x in layout.labels]
        vertex = np.asarray(layout.vertices, np.int64).reshape(-1)
        offsets = getattr(layout, "offsets", None)
        offset = np.zeros(len(labels), np.float32) if offsets is None else np.asarray(offsets, np.float32).reshape(-1)
        face = getattr(layout, "faces", None)
        bary = getattr(layout, "barycentric", getattr(layout, "bary", None))
        segment, free = getattr(layout, "segments", None), getattr(layout, "free", None)
        face = None if face is None else np.asarray(face, np.int64).reshape(-1)
        bary = None if bary is None else np.asarray(bary, np.float32).reshape(-1, 3)
        segment = None if segment is None else np.asarray(segment, np.int64).reshape(-1)
        free = None if free is None else np.asarray(free, bool).reshape(-1)
        return labels, vertex, offset, face, bary, segment, free
    specs = list(layout)
    labels = [str(s.label) for s in specs]
    vertex = np.array([int(s.vertex) for s in specs], np.int64)
    offset = np.array([float(getattr(s, "offset_m", 0.0)) for s in specs], np.float32)
    faces = [getattr(s, "face", None) for s in specs]
    if not any(f is not None for f in faces):
        return labels, vertex, offset, None, None, None, None
    face = np.array([-1 if f is None else int(f[0]) for f in faces], np.int64)
    bary = np.array([[1.0, 0.0, 0.0] if f is None else list(f[1]) for f in faces], np.float32)
    return labels, vertex, offset, face, bary, None, None


def _match(capture_labels, layout_labels):
    """Capture column of each layout marker (−1 = absent) and the unknown capture labels."""
    index = {}
    for i, name in enumerate(layout_labels):
        index.setdefault(normalise_label(name), i)
    column = np.full(len(layout_labels), -1, np.int64)
    unmatched = []
    for c, name in enumerate(capture_labels):
        i = index.get(normalise_label(name))
        if i is None or column[i] >= 0:
            unmatched.append(str(name))
        else:
            column[i] = c
    return column, unmatched


def _options(**kw) -> dict:
    return {k: v for k, v in kw.items() if v is not None}


def start_fit_body(model: Model, markers, labels, layout, *, stage1_frames: int = 12, betas=None,
                   fit_shape: bool = True, fit_placement: bool = True, joints=None, expression=None,
                   correctives: bool = True, **options) -> FitJob:
    """Start a body fit on a Rust thread; see ``fit_body``."""
    markers = _frames(markers, "markers")
    labels = [str(x) for x in labels]
    if len(labels) != markers.shape[1]:
        raise ValueError(f"{len(labels)} labels for {markers.shape[1]} marker columns")
    names, vertex, offset, face, bary, segment, free = _layout_arrays(layout)
    column, unmatched = _match(labels, names)
    used = np.flatnonzero(column >= 0)
    if len(used) < 3:
        raise ValueError(f"only {len(used)} capture labels match the layout (need 3 or more); "
                         f"unknown labels: {unmatched[:10]}")
    obs = np.ascontiguousarray(markers[:, column[used]])
    joint_ids = None if joints is None else [_joint_index(model, j) for j in joints]
    opts = _options(betas=None if betas is None else [float(b) for b in np.ravel(betas)],
                    stage1_frames=stage1_frames, fit_shape=fit_shape, fit_placement=fit_placement,
                    joints=joint_ids, expression=expression, correctives=correctives, **options)
    native = _native.start_fit_body(
        model._m, obs, [names[i] for i in used], vertex[used].tolist(), offset[used].tolist(),
        None if face is None else face[used].tolist(),
        None if bary is None else [list(map(float, b)) for b in bary[used]], opts,
        None if segment is None else segment[used].tolist(), None if free is None else free[used].tolist())
    absent = [names[i] for i in np.flatnonzero(column < 0)]

    def finish(d):
        frames = obs.shape[0]
        residuals = np.full((frames, len(labels)), np.nan, np.float32)
        residuals[:, column[used]] = d["residuals"]
        placement = Placement([names[i] for i in used], d["placement_face"], d["placement_vertices"],
                              d["placement_bary"], d["placement_vertex"], d["placement_offset"])
        s2 = d["stage2_seconds"]
        timings = {"stage1_s": d["stage1_seconds"], "stage2_s": s2, "frames": frames,
                   "frames_per_s": frames / s2 if s2 > 0 else float("inf")}
        return BodyFit(d["betas"], d["poses"], d["transl"], d["expression"], placement, residuals,
                       d["flags"], labels, unmatched, absent,
                       [model.joint_names[j] for j in d["active_joints"]], d.get("stage1"), timings)

    return FitJob(native, finish)


def fit_body(model: Model, markers, labels, layout, *, stage1_frames: int = 12, **options) -> BodyFit:
    """Fit ``model`` to ``markers`` (F, M, 3) metres in model coordinates (NaN = missing).

    ``labels`` name the M columns; ``layout`` is a ``hoikit.layouts`` layout (anything with
    ``.labels``, ``.vertices``, ``.offsets`` and optionally ``.faces``/``.barycentric``) or a list
    of marker specs (``label``, ``vertex``, ``offset_m``, ``face`` = None or (face, bary)).
    Labels match ignoring subject prefixes and case; unknown ones are ignored and reported.

    Options: ``betas`` (start, or the known shape with ``fit_shape=False``), ``fit_shape``,
    ``fit_placement``, ``stage1=False`` (skip Stage I), ``joints`` (names or indices to solve;
    default: those carrying markers), ``expression`` (None = when face markers exist),
    ``correctives``, and solver weights ``sigma`` (robust scale, m), ``prior``, ``limit``,
    ``temporal``, ``temporal_transl``, ``shape_prior``, ``placement_prior``, ``max_iterations``,
    ``chunk_frames``, ``overlap``, ``outlier_m``, ``restart_m``.
    """
    return start_fit_body(model, markers, labels, layout, stage1_frames=stage1_frames, **options).result()


def _joint_index(model: Model, j) -> int:
    if isinstance(j, (int, np.integer)):
        if not 0 <= int(j) < model.num_joints:
            raise ValueError(f"joint {j} is past the model's {model.num_joints} joints")
        return int(j)
    try:
        return model.joint_names.index(str(j))
    except ValueError:
        raise ValueError(f"the model has no joint '{j}'") from None


def start_fit_joints(model: Model, targets, names, joint_map, *, fit_shape: bool = True,
                     stage1_frames: int = 12, betas=None, **options) -> FitJob:
    """Start a joint-target fit on a Rust thread; see ``fit_joints``."""
    targets = _frames(targets, "targets")
    names = [str(x) for x in names]
    if len(names) != targets.shape[1]:
        raise ValueError(f"{len(names)} names for {targets.shape[1]} target columns")
    pairs = [(c, n, _joint_index(model, joint_map[n])) for c, n in enumerate(names) if n in joint_map]
    if len(pairs) < 3:
        raise ValueError(f"only {len(pairs)} targets are mapped to model joints (need 3 or more)")
    cols, mapped, ids = zip(*pairs)
    opts = {**_JOINT_DEFAULTS, **_options(betas=None if betas is None else [float(b) for b in np.ravel(betas)],
                                          fit_shape=fit_shape, stage1_frames=stage1_frames, **options)}
    obs = np.ascontiguousarray(targets[:, list(cols)])
    native = _native.start_fit_joints(model._m, obs, list(ids), opts)
    unmapped = [n for n in names if n not in joint_map]

    def finish(d):
        errors = d["residuals"]
        per = {n: {"mean_mm": s["mean"], "median_mm": s["median"], "max_mm": s["max"]}
               for n, s in ((n, _stats_mm(errors[:, k])) for k, n in enumerate(mapped))}
        s2 = d["stage2_seconds"]
        timings = {"stage1_s": d["stage1_seconds"], "stage2_s": s2, "frames": obs.shape[0],
                   "frames_per_s": obs.shape[0] / s2 if s2 > 0 else float("inf")}
        return JointFit(d["betas"], d["poses"], d["transl"], errors, list(mapped),
                        [model.joint_names[i] for i in ids], per, unmapped, d["flags"], d.get("stage1"),
                        timings)

    return FitJob(native, finish)


def fit_joints(model: Model, targets, names, joint_map, *, fit_shape: bool = True,
               stage1_frames: int = 12, **options) -> JointFit:
    """Fit ``model`` to joint positions ``targets`` (F, N, 3) metres in model coordinates.

    ``names`` name the N targets; ``joint_map`` maps target name → model joint (name or index);
    unmapped targets are ignored. Stage I solves the shape (bone lengths) on ``stage1_frames``
    frames unless ``fit_shape=False``. Returns per-frame, per-joint errors.
    """
    return start_fit_joints(model, targets, names, joint_map, fit_shape=fit_shape,
                            stage1_frames=stage1_frames, **options).result()
