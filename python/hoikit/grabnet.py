"""GrabNet (thesis ch. 3; official-models.md §2): right-hand grasps for a new object, from the
official checkpoints, on the CPU.

The object is prepared as the official inference does (§2.4): scaled down when its farthest
vertex is beyond 30 cm, centred on its bounding box, and 10 000 of its surface points are
encoded against GrabNet's 4096-point basis (BPS distances). CoarseNet's decoder turns latent
draws into MANO grasps; RefineNet then refines each three times, the MANO hand posed and its 778
vertices measured against the object points before each step after the first.

GrabNet's basis (`bps.npz`) is not reproducible from a seed (official-models.md §5.1): it comes
from the user's GrabNet download, verified by its md5, with the two checkpoints and a MANO
right-hand model.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import checkpoints, nets

OBJECT_POINTS = 10_000
OBJECT_SEED = 100
MAX_RADIUS_M = 0.3  # larger objects are taken to be in other units and scaled down
SCALED_RADIUS_M = 0.08
REFINE_ITERATIONS = 3
LATENT = 16


class GrabNetError(ValueError):
    """GrabNet cannot run: a missing or wrong file, a degenerate mesh."""


@dataclass
class Assets:
    coarse: nets.CoarseNet
    refine: nets.RefineNet
    basis: np.ndarray  # (4096, 3)
    mano: object  # a hoikit MANO right-hand Model


def find_mano(folder) -> Path:
    """MANO_RIGHT (.npz or .pkl) in ``folder`` or its ``mano/`` or ``models/`` sub-folder."""
    root = Path(folder).expanduser()
    for sub in ("", "mano", "models", "mano/models"):
        for ext in (".npz", ".pkl"):
            if (root / sub / f"MANO_RIGHT{ext}").is_file():
                return root / sub / f"MANO_RIGHT{ext}"
    raise GrabNetError(f"{root}: no MANO_RIGHT.npz or .pkl here or in mano/ (GrabNet poses the MANO right hand; "
                       "download it from https://mano.is.tue.mpg.de, or pass --mano)")


def load_assets(folder, mano, verify_md5: bool = True) -> Assets:
    """The GrabNet files from a checkpoints folder and a MANO right-hand model (a Model or path).
    ``verify_md5=False`` accepts another basis file than the official one (tests)."""
    from . import load_model

    items = checkpoints.verified_items(folder, "GrabNet", verify_md5, GrabNetError)
    model = mano if hasattr(mano, "forward") else load_model(mano)
    if model.kind != "mano" or model.num_vertices != 778:
        raise GrabNetError(f"GrabNet needs the MANO right hand (778 vertices); got {model.kind} with {model.num_vertices}")
    with np.load(items["bps.npz"].path, allow_pickle=False) as z:
        basis = np.asarray(z["basis"], np.float32).reshape(-1, 3)
    if basis.shape != (4096, 3):
        raise GrabNetError(f"{items['bps.npz'].path}: the basis has shape {basis.shape}, GrabNet needs (4096, 3)")
    return Assets(nets.load("grabnet_coarsenet", items["coarsenet.pt"].path),
                  nets.load("grabnet_refinenet", items["refinenet.pt"].path), basis, model)


def prepare_object(vertices, faces) -> tuple[np.ndarray, np.ndarray, float]:
    """(points (10 000, 3) on the surface, centre, scale) as GrabNet's inference prepares a new
    object: ``object_local = (v − centre) / scale``. Points are the vertices when there are
    enough (sampled as NumPy's seed 100 draws them), else uniform samples of the triangles."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.all(np.isfinite(v)):
        raise GrabNetError("the object needs at least 3 finite vertices (V, 3)")
    far = float(np.sqrt(np.einsum("ij,ij->i", v, v).max()))
    scale = far / SCALED_RADIUS_M if far > MAX_RADIUS_M else 1.0
    centre = (v.min(axis=0) + v.max(axis=0)) / 2
    local = (v - centre) / scale
    degenerate = GrabNetError("the object's mesh is degenerate (no triangle has an area)")
    if len(local) >= OBJECT_POINTS:
        if not _areas(v, f).sum() > 0:
            raise degenerate
        return local[nets.sample_ids(len(local), OBJECT_POINTS, OBJECT_SEED)], centre, scale
    try:
        return nets.surface_samples(local, f, OBJECT_POINTS, OBJECT_SEED), centre, scale
    except ValueError:
        raise degenerate from None


def _areas(v, f) -> np.ndarray:
    if not len(f):
        return np.zeros(0)
    a, b, c = (v[f[:, k]].T for k in range(3))
    e1, e2 = b - a, c - a
    cross = (e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0])
    return 0.5 * np.sqrt(cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2)


def _rotmats(pose_6d) -> np.ndarray:
    """(B, 96) GrabNet column 6D → (B, 16, 3, 3)."""
    return nets.rot6d_to_matrix(np.asarray(pose_6d).reshape(-1, 16, 6), "column")


def _posed(assets: Assets, rotmats, trans, index: nets.PointIndex) -> tuple[np.ndarray, np.ndarray]:
    """The MANO hands (S, 778, 3) and each vertex's distance to the object points (S, 778)."""
    verts, _ = assets.mano.forward(rotmats.astype(np.float32), rot="matrix", transl=trans.astype(np.float32))
    return verts, index.distances(verts)


def grasps(vertices, faces, assets: Assets, samples: int = 10, seed: int | None = None) -> dict:
    """``samples`` right-hand grasps of the object, in the frame GrabNet sees it in: the object's
    vertices ``(v − object_centre) / object_scale`` (scale 1 unless it was over 30 cm, then in
    other units). Returns MANO ``global_orient`` (S, 3, 3), ``hand_pose`` (S, 15, 3, 3), ``transl``
    (S, 3), ``aa`` (S, 16, 3), the hands' ``vertices`` (S, 778, 3), the same before refinement
    (``coarse_*``), each hand's ``contact_m`` (its vertices' smallest distance to the object),
    the object's ``object_centre`` and ``object_scale``, and the time of each stage."""
    from . import rotations

    if samples < 1:
        raise GrabNetError(f"samples must be at least 1, got {samples}")
    started = time.perf_counter()
    points, centre, scale = prepare_object(vertices, faces)
    index = nets.PointIndex(points)  # the object's points: the BPS encoding and every refinement step
    bps = index.distances(assets.basis)[None]
    z = np.random.RandomState(seed).normal(size=(samples, LATENT)).astype(np.float32)
    t0 = time.perf_counter()
    out = assets.coarse.decode(z, np.repeat(bps, samples, axis=0))
    pose, trans = out["pose_6d"], out["trans"]
    coarse = _rotmats(pose), trans.copy()
    t1 = time.perf_counter()
    for _ in range(REFINE_ITERATIONS):
        r = _rotmats(pose)
        _, h2o = _posed(assets, r, trans, index)
        out = assets.refine.refine_step(h2o, r[:, 1:], r[:, 0], trans)
        pose, trans = out["pose_6d"], out["trans"]
    final = _rotmats(pose)
    verts, h2o = _posed(assets, final, trans, index)
    t2 = time.perf_counter()
    return {"global_orient": final[:, 0], "hand_pose": final[:, 1:], "transl": trans, "vertices": verts,
            "aa": rotations.matrix_to_aa(final.reshape(-1, 3, 3).astype(np.float32)).reshape(samples, 16, 3),
            "coarse_global_orient": coarse[0][:, 0], "coarse_hand_pose": coarse[0][:, 1:], "coarse_transl": coarse[1],
            "contact_m": h2o.min(axis=1), "object_centre": centre, "object_scale": scale,
            "seconds": {"prepare": round(t0 - started, 4), "coarsenet": round(t1 - t0, 4),
                        "refinenet": round(t2 - t1, 4), "total": round(t2 - started, 4)}}
