"""Motion sequences: GRAB (object arrays read by hoikit's safe pickle reader, never by
``np.load(allow_pickle=True)``), AMASS / SMPL-X ``.npz``, and frame-rate resampling.

GRAB and AMASS worlds are Z-up, metres; poses are in the SMPL-X joint order (55 joints).
GRAB rigid objects use the row-vector convention ``v_world = v_mesh @ Rodrigues(aa) + transl``;
``object_rotations()`` returns the equivalent column-convention matrices ``R = Rodrigues(aa).T``.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import _native
from ._model import Model, ModelError, _f32, load_model, open_body

SMPLX_JOINT_NAMES: list[str] = list(_native.smplx_joint_names())


def _frames(frames, n: int):
    """An index for numpy: all frames, one frame (kept as a length-1 axis), a slice or indices."""
    if frames is None:
        return slice(None)
    if isinstance(frames, (int, np.integer)):
        if not -n <= frames < n:
            raise IndexError(f"frame {frames} is out of range for {n} frames")
        return [int(frames)]
    return frames


def _model(model, kind: str) -> Model:
    m = model if isinstance(model, Model) else load_model(model, kind=kind)
    if m.kind != kind:
        raise ValueError(f"a {kind} model is needed, got a {m.kind} model")
    return m


@dataclass
class GrabSubject:
    """``body``, ``lhand`` or ``rhand``: per-frame parameters and the personal template."""
    params: dict
    vtemp: str
    vtemp_path: Path | None
    template: np.ndarray | None


@dataclass
class GrabRigid:
    """``object`` or ``table``: ``params`` (transl, global_orient) and the mesh."""
    params: dict
    mesh: str
    mesh_path: Path | None
    vertices: np.ndarray | None
    faces: np.ndarray | None


@dataclass
class GrabContact:
    body: np.ndarray    # (T, body vertices) int32, > 0 = in contact
    object: np.ndarray  # (T, object vertices) int32, k > 0 = touching SMPL-X joint k-1


def _subject(d) -> GrabSubject:
    return GrabSubject(d["params"], d["vtemp"], d["vtemp_path"] and Path(d["vtemp_path"]), d["template"])


def _rigid(d, mesh_key) -> GrabRigid:
    return GrabRigid(d["params"], d[mesh_key], d["mesh_path"] and Path(d["mesh_path"]), d["vertices"], d["faces"])


class GrabSequence:
    """A GRAB sequence (official-models.md §6). Attributes mirror the file's keys."""

    def __init__(self, d: dict):
        self.path = d["path"]
        self.gender, self.sbj_id = d["gender"], d["sbj_id"]
        self.obj_name, self.motion_intent = d["obj_name"], d["motion_intent"]
        self.framerate, self.n_frames, self.n_comps = d["framerate"], d["n_frames"], d["n_comps"]
        self.body, self.lhand, self.rhand = (_subject(d[k]) for k in ("body", "lhand", "rhand"))
        self.object = _rigid(d["object"], "object_mesh")
        self.table = _rigid(d["table"], "table_mesh")
        self.contact = GrabContact(d["contact"]["body"], d["contact"]["object"])

    def __repr__(self):
        return f"<hoikit.GrabSequence {self.sbj_id} {self.obj_name}_{self.motion_intent} T={self.n_frames} from {self.path}>"

    num_frames = property(lambda s: s.n_frames)
    rate = property(lambda s: s.framerate)

    def _rigid_part(self, part: GrabRigid, frames):
        if part.vertices is None:
            raise ModelError(f"{self.path}: read without meshes; use read_grab(path) to load them")
        idx = _frames(frames, self.n_frames)
        return part.params["global_orient"][idx], part.params["transl"][idx]

    def object_vertices(self, frames=None) -> np.ndarray:
        """World vertices (F,V,3) of the object, GRAB's row-vector transform."""
        orient, transl = self._rigid_part(self.object, frames)
        return _native.grab_rigid_vertices(self.object.vertices, _f32(orient, "global_orient"), _f32(transl, "transl"))

    def table_vertices(self, frames=None) -> np.ndarray:
        orient, transl = self._rigid_part(self.table, frames)
        return _native.grab_rigid_vertices(self.table.vertices, _f32(orient, "global_orient"), _f32(transl, "transl"))

    def object_rotations(self, frames=None) -> np.ndarray:
        """(F,3,3) column-convention rotations: ``v_world = R @ v_mesh + object.params['transl']``."""
        orient = self.object.params["global_orient"][_frames(frames, self.n_frames)]
        return _native.grab_rigid_rotations(_f32(orient, "global_orient"))

    def table_rotations(self, frames=None) -> np.ndarray:
        orient = self.table.params["global_orient"][_frames(frames, self.n_frames)]
        return _native.grab_rigid_rotations(_f32(orient, "global_orient"))

    # ------------------------------------------------------------------ body and hands

    def _template(self, part: GrabSubject) -> Path:
        if part.vtemp_path is None:
            raise ModelError(f"{self.path}: read without meshes; use read_grab(path) to load the templates")
        return part.vtemp_path

    def body_model(self, model) -> Model:
        """An SMPL-X model (a Model or a path; GRAB uses the subject's gender) with this subject's template."""
        return _model(model, "smplx").with_template(self._template(self.body))

    def body_full_pose(self, model, frames=None) -> np.ndarray:
        """(F,55,3) as GRAB builds it: ``n_comps`` hand PCA components, ``flat_hand_mean=False``."""
        p = {k: v[_frames(frames, self.n_frames)] for k, v in self.body.params.items()}
        return _model(model, "smplx").full_pose(
            p["global_orient"], p["body_pose"], jaw_pose=p["jaw_pose"], leye_pose=p["leye_pose"],
            reye_pose=p["reye_pose"], left_hand_pose=p["left_hand_pose"],
            right_hand_pose=p["right_hand_pose"], num_pca_comps=self.n_comps, flat_hand_mean=False)

    def body_vertices(self, model, frames=None):
        """``(verts (F,V,3), joints (F,55,3))`` of the body in GRAB's world."""
        m = self.body_model(model)
        idx = _frames(frames, self.n_frames)
        p = self.body.params
        return m.forward(self.body_full_pose(m, frames), expression=p["expression"][idx], transl=p["transl"][idx])

    def _hand(self, side: str) -> GrabSubject:
        if side not in ("left", "right"):
            raise ValueError(f"side must be 'left' or 'right', not {side!r}")
        return self.lhand if side == "left" else self.rhand

    def hand_model(self, side: str, mano) -> Model:
        """A MANO model of that side (a Model or a path) with this subject's hand template."""
        m = _model(mano, "mano")
        if not m.has_hand_pca(side):
            raise ValueError(f"{m.path}: not a {side}-hand MANO model")
        return m.with_template(self._template(self._hand(side)))

    def hand_full_pose(self, side: str, mano, frames=None) -> np.ndarray:
        """(F,16,3) as GRAB builds it: ``n_comps`` PCA components, ``flat_hand_mean=True``."""
        p = self._hand(side).params
        idx = _frames(frames, self.n_frames)
        return _model(mano, "mano").full_pose(p["global_orient"][idx], p["hand_pose"][idx],
                                             num_pca_comps=self.n_comps, flat_hand_mean=True)

    def hand_vertices(self, side: str, mano, frames=None):
        """``(verts (F,778,3), joints (F,16,3))`` of the MANO hand in GRAB's world."""
        m = self.hand_model(side, mano)
        transl = self._hand(side).params["transl"][_frames(frames, self.n_frames)]
        return m.forward(self.hand_full_pose(side, m, frames), transl=transl)


def read_grab(path, meshes: bool = True) -> GrabSequence:
    """Read a GRAB ``.npz``; with ``meshes``, also its templates and object/table meshes."""
    return GrabSequence(_native.grab_read(str(path), meshes))


@dataclass
class AmassSequence:
    """An AMASS-style sequence in SMPL-X joint order (SMPL-H hands moved to joints 25–54)."""
    path: str
    full_pose: np.ndarray  # (N,55,3) axis-angle
    trans: np.ndarray      # (N,3) metres
    betas: np.ndarray
    rate: float
    gender: str
    model_type: str        # "smplx" or "smplh"
    num_frames: int
    body_kind: str = ""    # hoikit fits record the body their betas belong to ("open", "smplx")

    def resampled(self, rate: float) -> "AmassSequence":
        """The same motion at another frame rate (slerp for rotations, linear for trans)."""
        pose = resample_aa(self.full_pose, self.rate, rate)
        return replace(self, full_pose=pose, trans=resample_linear(self.trans, self.rate, rate),
                       rate=float(rate), num_frames=len(pose))


def read_amass(path) -> AmassSequence:
    arrays = _native.amass_read(str(path))  # validates the file first: errors name it
    return AmassSequence(path=str(path), body_kind=_hoikit_body(path), **arrays)


def _hoikit_body(path) -> str:
    """The `hoikit_body` entry written by `hoikit fit`, or "" (a plain string array: no pickle)."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return str(npz["hoikit_body"]) if "hoikit_body" in npz.files else ""
    except (ValueError, OSError, zipfile.BadZipFile):
        return ""


def resample_aa(poses, src_rate: float, dst_rate: float) -> np.ndarray:
    """(N,J,3) axis-angle at ``src_rate`` → (M,J,3) at ``dst_rate``: target frame k is the
    shortest-path slerp of the source at time k/dst_rate (clamped to the source range)."""
    return _native.resample_aa(_f32(poses, "poses"), float(src_rate), float(dst_rate))


def resample_quat(quats, src_rate: float, dst_rate: float) -> np.ndarray:
    """(N,J,4) unit quaternions (w,x,y,z) → (M,J,4), as ``resample_aa``."""
    return _native.resample_quat(_f32(quats, "quaternions"), float(src_rate), float(dst_rate))


def resample_linear(values, src_rate: float, dst_rate: float) -> np.ndarray:
    """(N, ...) values (translations, markers) → (M, ...) by linear interpolation."""
    return _native.resample_linear(_f32(values, "values"), float(src_rate), float(dst_rate))


def resample_frame_count(n: int, src_rate: float, dst_rate: float) -> int:
    """Frames at ``dst_rate`` that fit in ``n`` frames at ``src_rate``."""
    return _native.resample_frame_count(int(n), float(src_rate), float(dst_rate))


# ---------------------------------------------------------------------------------- inspect


def _npz_keys(path) -> set[str]:
    try:
        with zipfile.ZipFile(path) as z:
            return {n.removesuffix(".npy") for n in z.namelist()}
    except (zipfile.BadZipFile, OSError) as e:
        raise ModelError(f"{path}: not a valid .npz archive ({e})") from None


def _frame_summary(pose, transl, model: Model, index: int) -> dict:
    _, joints = model.forward(pose[None], transl=transl[None])
    p = joints[0]
    ok = np.isfinite(p).all(axis=1)
    bbox = [p[ok].min(0).tolist(), p[ok].max(0).tolist()] if ok.any() else None
    return {"index": index, "valid": int(ok.sum()), "bbox": bbox,
            "points": {n: (xyz.tolist() if v else None) for n, xyz, v in zip(SMPLX_JOINT_NAMES, p, ok)}}


def inspect(path, frame: int | None = None, model=None) -> dict:
    """The ``hoikit inspect`` description of an AMASS or GRAB ``.npz``. With ``frame``, that frame's
    55 joint positions, posed on ``model`` (a Model or path) or else on the open body."""
    keys = _npz_keys(path)
    if "poses" in keys:
        s = read_amass(path)
        info = {"kind": "amass", "frames": s.num_frames, "rate": s.rate, "gender": s.gender,
                "model_type": s.model_type}
        pose, transl, subjects = s.full_pose, s.trans, []
    elif {"body", "object"} <= keys:
        g = read_grab(path, meshes=False)
        info = {"kind": "grab", "frames": g.n_frames, "rate": g.framerate, "gender": g.gender,
                "object": g.obj_name, "motion_intent": g.motion_intent}
        pose, transl, subjects = g.body.params["fullpose"].reshape(-1, 55, 3), g.body.params["transl"], [g.sbj_id]
    else:
        raise ModelError(f"{path}: neither an AMASS (poses) nor a GRAB (body, object) sequence")
    info.update(units="m", labels=SMPLX_JOINT_NAMES, subjects=subjects)
    if frame is not None:
        n = len(pose)
        if not 0 <= frame < n:
            raise ModelError(f"{path}: frame {frame} is outside 0..{n - 1}")
        m = open_body() if model is None else (model if isinstance(model, Model) else load_model(model))
        info["model"] = "open" if model is None else (m.path or m.kind)
        info["frame"] = _frame_summary(pose[frame], transl[frame], m, frame)
    return info


# Z up (GRAB, AMASS) → Y up (the models' own axes): (x, y, z) → (x, z, −y), official-models.md §3.4.
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


def turn_body(aa, transl, rotation, root):
    """A body's (…, J, 3) axis-angle and (…, 3) translation turned by ``rotation`` about the world
    origin: the global orientation becomes R·R₀, the translation R·(t + J₀) − J₀ (J₀ the rest
    pelvis, about which SMPL-X turns)."""
    from . import rotations

    aa, transl = np.array(aa, np.float64), np.asarray(transl, np.float64)
    r0 = rotations.aa_to_matrix(aa[..., 0, :].astype(np.float32)).astype(np.float64)
    aa[..., 0, :] = rotations.matrix_to_aa((np.asarray(rotation) @ r0).astype(np.float32))
    return aa, (transl + root) @ np.asarray(rotation).T - root
