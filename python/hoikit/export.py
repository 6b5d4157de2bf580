"""Export without Blender: a take or a fit as glTF 2.0 binary (GLB), written by the Rust core.

The body is a skinned mesh (its shaped rest vertices, one joint node per model joint with the
model's names, inverse bind matrices at the rest joints) with its motion as rotation keys per
joint and translation keys on the root; each object a mesh node with its rotation and
translation keys. glTF is Y up and in metres like the models, so a Y-up take goes out as it is; a
Z-up take (GRAB) is turned to Y up (the body about its rest pelvis, as SMPL-X turns). Key times
are frame / framerate. Pose correctives are optional morph targets (off by default). The file is
written under a temporary name and renamed, so a failed export never leaves a file that looks
complete.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _native
from ._model import Model, load_model

FORMATS = ("glb",)


class ExportError(ValueError):
    """The export cannot be made: a bad take, a missing model, an unwritable folder."""


@dataclass
class Scene:
    """What an export writes: a body's motion in model coordinates (Y up) and its objects."""
    model: Model
    name: str
    betas: np.ndarray
    poses: np.ndarray  # (F, J, 3) axis-angle
    trans: np.ndarray  # (F, 3)
    framerate: float
    objects: list  # [(name, vertices (N, 3), triangles (T, 3), rotations (F, 3, 3), translations (F, 3))]


def _y_up(model, betas, poses, trans, objects):
    """A Z-up scene turned to Y up: p' = (x, z, −y)."""
    from .motion import Z_UP_TO_Y_UP, turn_body

    root = np.asarray(model.joints_rest(np.asarray(betas, np.float32))[0], np.float64)
    poses, trans = turn_body(poses, trans, Z_UP_TO_Y_UP, root)
    turned = [(n, v, f, Z_UP_TO_Y_UP @ r, t @ Z_UP_TO_Y_UP.T) for n, v, f, r, t in objects]
    return poses, trans, turned


def scene_of(source, model=None) -> Scene:
    """The scene of a hoikit take or GRAB sequence (body and object), or of an AMASS-style fit
    ``.npz`` (the body only; ``model`` names its model file unless the fit is on the open body)."""
    from . import contact, motion

    try:
        take = contact.read_take(source)
    except (ValueError, OSError):
        take = None
    if take is not None:
        m = take.resolve_model(model)
        betas = np.zeros(0, np.float32) if take.model == "open" and m.kind != "open" else np.asarray(take.betas, np.float32)
        objects = [(take.object_name or "object", np.asarray(take.object_vertices), np.asarray(take.object_faces),
                    np.asarray(take.object_rotations, np.float64), np.asarray(take.object_translations, np.float64))]
        poses, trans = np.asarray(take.poses, np.float64), np.asarray(take.trans, np.float64)
        if take.up_axis == "z":
            poses, trans, objects = _y_up(m, betas, poses, trans, objects)
        return Scene(m, Path(str(source)).stem, betas, poses, trans, take.framerate, objects)
    seq = motion.read_amass(source)
    if model is None and seq.body_kind != "open":
        raise ExportError(f"{source}: a fit of the {seq.body_kind or seq.model_type} body names no model file; "
                          "pass the model (--model)")
    m = model if isinstance(model, Model) else load_model(model or "open")
    betas = np.asarray(seq.betas, np.float32)[:m.num_betas]
    return Scene(m, Path(str(source)).stem, betas, np.asarray(seq.full_pose), np.asarray(seq.trans), seq.rate, [])


def glb_bytes(scene: Scene, correctives: bool = False) -> bytes:
    f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
    objects = [(str(n), f32(v), [tuple(int(i) for i in t) for t in np.asarray(f, np.int64)], f32(np.reshape(r, (-1, 9))),
                f32(t)) for n, v, f, r, t in scene.objects]
    try:
        return _native.export_glb(scene.model._m, scene.name, [float(b) for b in np.ravel(scene.betas)],
                                  f32(scene.poses), f32(scene.trans), float(scene.framerate), objects, correctives)
    except ValueError as e:
        raise ExportError(str(e)) from None


def write_atomic(path, data: bytes) -> Path:
    """``data`` at ``path`` through a temporary file in the same folder, renamed when complete."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as e:
        raise ExportError(f"{path}: cannot be written ({e.strerror or e})") from None
    return path


def export(source, out, fmt: str | None = None, model=None, correctives: bool = False) -> Path:
    """Export a take or a fit to ``out`` (format from ``fmt`` or the suffix: ``glb``)."""
    fmt = (fmt or Path(out).suffix.lstrip(".")).lower()
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format '{fmt}' (one of {', '.join(FORMATS)})")
    return write_atomic(out, glb_bytes(scene_of(source, model), correctives))
