"""Body models: the Python face of ``hoikit-core``'s ``BodyModel`` (docs/api.md)."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from . import _native

ModelError = _native.NativeModelError
ModelError.__doc__ = "A model or data file is missing, malformed or of the wrong kind (a ValueError)."

_ROT_WIDTH = {"aa": (3,), "matrix": (3, 3), "6d_row": (6,), "6d_col": (6,)}


def _f32(a, name: str) -> np.ndarray | None:
    if a is None:
        return None
    arr = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def open_body_assets_dir() -> Path:
    """The bundled CC0 MakeHuman assets the open body is built from."""
    return Path(__file__).parent / "data" / "body_model"


@functools.lru_cache(maxsize=1)
def open_body() -> "Model":
    """The open default body (CC0, no licence needed), kind ``"open"``."""
    assets = open_body_assets_dir()
    if not (assets / "makehuman_base.obj").is_file():
        raise ModelError(f"{assets}: the open-body assets are missing; reinstall hoikit or run scripts/dev_build.sh")
    return Model(_native.NativeModel.open_body(str(assets)))


def load_model(path, kind: str | None = None) -> "Model":
    """Load an SMPL-X / MANO / hoikit ``.npz`` model, a legacy MANO/SMPL-X ``.pkl`` (chumpy), or
    ``"open"`` for the open body."""
    if str(path) == "open":
        return open_body()
    return Model(_native.NativeModel.load(str(Path(path)), kind or "any"))


class Model:
    """A linear-blend-skinning body model (SMPL-X, MANO, the open body). See docs/api.md."""

    def __init__(self, native):
        self._m = native

    def __repr__(self):
        return f"<hoikit.Model {self.kind} V={self.num_vertices} J={self.num_joints} from {self.path}>"

    kind = property(lambda s: s._m.kind)
    path = property(lambda s: s._m.source)
    num_vertices = property(lambda s: s._m.num_vertices)
    num_joints = property(lambda s: s._m.num_joints)
    num_faces = property(lambda s: s._m.num_faces)
    num_betas = property(lambda s: s._m.num_betas)
    num_expression = property(lambda s: s._m.num_expression)
    num_pose_correctives = property(lambda s: s._m.num_pose_correctives)
    #: "amx-bf16x3", "f32-avx512" or "f32-sgemm": the pose-corrective kernel of batched forward
    #: calls (HOIKIT_LBS_KERNEL=f32 or =sgemm, set before the model loads, forces f32).
    lbs_kernel = property(lambda s: s._m.lbs_kernel)
    joint_names = property(lambda s: s._m.joint_names)
    parents = property(lambda s: s._m.parents)
    faces = property(lambda s: s._m.faces)
    v_template = property(lambda s: s._m.v_template)
    shapedirs = property(lambda s: s._m.shapedirs)
    exprdirs = property(lambda s: s._m.exprdirs)
    posedirs = property(lambda s: s._m.posedirs)
    weights = property(lambda s: s._m.weights)
    j_regressor = property(lambda s: s._m.j_regressor)

    def has_hand_pca(self, side: str) -> bool:
        return self._m.has_hand_pca(side)

    def hand_components(self, side: str) -> np.ndarray:
        return self._m.hand_components(side)

    def hand_mean(self, side: str) -> np.ndarray:
        return self._m.hand_mean(side)

    def shaped_vertices(self, betas=None, expression=None) -> np.ndarray:
        return self._m.shaped_vertices(_f32(betas, "betas"), _f32(expression, "expression"))

    def joints_rest(self, betas=None) -> np.ndarray:
        return self._m.joints_rest(_f32(betas, "betas"))

    def height(self, betas=None) -> float:
        return float(self._m.height(_f32(betas, "betas")))

    def with_template(self, mesh_path) -> "Model":
        """A copy whose v_template comes from a mesh (GRAB personal templates, ``.ply``)."""
        return Model(self._m.with_template(str(mesh_path)))

    def forward(self, pose, rot: str = "aa", betas=None, expression=None, transl=None, correctives: bool = True):
        """Posed vertices (N,V,3) and joints (N,J,3); unbatched pose gives unbatched output."""
        if rot not in _ROT_WIDTH:
            raise ValueError(f"unknown rotation form {rot!r}; use one of {sorted(_ROT_WIDTH)}")
        pose = _f32(pose, "pose")
        tail = _ROT_WIDTH[rot]
        unbatched = pose.ndim == 1 + len(tail)
        if unbatched:
            pose = pose[None]
        if pose.ndim != 2 + len(tail) or pose.shape[2:] != tail or pose.shape[1] != self.num_joints:
            raise ValueError(f"pose for rot={rot!r} must have shape (N, {self.num_joints}, {', '.join(map(str, tail))}), got {pose.shape}")
        verts, joints = self._m.forward(
            pose, rot, _f32(betas, "betas"), _f32(expression, "expression"), _f32(transl, "transl"), correctives
        )
        return (verts[0], joints[0]) if unbatched else (verts, joints)

    def subset(self, ids, betas=None, correctives: bool = True) -> "Subset":
        """The vertices ``ids`` at fixed ``betas``, posed with their gradient (``Subset``)."""
        return Subset(self, ids, betas, correctives)

    def full_pose(self, global_orient=None, *args, use_pca=True, num_pca_comps=6, flat_hand_mean=False, **parts):
        """Full axis-angle pose (N,J,3) as smplx's SMPLX.forward / MANO.forward assemble it."""
        opts = dict(use_pca=use_pca, num_pca_comps=num_pca_comps, flat_hand_mean=flat_hand_mean)
        if self.kind == "mano":
            names = ["hand_pose"]
        else:
            names = ["body_pose", "jaw_pose", "leye_pose", "reye_pose", "left_hand_pose", "right_hand_pose"]
        parts.update(zip(names, args))
        unknown = set(parts) - set(names)
        if unknown:
            raise TypeError(f"unknown pose parts {sorted(unknown)} for a {self.kind} model")
        arrays = {k: _f32(v, k) for k, v in dict(global_orient=global_orient, **parts).items() if v is not None}
        n = max([a.shape[0] for a in arrays.values() if a.ndim == 2], default=1)
        if self.kind == "mano":
            return self._m.mano_full_pose(n, arrays.get("global_orient"), arrays.get("hand_pose"), **opts)
        return self._m.smplx_full_pose(n, **arrays, **opts)

    def info(self) -> dict:
        return {
            "kind": self.kind,
            "path": self.path,
            "vertices": self.num_vertices,
            "faces": self.num_faces,
            "joints": self.num_joints,
            "joint_names": self.joint_names,
            "parents": self.parents.tolist(),
            "betas": self.num_betas,
            "expression": self.num_expression,
            "pose_correctives": self.num_pose_correctives,
            "hand_pca": [s for s in ("left", "right") if self.has_hand_pca(s)],
            "height_m": round(self.height(), 4),
        }

    def save(self, path) -> None:
        """Write an SMPL-X-layout ``.npz`` (readable by ``load_model`` and numpy)."""
        dirs = np.concatenate([self.shapedirs, self.exprdirs], axis=2)
        arrays = dict(
            v_template=self.v_template,
            f=self.faces.astype(np.uint32),
            shapedirs=dirs,
            J_regressor=self.j_regressor,
            weights=self.weights,
            kintree_table=np.stack([self.parents, np.arange(self.num_joints)]).astype(np.int64),
            joint_names=np.array(self.joint_names),
            hoikit_kind=np.array([self.kind]),
            hoikit_num_betas=np.array([self.num_betas]),
        )
        if self.num_pose_correctives:
            arrays["posedirs"] = self.posedirs
        for side, tag in (("left", "l"), ("right", "r")):
            if not self.has_hand_pca(side):
                continue
            if self.kind == "mano":  # MANO files hold one unsuffixed hand and say which
                tag, arrays["hoikit_side"] = "", np.array([side])
            arrays[f"hands_components{tag}"] = self.hand_components(side)
            arrays[f"hands_mean{tag}"] = self.hand_mean(side)
        np.savez_compressed(path, **arrays)


class Subset:
    """A few vertices of a model at fixed shape, posed in f64 with their reverse-mode gradient:
    ``forward(poses, transl)`` → (F, n, 3) and ``gradient(poses, dL/dv)`` → (dL/dposes (F, J, 3),
    dL/dtransl (F, 3)), poses in axis-angle. What gradient-based pose optimisation needs."""

    def __init__(self, model: "Model", ids, betas=None, correctives: bool = True):
        ids = np.asarray(ids).ravel()
        if ids.size and (not np.issubdtype(ids.dtype, np.integer) or ids.min() < 0):
            raise ValueError("ids must be non-negative vertex numbers")
        b = [] if betas is None else [float(x) for x in np.ravel(betas)]
        self.ids = ids.astype(np.int64)
        self._s = _native.Subset(model._m, b, [int(i) for i in ids], correctives)

    def forward(self, poses, transl) -> np.ndarray:
        return self._s.forward(np.ascontiguousarray(poses, np.float64), np.ascontiguousarray(transl, np.float64))

    def gradient(self, poses, grad) -> tuple[np.ndarray, np.ndarray]:
        return self._s.gradient(np.ascontiguousarray(poses, np.float64), np.ascontiguousarray(grad, np.float64))
