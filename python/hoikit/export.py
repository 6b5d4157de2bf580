"""Export without Blender: a take or a fit as glTF 2.0 binary (GLB, written by the Rust core) or
USD (UsdSkel, written through usd-core).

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

FORMATS = ("glb", "usd", "usdc", "usda")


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
    scene = scene_of(source, model)
    if fmt == "glb":
        return write_atomic(out, glb_bytes(scene, correctives))
    return _write_usd(scene, Path(out), correctives)


def _write_usd(scene: Scene, out: Path, correctives: bool) -> Path:
    """USD through a temporary file of the same suffix (USD picks the encoding from it)."""
    try:
        import pxr  # noqa: F401
    except ImportError:
        raise ExportError("USD export needs the usd-core package (pip install usd-core)") from None
    suffix = out.suffix if out.suffix in (".usd", ".usdc", ".usda") else ".usdc"
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp{suffix}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        usd_stage(scene, tmp, correctives)
        os.replace(tmp, out)
    except OSError as e:
        raise ExportError(f"{out}: cannot be written ({e.strerror or e})") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


# --------------------------------------------------------------------------------------- USD

def _joint_paths(model) -> list[str]:
    """UsdSkel joint tokens: each joint's path from the root ("pelvis/left_hip/…")."""
    paths = []
    for k, name in enumerate(model.joint_names):
        p = model.parents[k]
        paths.append(name if p < 0 else f"{paths[p]}/{name}")
    return paths


def _translation_matrix(t):
    from pxr import Gf

    m = Gf.Matrix4d(1.0)
    m.SetTranslateOnly(Gf.Vec3d(*map(float, t)))
    return m


def usd_stage(scene: Scene, path, correctives: bool = False):
    """The scene as a UsdSkel stage at ``path`` (Y up, metres, timeCodesPerSecond = the frame
    rate, time code = frame): a SkelRoot with the Skeleton, its SkelAnimation (local joint
    rotations, the root's translation J₀ + transl), the skinned body mesh (8 influences a vertex,
    renormalised, as in the GLB) and each object as a mesh under an Xform keyed per frame."""
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    from . import rotations

    model, frames = scene.model, len(scene.poses)
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(float(scene.framerate))
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(frames - 1)
    root = UsdSkel.Root.Define(stage, "/Scene")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Scene/Skeleton")
    rest = np.asarray(model.joints_rest(np.asarray(scene.betas, np.float32)), np.float64)
    offsets = np.array([rest[k] - (rest[p] if p >= 0 else 0.0) for k, p in enumerate(model.parents)])
    tokens = Vt.TokenArray(_joint_paths(model))
    skel.CreateJointsAttr(tokens)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([_translation_matrix(j) for j in rest]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([_translation_matrix(o) for o in offsets]))
    anim = UsdSkel.Animation.Define(stage, "/Scene/Skeleton/Motion")
    anim.CreateJointsAttr(tokens)
    quats = rotations.aa_to_quat(np.asarray(scene.poses, np.float32))  # (F, J, 4) w, x, y, z
    rot_attr, tra_attr = anim.CreateRotationsAttr(), anim.CreateTranslationsAttr()
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * model.num_joints))
    roots = np.asarray(model.parents) < 0
    for f in range(frames):
        rot_attr.Set(Vt.QuatfArray([Gf.Quatf(float(q[0]), Gf.Vec3f(*map(float, q[1:]))) for q in quats[f]]), f)
        t = offsets.copy()
        t[roots] += scene.trans[f]
        tra_attr.Set(Vt.Vec3fArray.FromNumpy(t.astype(np.float32)), f)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    _usd_body(stage, scene, skel, correctives)
    for name, v, faces, rots, trans in scene.objects:
        _usd_object(stage, name, v, faces, rots, trans)
    stage.GetRootLayer().Save()
    return stage


def _usd_body(stage, scene, skel, correctives):
    from pxr import UsdGeom, UsdSkel, Vt

    model = scene.model
    mesh = UsdGeom.Mesh.Define(stage, "/Scene/Body")
    shaped = model.shaped_vertices(np.asarray(scene.betas, np.float32))
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(shaped, np.float32)))
    faces = np.asarray(model.faces)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(faces.ravel().tolist()))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    joints, weights = _influences(model)
    binding.CreateJointIndicesPrimvar(False, joints.shape[1]).Set(Vt.IntArray(joints.ravel().tolist()))
    binding.CreateJointWeightsPrimvar(False, weights.shape[1]).Set(Vt.FloatArray(weights.ravel().tolist()))
    if not correctives or not model.num_pose_correctives:
        return
    from . import rotations

    dirs = np.asarray(model.posedirs)  # (V, 3, P)
    names = [f"Pose{k:03d}" for k in range(dirs.shape[2])]
    targets = []
    for k, name in enumerate(names):
        shape = UsdSkel.BlendShape.Define(stage, mesh.GetPath().AppendChild(name))
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(dirs[:, :, k], np.float32)))
        targets.append(shape.GetPath())
    binding.CreateBlendShapesAttr(Vt.TokenArray(names))
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Scene/Skeleton/Motion"))
    anim.CreateBlendShapesAttr(Vt.TokenArray(names))
    weights_attr = anim.CreateBlendShapeWeightsAttr()
    features = rotations.pose_features(rotations.aa_to_matrix(np.asarray(scene.poses, np.float32)))
    for f, row in enumerate(features):
        weights_attr.Set(Vt.FloatArray(row.astype(np.float32).tolist()), f)


def _influences(model):
    """Each vertex's 8 largest weights, renormalised (the GLB's rule): (V, 8) joints and weights."""
    w = np.asarray(model.weights, np.float64)
    order = np.argsort(-w, axis=1)[:, :8]
    top = np.take_along_axis(w, order, axis=1)
    top = top / np.maximum(top.sum(axis=1, keepdims=True), 1e-12)
    return order.astype(np.int32), top.astype(np.float32)


def _usd_object(stage, name, vertices, faces, rotations_, translations):
    from pxr import Gf, UsdGeom, Vt

    safe = "".join(c if c.isalnum() or c == "_" else "_" for c in str(name)) or "object"
    xform = UsdGeom.Xform.Define(stage, f"/Scene/{safe if safe[0].isalpha() else 'o_' + safe}")
    op = xform.AddTransformOp()
    for f, (r, t) in enumerate(zip(rotations_, translations)):
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = r, t
        op.Set(Gf.Matrix4d(m.T.tolist()), f)  # USD matrices are row-vector: the transpose
    mesh = UsdGeom.Mesh.Define(stage, xform.GetPath().AppendChild("Mesh"))
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(vertices, np.float32)))
    faces = np.asarray(faces)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(faces.ravel().tolist()))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
