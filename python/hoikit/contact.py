"""GRAB contact annotation (thesis §2.4.5, Appendix A.2) over takes (docs/take-format.md).

A take is one body's motion plus one rigid object: a hoikit take ``.npz`` or a GRAB sequence.
``annotate(take)`` poses the body frame by frame in the Rust core (in chunks, so a long take never
holds all frames' vertices) and labels contact per frame: intersection rings for fingers that go
through the object, 4.5 mm proximity elsewhere. ``start(take)`` runs the same on a Rust thread
with progress and cancel (the Blender operator polls it).

Results (``Contacts``) keep per-frame vertex lists compressed; ``body_mask(f)``,
``object_labels(f)`` expand one frame. Object labels are GRAB's: 0 none, k = SMPL-X joint k−1.
Contact frames follow GRAB's rule: the object lifted ≥ 5 mm from its start and ≥ 50 body
vertices in contact; grasps are runs of contact frames.
"""
from __future__ import annotations

import csv
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _native
from ._model import Model, ModelError, _f32, load_model

CONTACT_DISTANCE: float = _native.CONTACT_DISTANCE
LIFT_DISTANCE: float = _native.LIFT_DISTANCE
MIN_CONTACT_VERTICES: int = _native.MIN_CONTACT_VERTICES
VOLUME_VOXEL: float = _native.VOLUME_VOXEL    # penetration volume column spacing, metres
FOOT_SLIDING: float = _native.FOOT_SLIDING    # metres per frame
TAKE_VERSION = 1
# Model coordinates (Y up) → Blender (Z up): (x, y, z) → (x, −z, y), as docs/api.md states.
BLENDER_AXES = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=np.float32)


def _faces(faces, what="faces") -> np.ndarray:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"{what} must have shape (F, 3), got {f.shape}")
    if f.size and (not np.issubdtype(f.dtype, np.integer) or f.min() < 0):
        raise ValueError(f"{what} must hold non-negative vertex numbers")
    return np.ascontiguousarray(f, dtype=np.uint32)


def _points(points, what) -> np.ndarray:
    p = _f32(points, what)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{what} must have shape (N, 3), got {p.shape}")
    return p


# ------------------------------------------------------------------------------------ takes


class Take:
    """A take read by the Rust core: body motion and the rigid object, in one world frame."""

    def __init__(self, native):
        self._t = native

    def __repr__(self):
        return f"<hoikit.Take {self.format} {self.object_name} F={self.num_frames} from {self.path}>"

    path = property(lambda s: s._t.path)
    format = property(lambda s: s._t.format)            # "hoikit" or "grab"
    framerate = property(lambda s: s._t.framerate)
    num_frames = property(lambda s: s._t.num_frames)
    num_joints = property(lambda s: s._t.num_joints)
    template_path = property(lambda s: s._t.template_path)
    up_axis = property(lambda s: "yz"[s._t.up_axis - 1])
    warnings = property(lambda s: list(s._t.warnings))
    object_name = property(lambda s: s._t.object_name)
    poses = property(lambda s: s._t.poses)                # (F, J, 3) axis-angle, full pose
    trans = property(lambda s: s._t.trans)                # (F, 3)
    betas = property(lambda s: s._t.betas)
    expression = property(lambda s: s._t.expression)      # (F, E)
    object_vertices = property(lambda s: s._t.object_vertices)
    object_faces = property(lambda s: s._t.object_faces)
    object_rotations = property(lambda s: s._t.object_rotations)        # (F, 3, 3), v' = R v + t
    object_translations = property(lambda s: s._t.object_translations)  # (F, 3)
    object_heights = property(lambda s: s._t.object_heights)            # (F,) centroid height

    @property
    def model(self):
        """``"open"``, the model file (a Path), or for GRAB ``("gender", g)`` (no file named)."""
        kind, value = self._t.model
        return {"open": "open", "file": Path(value) if value else None, "gender": ("gender", value)}[kind]

    def resolve_model(self, model=None) -> Model:
        """``model`` (a Model, path or "open"), else the one the take names."""
        if isinstance(model, Model):
            return model
        if model is not None:
            return load_model(model)
        ref = self.model
        if isinstance(ref, tuple):
            raise ModelError(f"{self.path}: a GRAB sequence names no model file, only the gender "
                             f"'{ref[1]}'; pass the SMPL-X model (SMPLX_{str(ref[1]).upper()}.npz) or 'open'")
        return load_model(ref)


def read_take(path) -> Take:
    """A hoikit take ``.npz`` or a GRAB sequence (with its templates and meshes)."""
    return Take(_native.NativeTake.read(os.fspath(path)))


def write_take(path, *, model, poses, trans, object_rotations, object_translations, framerate,
               object_vertices=None, object_faces=None, object_mesh=None, object_node=None,
               object_name=None, betas=None, expression=None, model_template=None, up_axis="y") -> Path:
    """Write a hoikit take ``.npz`` (docs/take-format.md). ``model`` is "open" or a model file
    path (kept as given: relative paths are read relative to the take's folder). The object is
    embedded (``object_vertices`` + ``object_faces``) or referenced (``object_mesh`` path)."""
    poses = _f32(poses, "poses")
    frames = len(poses)
    if poses.ndim != 3 or poses.shape[2] != 3:
        raise ValueError(f"poses must have shape (F, J, 3), got {poses.shape}")
    arrays = {
        "hoikit_take": np.array(TAKE_VERSION), "model": np.array(str(model)),
        "framerate": np.array(float(framerate)), "poses": poses, "trans": _f32(trans, "trans"),
        "object_rotations": _f32(object_rotations, "object_rotations"),
        "object_translations": _f32(object_translations, "object_translations"),
        "up_axis": np.array(str(up_axis)),
    }
    if object_vertices is not None:
        arrays["object_vertices"] = _points(object_vertices, "object_vertices")
        arrays["object_faces"] = _faces(object_faces, "object_faces").astype(np.int32)
    elif object_mesh is not None:
        arrays["object_mesh"] = np.array(str(object_mesh))
        if object_node:
            arrays["object_node"] = np.array(str(object_node))
    else:
        raise ValueError("the take needs an object: object_vertices + object_faces, or object_mesh")
    optional = {"object_name": object_name, "model_template": model_template}
    arrays.update({k: np.array(str(v)) for k, v in optional.items() if v is not None})
    if betas is not None:
        arrays["betas"] = _f32(betas, "betas").reshape(-1)
    if expression is not None:
        arrays["expression"] = _f32(expression, "expression").reshape(frames, -1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:  # a handle keeps numpy from appending ".npz"
        np.savez(fh, **arrays)
    return path


def take_from_world(*, model, poses, trans, armature_world, object_vertices, object_faces,
                    object_world, framerate, betas=None, model_axes=BLENDER_AXES, up=(0.0, 0.0, 1.0),
                    name="scene", object_name="object") -> Take:
    """A take from a scene's per-frame world matrices (F, 4, 4) of the armature and the object.

    ``poses`` (F, J, 3) and ``trans`` (F, 3) are in model coordinates; ``model_axes`` maps them
    into the armature's own axes (Blender's by default). The object's mesh is in its own
    coordinates; its scale (constant over the frames) is applied to the mesh. ``model`` is "open"
    or a model file path (for the record)."""
    return Take(_native.NativeTake.from_world(
        str(name), str(model), float(framerate), _f32(poses, "poses"),
        _f32(np.zeros(0) if betas is None else np.ravel(betas), "betas"), _f32(trans, "trans"),
        _f32(model_axes, "model_axes"), _f32(armature_world, "armature_world"),
        _points(object_vertices, "object_vertices"), _faces(object_faces, "object_faces"),
        str(object_name), _f32(object_world, "object_world"), [float(x) for x in up]))


# ------------------------------------------------------------------------------ annotation


@dataclass
class Contacts:
    """A take's contact annotation and interaction metrics. Per-frame vertex lists are CSR:
    frame f's body contact vertices are ``body_indices[body_offsets[f]:body_offsets[f + 1]]``
    (likewise for the object, with ``object_labels_flat`` alongside ``object_indices``)."""
    num_frames: int
    body_vertices: int
    object_vertices: int
    body_offsets: np.ndarray
    body_indices: np.ndarray
    object_offsets: np.ndarray
    object_indices: np.ndarray
    object_labels_flat: np.ndarray
    body_heatmap: np.ndarray      # (V_body,) frames in contact per vertex
    object_heatmap: np.ndarray    # (V_object,)
    rings_found: np.ndarray       # (F,) intersection rings found / kept per frame
    rings_kept: np.ndarray
    lift: np.ndarray              # (F,) object centroid height above frame 0, metres
    lifted: np.ndarray            # (F,) bool
    contact_frames: np.ndarray    # (F,) bool: lifted and >= min_contact_vertices body vertices
    grasps: list                  # [(first, last)] runs of contact frames, inclusive
    penetration_vertices: np.ndarray  # (F,) body vertices inside the object
    penetration_max: np.ndarray       # (F,) their depths, metres (0 when none)
    penetration_mean: np.ndarray
    penetration_median: np.ndarray
    penetration_volume: np.ndarray    # (F,) cm³ inside both meshes
    foot_sliding: tuple               # (sliding frames, judged frames)
    reference: dict | None            # against the take's stored labels (GRAB's), if any
    warnings: list
    framerate: float = 0.0
    options: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)
    object_mesh_vertices: np.ndarray | None = field(default=None, repr=False)
    _native: object = field(default=None, repr=False)

    @classmethod
    def _from(cls, native, take: "Take", options: dict, source: dict) -> "Contacts":
        d = native.arrays()
        d["object_labels_flat"] = d.pop("object_labels")
        d["grasps"] = [tuple(map(int, g)) for g in d["grasps"]]
        d["foot_sliding"] = tuple(d["foot_sliding"])
        return cls(**d, framerate=take.framerate, options=options, source=source,
                   object_mesh_vertices=take.object_vertices, _native=native)

    @property
    def body_counts(self) -> np.ndarray:
        return np.diff(self.body_offsets).astype(np.int64)

    @property
    def object_counts(self) -> np.ndarray:
        return np.diff(self.object_offsets).astype(np.int64)

    def _span(self, offsets, frame):
        if not -self.num_frames <= frame < self.num_frames:
            raise IndexError(f"frame {frame} is out of range for {self.num_frames} frames")
        frame %= self.num_frames
        return slice(int(offsets[frame]), int(offsets[frame + 1]))

    def body_contact(self, frame: int) -> np.ndarray:
        """Body vertex numbers in contact at ``frame``."""
        return self.body_indices[self._span(self.body_offsets, frame)]

    def object_contact(self, frame: int) -> np.ndarray:
        return self.object_indices[self._span(self.object_offsets, frame)]

    def body_mask(self, frame: int) -> np.ndarray:
        mask = np.zeros(self.body_vertices, dtype=bool)
        mask[self.body_contact(frame)] = True
        return mask

    def object_mask(self, frame: int) -> np.ndarray:
        mask = np.zeros(self.object_vertices, dtype=bool)
        mask[self.object_contact(frame)] = True
        return mask

    def object_labels(self, frame: int) -> np.ndarray:
        """(V_object,) uint8 GRAB labels at ``frame``: 0 none, k = SMPL-X joint k − 1."""
        labels = np.zeros(self.object_vertices, dtype=np.uint8)
        span = self._span(self.object_offsets, frame)
        labels[self.object_indices[span]] = self.object_labels_flat[span]
        return labels

    @property
    def grasp_start(self) -> int | None:
        """First contact frame (None without one)."""
        return self.grasps[0][0] if self.grasps else None

    @property
    def release(self) -> int | None:
        """Last contact frame."""
        return self.grasps[-1][1] if self.grasps else None

    def compare(self, reference: "Contacts") -> dict:
        """Contact ratio and contact consistency against ``reference`` (an annotation of a take of
        the same length with the same object): ``contact_ratio``, ``contact_consistency_m``,
        ``grasp_frames``, ``grasp_frames_without_contact`` (metrics.rs definitions)."""
        return self._native.compare(reference._native, _points(self.object_mesh_vertices, "object vertices"))

    def metrics(self, reference: dict | None = None) -> dict:
        """Summary of the interaction metrics; ``reference`` (from ``compare``) overrides the
        comparison with the take's stored labels."""
        pen = self.penetration_vertices > 0
        sliding, judged = self.foot_sliding
        ref = reference if reference is not None else self.reference
        ref = ref or {}
        f64 = lambda a: a.astype(np.float64)  # noqa: E731
        return {
            "penetrating_frames": int(pen.sum()),
            "penetration_depth_max_m": float(self.penetration_max.max(initial=0.0)),
            "penetration_depth_mean_m": float(f64(self.penetration_mean[pen]).mean()) if pen.any() else 0.0,
            "penetration_depth_median_m": float(np.median(f64(self.penetration_median[pen]))) if pen.any() else 0.0,
            "penetration_volume_max_cm3": float(self.penetration_volume.max(initial=0.0)),
            "penetration_volume_mean_cm3": float(f64(self.penetration_volume).mean()) if self.num_frames else 0.0,
            "foot_sliding": sliding / judged if judged else None,
            "foot_sliding_frames": int(sliding), "foot_sliding_judged_frames": int(judged),
            "contact_ratio": ref.get("contact_ratio"),
            "contact_consistency_m": ref.get("contact_consistency_m"),
            "reference_grasp_frames": ref.get("grasp_frames"),
            "reference_grasp_frames_without_contact": ref.get("grasp_frames_without_contact"),
        }

    def report(self, reference: dict | None = None, reference_source=None) -> dict:
        """A JSON-ready report: settings, contact frames and grasps, every metric, and every
        per-frame series (docs/take-format.md, "Report")."""
        rate = self.framerate or 1.0
        series = lambda a: np.round(a.astype(np.float64), 9).tolist()  # noqa: E731
        if reference_source is None:
            reference_source = "stored labels" if self.reference is not None and reference is None else None
        return {
            "kind": "contacts", **self.source, "frames": self.num_frames, "framerate": self.framerate,
            "body_vertices": self.body_vertices, "object_vertices": self.object_vertices,
            "options": self.options,
            "contact_frame_count": int(self.contact_frames.sum()),
            "grasp_start": self.grasp_start, "release": self.release,
            "grasps": [{"start": s, "end": e, "start_s": s / rate, "end_s": e / rate} for s, e in self.grasps],
            "metrics": {**self.metrics(reference), "reference": reference_source},
            "per_frame": {
                "body_contacts": self.body_counts.tolist(), "object_contacts": self.object_counts.tolist(),
                "lift_m": series(self.lift), "lifted": self.lifted.tolist(),
                "contact_frame": self.contact_frames.tolist(),
                "rings_found": self.rings_found.tolist(), "rings_kept": self.rings_kept.tolist(),
                "penetration_vertices": self.penetration_vertices.tolist(),
                "penetration_max_m": series(self.penetration_max),
                "penetration_mean_m": series(self.penetration_mean),
                "penetration_median_m": series(self.penetration_median),
                "penetration_volume_cm3": series(self.penetration_volume),
            },
            "warnings": list(self.warnings),
        }

    def write_csv(self, path) -> Path:
        """One row per frame (``CSV_COLUMNS``): every per-frame series of the report."""
        return write_report_csv(self.report(), path)


CSV_COLUMNS = ("frame", "time_s", "body_contacts", "object_contacts", "lift_m", "lifted", "contact_frame",
               "rings_found", "rings_kept", "penetration_vertices", "penetration_max_m", "penetration_mean_m",
               "penetration_median_m", "penetration_volume_cm3")


def write_report_csv(report: dict, path) -> Path:
    """The per-frame series of a ``Contacts.report()`` as CSV, one row per frame (``CSV_COLUMNS``)."""
    rate = report.get("framerate") or 1.0
    per_frame = report["per_frame"]
    series = [per_frame[c] for c in CSV_COLUMNS[2:]]
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for f in range(report["frames"]):
            w.writerow([f, f"{f / rate:.6f}", *(int(v[f]) if isinstance(v[f], bool) else v[f] for v in series)])
    return path


# Colours (linear RGBA) of the contact colour attributes.
NO_CONTACT_COLOR = np.array([0.8, 0.8, 0.8, 1.0], np.float32)
CONTACT_COLOR = np.array([0.9, 0.02, 0.02, 1.0], np.float32)
_HEAT_LOW = np.array([1.0, 0.85, 0.1, 1.0], np.float32)


def mask_colors(mask) -> np.ndarray:
    """(V, 4) colours: ``CONTACT_COLOR`` where ``mask``, else ``NO_CONTACT_COLOR``."""
    mask = np.asarray(mask, bool)
    return np.where(mask[:, None], CONTACT_COLOR, NO_CONTACT_COLOR).astype(np.float32)


def heatmap_colors(counts) -> np.ndarray:
    """(V, 4) colours of per-vertex contact counts: grey for none, yellow (rare) to red (most
    frames, relative to the largest count)."""
    counts = np.asarray(counts, np.float64)
    top = counts.max(initial=0.0)
    t = np.sqrt(counts / top) if top > 0 else np.zeros_like(counts)
    heat = _HEAT_LOW + (CONTACT_COLOR - _HEAT_LOW) * t[:, None]
    return np.where((counts > 0)[:, None], heat, NO_CONTACT_COLOR).astype(np.float32)


def _options(epsilon, lift_distance, min_contact_vertices, correctives, voxel, foot_sliding) -> dict:
    return {"epsilon": float(epsilon), "lift_distance": float(lift_distance),
            "min_contact_vertices": int(min_contact_vertices), "correctives": bool(correctives),
            "voxel": float(voxel), "foot_sliding": float(foot_sliding)}


def _native_args(opts: dict) -> tuple:
    return (opts["epsilon"], opts["lift_distance"], opts["min_contact_vertices"])



def _source(take: Take, model: Model) -> dict:
    return {"take": take.path, "format": take.format, "model": model.path or model.kind,
            "object": take.object_name}


def annotate(take, model=None, *, epsilon=CONTACT_DISTANCE, lift_distance=LIFT_DISTANCE,
             min_contact_vertices=MIN_CONTACT_VERTICES, correctives=True, voxel=VOLUME_VOXEL,
             foot_sliding=FOOT_SLIDING, chunk_frames=256) -> Contacts:
    """Annotate every frame of ``take`` (a Take or a path); ``model`` as ``Take.resolve_model``.
    ``epsilon``, ``lift_distance``, ``voxel`` (penetration volume) and ``foot_sliding`` (per frame)
    are metres; ``chunk_frames`` bounds memory (frames posed at once)."""
    take = take if isinstance(take, Take) else read_take(take)
    m = take.resolve_model(model)
    opts = _options(epsilon, lift_distance, min_contact_vertices, correctives, voxel, foot_sliding)
    native = _native.contact_annotate_take(take._t, m._m, *_native_args(opts), int(chunk_frames),
                                           opts["correctives"], opts["voxel"], opts["foot_sliding"])
    return Contacts._from(native, take, opts, _source(take, m))


class ContactJob:
    """``annotate`` on a Rust thread: poll ``progress()``, ``cancel()``, then ``result()``."""

    def __init__(self, take: Take, model: Model, opts: dict, chunk_frames: int):
        self._take, self._model, self._opts = take, model, opts
        self._job = _native.NativeContactJob(take._t, model._m, *_native_args(opts), int(chunk_frames),
                                             opts["correctives"], opts["voxel"], opts["foot_sliding"])

    def progress(self) -> tuple[int, int]:
        """(frames done, frames in all)."""
        return self._job.progress()

    def cancel(self):
        self._job.cancel()

    def finished(self) -> bool:
        return self._job.finished()

    def result(self) -> Contacts | None:
        """Waits for the thread; ``None`` when it was cancelled."""
        native = self._job.result()
        if native is None:
            return None
        return Contacts._from(native, self._take, self._opts, _source(self._take, self._model))


def start(take, model=None, *, epsilon=CONTACT_DISTANCE, lift_distance=LIFT_DISTANCE,
          min_contact_vertices=MIN_CONTACT_VERTICES, correctives=True, voxel=VOLUME_VOXEL,
          foot_sliding=FOOT_SLIDING, chunk_frames=32) -> ContactJob:
    """``annotate`` on a Rust thread (returns at once)."""
    take = take if isinstance(take, Take) else read_take(take)
    opts = _options(epsilon, lift_distance, min_contact_vertices, correctives, voxel, foot_sliding)
    return ContactJob(take, take.resolve_model(model), opts, chunk_frames)


@dataclass
class FrameContact:
    body: np.ndarray           # body vertex numbers in contact
    object: np.ndarray         # object vertex numbers in contact
    object_labels: np.ndarray  # GRAB label of each (joint + 1)
    rings_found: int
    rings_kept: int
    warnings: list


def annotate_frame(body_vertices, body_faces, body_parts, object_vertices, object_faces,
                   epsilon=CONTACT_DISTANCE) -> FrameContact:
    """One frame, both meshes in one frame of reference; ``body_parts`` (V,) joint per vertex
    (``body_parts(model)``)."""
    parts = np.ascontiguousarray(body_parts, dtype=np.uint8)
    d = _native.contact_annotate_frame(_points(body_vertices, "body_vertices"), _faces(body_faces, "body_faces"),
                                       parts, _points(object_vertices, "object_vertices"),
                                       _faces(object_faces, "object_faces"), float(epsilon))
    return FrameContact(**d)


def body_parts(model: Model) -> np.ndarray:
    """(V,) uint8: the joint of largest skinning weight per vertex."""
    return _native.contact_vertex_parts(model._m)
