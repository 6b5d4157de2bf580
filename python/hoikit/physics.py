"""Grasp stability on a real physics engine: the thesis' GRIP/GOAL protocol (Appendix C.1, §5.4)
over Bullet (pybullet, DIRECT mode, no GUI). See docs/physics.md.

One frame: the hand (or whole body) is a fixed concave triangle mesh (mass 0), the object a dynamic
rigid body placed exactly where its vertices are, its collision shape a convex decomposition
(pybullet's ``vhacd``, cached per object mesh; the mesh itself when it is convex) and its mass
``volume × density``. Gravity acts for ``steps`` steps of ``timestep``; the grasp is *stable* when
no object vertex moved ``threshold_m`` (1 mm) or more::

    r = physics.stability(hand_v, hand_f, obj_v, obj_f)          # one frame → StabilityResult
    s = physics.stability_over_frames(hand_v, hand_f, obj_v, obj_f, frames=grasp_frames)
    s.stable, s.stable_ratio, s.to_dict()

Positions are world coordinates in metres, hoikit's model axes (Y up, so gravity is −Y by default).
pybullet is imported on first use; without it every call raises an ImportError that says
``pip install pybullet==3.2.7``. Every connection is closed before a call returns.
"""
from __future__ import annotations

import contextlib
import hashlib
import math
import os
import sys
import tempfile
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

PYBULLET_REQUIREMENT = "pybullet==3.2.7"

# Defaults (docs/physics.md says why each one).
STEPS = 5  # thesis
THRESHOLD_M = 0.001  # thesis: "moves less than 1 mm"
GRAVITY = (0.0, -9.81, 0.0)  # model axes are Y up
TIMESTEP = 1.0 / 240.0  # Bullet's default step; the thesis gives none
DENSITY = 1000.0  # kg/m³, solid plastic/wood/water-filled; the thesis gives none
FRICTION = 9.0  # the prior methods' hand 3 × object 3 (Bullet multiplies them); the thesis gives none
RESTITUTION = 0.0
MARGIN_M = 1e-5  # collision margin of both shapes (pybullet's own 1 mm is the size of the verdict)
SOLVER_ITERATIONS = 150  # the prior methods' (pybullet's default is 50)
CONTACT_ERP = 0.2  # Baumgarte factor of contacts: penetration is what squeezes a static hand's grasp
MAX_PENETRATION_M = 0.01  # an object starting deeper than this inside the hand is not simulated
RIGID_TOLERANCE_M = 1e-4  # per-frame object vertices must be one rigid motion of the reference
VHACD_RESOLUTION = 100_000  # vhacd's own defaults, except concavity (pybullet passes 0.001)
VHACD_CONCAVITY = 0.001
VHACD_MAX_HULL_VERTICES = 64
PATCH_M = 0.015  # the fixed mesh is split into static patches this size (one contact manifold each)
SHELL_CELL_M = 0.006  # the side of a closed object's convex pieces near the hand (_shell)
SHELL_THICKNESS_M = 0.004  # how far they reach inwards (at most)
NEAR_M = 0.02  # fixed triangles this far from the object's box are left out of the simulation

_pb = None


class PhysicsError(RuntimeError):
    """pybullet failed (the message says at what); bad input raises ValueError instead."""


def available() -> bool:
    """Whether pybullet can be imported."""
    try:
        _pybullet()
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def _quiet():
    """Bullet and V-HACD print progress and warnings to the C stdout: keep them off hoikit's
    (JSON) stdout. vhacd's log file keeps its messages for error reports."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
        null = os.open(os.devnull, os.O_WRONLY)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        os.dup2(null, 1)
        yield
    finally:
        try:
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


def _pybullet():
    global _pb
    if _pb is None:
        try:
            with _quiet():
                import pybullet
        except ImportError as e:
            raise ImportError(f"hoikit.physics needs pybullet: pip install {PYBULLET_REQUIREMENT} "
                              f"(it is in requirements-dev.txt); importing it failed: {e}") from e
        _pb = pybullet
    return _pb


# ----------------------------------------------------------------------------------------------
# results

@dataclass(frozen=True)
class StabilityResult:
    """One frame's verdict. Lengths in metres, angles in degrees."""
    stable: bool  # displacement_m < threshold_m (False when the frame has a problem)
    displacement_m: float  # of the object's centre (mean of its vertices), as the prior methods measure; NaN if not simulated
    rotation_deg: float  # rotation angle of the simulated rigid motion; NaN if not simulated
    translation_m: float  # displacement of the centre of mass; NaN if not simulated
    penetration_m: float  # deepest initial overlap of the object's hulls with the hand (≥ 0)
    steps: int
    threshold_m: float
    problem: str | None = None  # why the frame was not simulated (e.g. deep penetration)
    max_vertex_displacement_m: float = float("nan")  # the farthest-moving vertex (a stricter reading)

    def to_dict(self) -> dict:
        nan = lambda x: None if not math.isfinite(x) else float(x)  # noqa: E731
        return {"stable": bool(self.stable), "displacement_mm": nan(self.displacement_m * 1e3),
                "rotation_deg": nan(self.rotation_deg), "translation_mm": nan(self.translation_m * 1e3),
                "max_vertex_displacement_mm": nan(self.max_vertex_displacement_m * 1e3),
                "penetration_mm": nan(self.penetration_m * 1e3), "steps": self.steps,
                "threshold_mm": self.threshold_m * 1e3, "problem": self.problem}


@dataclass(frozen=True)
class Decomposition:
    """The object's collision geometry and mass properties, in the coordinates of ``vertices``."""
    vertices: np.ndarray  # (O, 3) float64 reference vertices
    faces: np.ndarray  # (T, 3) int64
    method: str  # "convex" (its own hull), "shell" (closed: hulls per frame, _shell) or "vhacd" (open)
    hulls: tuple  # of (n_i, 3) float64 points: each collision hull is their convex hull
    closed: bool  # the (welded) mesh is closed and consistently oriented
    volume_m3: float
    centre: np.ndarray  # (3,) centre of mass
    axes: np.ndarray  # (3, 3) principal axes as columns (det +1)
    inertia_m5: np.ndarray  # (3,) principal moments per unit density (× density → kg m²)
    seconds: float  # time the decomposition took
    key: str = field(repr=False, default="")
    inner: np.ndarray | None = field(repr=False, default=None)  # "shell": each vertex moved inwards (_inward)

    @property
    def num_hulls(self) -> int:
        return len(self.hulls)


@dataclass(frozen=True)
class SequenceStability:
    """Per-frame verdicts of ``stability_over_frames``."""
    frames: np.ndarray  # (N,) int64 frame indices judged
    results: tuple  # N StabilityResult
    decomposition: Decomposition
    seconds_per_frame: float

    @property
    def stable(self) -> np.ndarray:
        return np.array([r.stable for r in self.results], dtype=bool)

    @property
    def displacement_m(self) -> np.ndarray:
        return np.array([r.displacement_m for r in self.results], dtype=np.float64)

    @property
    def stable_ratio(self) -> float:
        """Stable frames / judged frames (frames with a problem count as unstable); NaN if none."""
        return float(self.stable.mean()) if len(self.results) else float("nan")

    def to_dict(self) -> dict:
        return {"frames": [int(f) for f in self.frames], "stable": [bool(s) for s in self.stable],
                "stable_ratio": None if not self.results else self.stable_ratio,
                "displacement_mm": [r.to_dict()["displacement_mm"] for r in self.results],
                "rotation_deg": [r.to_dict()["rotation_deg"] for r in self.results],
                "penetration_mm": [r.to_dict()["penetration_mm"] for r in self.results],
                "problems": {str(int(f)): r.problem for f, r in zip(self.frames, self.results) if r.problem},
                "hulls": self.decomposition.num_hulls, "decomposition": self.decomposition.method}


# ----------------------------------------------------------------------------------------------
# input checks

def _vertices(v, what: str) -> np.ndarray:
    a = np.asarray(v)
    if a.dtype == object or not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
        raise ValueError(f"{what} must be a numeric array, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{what} must have shape (N, 3), got {a.shape}")
    if a.shape[0] == 0:
        raise ValueError(f"{what} is empty")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        raise ValueError(f"{what} holds NaN or inf ({int(bad.sum())} vertices, first at index {int(np.argmax(bad))})")
    return a


def _faces(f, n_vertices: int, what: str, vertices_name: str) -> np.ndarray:
    a = np.asarray(f)
    if a.size == 0:
        raise ValueError(f"{what} is empty: need at least one triangle")
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{what} must be triangles of shape (F, 3), got {a.shape}")
    if not np.issubdtype(a.dtype, np.integer):
        if np.issubdtype(a.dtype, np.floating) and np.isfinite(a).all() and (a == np.round(a)).all():
            a = a.astype(np.int64)
        else:
            raise ValueError(f"{what} must hold integer vertex indices, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.int64)
    lo, hi = int(a.min()), int(a.max())
    if lo < 0:
        raise ValueError(f"{what} holds a negative vertex index ({lo})")
    if hi >= n_vertices:
        raise ValueError(f"{what} refers to vertex {hi} but {vertices_name} has {n_vertices} vertices")
    return a


def _positive(x, what: str) -> float:
    x = float(x)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{what} must be a positive number, got {x}")
    return x


@dataclass(frozen=True)
class _Params:
    steps: int
    threshold_m: float
    gravity: tuple
    density: float
    friction: float
    timestep: float
    restitution: float
    margin_m: float
    solver_iterations: int
    contact_erp: float
    max_penetration_m: float


def _params(steps, threshold_m, gravity, density, friction, timestep, restitution, margin_m,
            solver_iterations, contact_erp, max_penetration_m) -> _Params:
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    g = np.asarray(gravity, dtype=np.float64)
    if g.shape != (3,) or not np.isfinite(g).all():
        raise ValueError(f"gravity must be 3 finite numbers (m/s²), got {gravity!r}")
    friction = float(friction)
    if not (math.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction must be ≥ 0, got {friction}")
    restitution = float(restitution)
    if not (0 <= restitution <= 1):
        raise ValueError(f"restitution must lie in [0, 1], got {restitution}")
    margin_m = float(margin_m)
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise ValueError(f"margin_m must be ≥ 0, got {margin_m}")
    if int(solver_iterations) != solver_iterations or solver_iterations < 1:
        raise ValueError(f"solver_iterations must be a positive integer, got {solver_iterations!r}")
    contact_erp = float(contact_erp)
    if not (0 <= contact_erp <= 1):
        raise ValueError(f"contact_erp must lie in [0, 1], got {contact_erp}")
    return _Params(int(steps), _positive(threshold_m, "threshold_m"), tuple(float(x) for x in g),
                   _positive(density, "density"), friction, _positive(timestep, "timestep"),
                   restitution, margin_m, int(solver_iterations), contact_erp,
                   _positive(max_penetration_m, "max_penetration_m"))


# ----------------------------------------------------------------------------------------------
# geometry

def _weld(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Faces over unique positions (seams of UV-split OBJ files share positions, not indices)."""
    _, inverse = np.unique(v, axis=0, return_inverse=True)
    return inverse.reshape(-1)[f]


def _closed_oriented(f: np.ndarray) -> bool:
    """Every directed edge appears once and its reverse once (a closed, oriented 2-manifold)."""
    nondeg = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[nondeg]
    if len(f) < 4:
        return False
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    code = e[:, 0] * n + e[:, 1]
    rev = e[:, 1] * n + e[:, 0]
    u, counts = np.unique(code, return_counts=True)
    if (counts != 1).any():
        return False
    return bool(np.isin(rev, u, assume_unique=False).all())


def _mass_properties(v: np.ndarray, f: np.ndarray):
    """(volume, centre, second moment about the centre) of a closed mesh, signed tetrahedra."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    o = v.mean(axis=0)  # about a nearby origin for accuracy
    a, b, c = a - o, b - o, c - o
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    vol6 = det.sum()
    volume = vol6 / 6.0
    if abs(volume) < 1e-300:
        return 0.0, o, np.zeros((3, 3))
    centre = (det[:, None] * (a + b + c)).sum(axis=0) / (4.0 * vol6)
    s = a + b + c
    # ∫ x xᵀ over each tetrahedron (0, a, b, c) = det/120 (a aᵀ + b bᵀ + c cᵀ + s sᵀ)
    cov = np.einsum("i,ij,ik->jk", det, a, a) + np.einsum("i,ij,ik->jk", det, b, b) \
        + np.einsum("i,ij,ik->jk", det, c, c) + np.einsum("i,ij,ik->jk", det, s, s)
    cov /= 120.0
    if volume < 0:
        volume, cov = -volume, -cov
    cov_c = cov - volume * np.outer(centre, centre)
    return float(volume), centre + o, cov_c


def _principal(volume: float, cov_c: np.ndarray):
    from .spatial import principal_axes
    inertia = np.trace(cov_c) * np.eye(3) - cov_c
    w, axes = principal_axes(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    floor = 1e-12 * max(float(w.max()), 1e-300)
    return np.maximum(w, floor), axes


def _locally_convex(v: np.ndarray, f: np.ndarray, tol: float) -> bool:
    """Closed, oriented mesh: every edge's far vertex lies behind the other face's plane, and the
    surface is one sphere (χ = 2). Then the mesh bounds a convex body."""
    nondeg = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[nondeg]
    n_v = len(np.unique(f))
    n_e = 3 * len(f) // 2
    if n_v - n_e + len(f) != 2:
        return False
    normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(normals, axis=1)
    ok = length > 0
    normals[ok] /= length[ok, None]
    signed = np.einsum("ij,ij->i", v[f[:, 0]] - v[f].reshape(-1, 3).mean(0), normals).sum()
    if signed < 0:
        normals = -normals
    n = int(f.max()) + 1
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    opp = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    face = np.tile(np.arange(len(f)), 3)
    code = e[:, 0] * n + e[:, 1]
    order = np.argsort(code)
    rev = e[:, 1] * n + e[:, 0]
    pos = np.searchsorted(code[order], rev)
    pos = np.clip(pos, 0, len(code) - 1)
    other = order[pos]
    if not (code[other] == rev).all():
        return False
    # far vertex of the neighbouring face, measured against this face's plane
    d = np.einsum("ij,ij->i", v[opp[other]] - v[e[:, 0]], normals[face])
    return bool((d[ok[face]] <= tol).all())


def _quat_from_matrix(R: np.ndarray) -> tuple:
    """(x, y, z, w) as pybullet wants it."""
    m = R
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s
    q = np.asarray(q, dtype=np.float64)
    return tuple(float(x) for x in q / np.linalg.norm(q))


def _matrix_from_quat(q) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _kabsch(ref: np.ndarray, x: np.ndarray):
    """R, t, max residual with x ≈ R ref + t (same vertex order)."""
    cr, cx = ref.mean(axis=0), x.mean(axis=0)
    h = (ref - cr).T @ (x - cx)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = cx - R @ cr
    resid = float(np.linalg.norm(ref @ R.T + t - x, axis=1).max())
    return R, t, resid


# ----------------------------------------------------------------------------------------------
# decomposition (cached)

_CACHE: "OrderedDict[str, Decomposition]" = OrderedDict()
_CACHE_SIZE = 16


def clear_cache() -> None:
    """Forget every cached decomposition (and the shell pieces' text)."""
    _CACHE.clear()
    _LINES.clear()


def _read_obj_parts(path: str) -> list:
    """[(vertices (n, 3), triangles (m, 3))] per ``o`` group of vhacd's output."""
    verts, groups = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("o ") or not groups and line.startswith(("v ", "f ")):
                groups.append([])
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                groups[-1].append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    pts = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    parts = []
    for tris in groups:
        tris = np.asarray(tris, dtype=np.int64).reshape(-1, 3)
        if len(tris) < 4:
            continue
        used, local = np.unique(tris, return_inverse=True)
        parts.append((pts[used], local.reshape(-1, 3)))
    return parts


def _write_obj(path: str, v: np.ndarray, f: np.ndarray) -> None:
    with open(path, "w") as fh:
        fh.write("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in v))
        fh.write("".join(f"f {a} {b} {c}\n" for a, b, c in f + 1))


def _run_vhacd(pb, v, f, resolution, concavity, max_hull_vertices) -> list:
    with tempfile.TemporaryDirectory(prefix="hoikit-vhacd-") as d:
        src, dst, log = (os.path.join(d, n) for n in ("in.obj", "out.obj", "log.txt"))
        _write_obj(src, v, f)
        cid = pb.connect(pb.DIRECT)
        if cid < 0:
            raise PhysicsError("pybullet could not open a DIRECT connection for vhacd")
        try:
            pb.vhacd(src, dst, log, resolution=int(resolution), concavity=float(concavity),
                     maxNumVerticesPerCH=int(max_hull_vertices), physicsClientId=cid)
        except pb.error as e:
            raise PhysicsError(f"pybullet's vhacd failed on the object ({len(f)} triangles): {e}") from e
        finally:
            pb.disconnect(physicsClientId=cid)
        if not os.path.exists(dst):
            raise PhysicsError(f"pybullet's vhacd wrote no decomposition for the object ({len(f)} triangles)")
        hulls = _read_obj_parts(dst)
    if not hulls:
        raise PhysicsError(f"pybullet's vhacd found no convex hulls for the object ({len(f)} triangles)")
    return hulls


def decompose(object_vertices, object_faces, *, resolution: int = VHACD_RESOLUTION,
              concavity: float = VHACD_CONCAVITY, max_hull_vertices: int = VHACD_MAX_HULL_VERTICES
              ) -> Decomposition:
    """The object's collision hulls and mass properties, in the frame its vertices are given in,
    cached per mesh (faces and exact vertices): a convex mesh is its own hull; otherwise pybullet's
    ``vhacd`` decomposes it. Raises ValueError for bad or zero-volume meshes, PhysicsError when
    vhacd fails."""
    v = _vertices(object_vertices, "object_vertices")
    f = _faces(object_faces, len(v), "object_faces", "object_vertices")
    return _decompose(v, f, int(resolution), float(concavity), int(max_hull_vertices))


def _decompose(v, f, resolution, concavity, max_hull_vertices) -> Decomposition:
    """The decomposition of exactly these vertices. The same mesh moved is decomposed anew: the
    simulation runs in the decomposition's frame, and a verdict must depend on its own input alone,
    not on where the same mesh was met earlier in the process."""
    h = hashlib.sha1(f.tobytes())
    h.update(np.ascontiguousarray(v).tobytes())
    h.update(f"{len(v)} {resolution} {concavity} {max_hull_vertices}".encode())
    key = h.hexdigest()
    d = _CACHE.get(key)
    if d is None:
        d = _CACHE[key] = _build_decomposition(v, f, resolution, concavity, max_hull_vertices, key)
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    _CACHE.move_to_end(key)
    return d


def _refit(hull_v: np.ndarray, hull_f: np.ndarray, points: np.ndarray, index, origin: np.ndarray,
           tol: float) -> np.ndarray:
    """A vhacd hull moved onto the object's surface.

    V-HACD 2 builds its hulls from voxels, so they stand up to a voxel (~1 mm on a 20 cm object)
    proud of the surface. The refitted hull is that of the object's own vertices inside the vhacd
    hull (or within ``tol`` of it) and of the vhacd hull's vertices, each one that lies outside the
    object moved to its closest point on the surface ("shrink-wrap"; those inside stay: they lie
    on the cuts between hulls)."""
    a, b, c = hull_v[hull_f[:, 0]], hull_v[hull_f[:, 1]], hull_v[hull_f[:, 2]]
    n = np.cross(b - a, c - a)
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 0
    n, a = n[ok] / ln[ok, None], a[ok]
    flip = np.einsum("ij,ij->i", n, hull_v.mean(axis=0) - a) > 0
    n[flip] = -n[flip]
    offset = np.einsum("ij,ij->i", n, a)
    inside = np.ones(len(points), dtype=bool)
    for k in range(0, len(n), 64):
        inside &= (points @ n[k:k + 64].T - offset[k:k + 64] <= tol).all(axis=1)
    q = (hull_v - origin).astype(np.float32)
    out = index.signed_distances(q) > 0
    moved = hull_v.copy()
    if out.any():
        moved[out] = index.closest_points(q[out]).points.astype(np.float64) + origin
    sel = np.concatenate([points[inside], moved[np.isfinite(moved).all(axis=1)]])
    if len(sel) >= 4:
        sv = np.linalg.svd(sel - sel.mean(axis=0), compute_uv=False)
        if sv[-1] > 1e-6 * sv[0]:
            return sel
    return hull_v.copy()


def _hull_vertices(pb, hulls) -> tuple:
    """Each point set cut down to its hull's vertices (exact input points), so that a frame does
    not recompute hulls of thousands of points: Bullet's hull (btConvexHullComputer, which
    rounds at ~1e-5 of the hull's size) picks them, and each is snapped back to its input point."""
    out = []
    with _quiet():
        cid = pb.connect(pb.DIRECT)
        if cid < 0:
            raise PhysicsError("pybullet could not open a DIRECT connection")
        try:
            for h in hulls:
                try:
                    shape = pb.createCollisionShape(pb.GEOM_MESH, vertices=h.tolist(), physicsClientId=cid)
                    body = pb.createMultiBody(1.0, shape, physicsClientId=cid)
                    n, pts = pb.getMeshData(body, -1, physicsClientId=cid)
                except pb.error as e:
                    raise PhysicsError(f"pybullet could not build a convex hull of {len(h)} object points: {e}") from e
                pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
                if n < 4 or len(pts) < 4:
                    out.append(h)
                    continue
                pick = np.empty(len(pts), dtype=np.int64)
                for k in range(0, len(pts), 256):
                    d2 = ((pts[k:k + 256, None, :] - h[None, :, :]) ** 2).sum(axis=2)
                    pick[k:k + 256] = d2.argmin(axis=1)
                out.append(h[np.unique(pick)])
        finally:
            pb.disconnect(physicsClientId=cid)
    return tuple(out)


def _build_decomposition(v, f, resolution, concavity, max_hull_vertices, key) -> Decomposition:
    t0, inner = time.perf_counter(), None
    used = np.unique(f)
    spread = v[used] - v[used].mean(axis=0)
    size = float(np.ptp(v[used], axis=0).max())
    sv = np.linalg.svd(spread, compute_uv=False)
    if size == 0 or sv[-1] <= 1e-9 * max(sv[0], 1e-300) or sv[-1] / math.sqrt(len(used)) < 1e-7:
        raise ValueError("the object is degenerate: its vertices are (nearly) coplanar or coincide, "
                         "so it has no volume to simulate")
    fw = _weld(v, f)
    closed = _closed_oriented(fw)
    volume = 0.0
    if closed:
        volume, centre, cov = _mass_properties(v, f)
        if volume <= 1e-9 * size ** 3:
            raise ValueError(f"the object is degenerate: its closed mesh encloses {volume:.3g} m³")
    convex = closed and _locally_convex(v, fw, 1e-6 * size)
    if convex:
        hulls = (v[used].copy(),)
        method = "convex"
    elif closed:  # its collision shell is built per frame, where the hand is (_shell)
        hulls = ()
        method = "shell"
        inner = _inward(v, f, SHELL_THICKNESS_M)
    else:
        pb = _pybullet()
        with _quiet():
            parts = _run_vhacd(pb, v, f, resolution, concavity, max_hull_vertices)
        from .spatial import MeshIndex
        origin = v[used].mean(axis=0)
        index = MeshIndex((v - origin).astype(np.float32), f)
        tol = 0.01 * float(np.linalg.norm(np.ptp(v[used], axis=0)))
        hulls = tuple(_refit(hv, hf, v[used], index, origin, tol) for hv, hf in parts)
        method = "vhacd"
        if not closed:  # an open mesh has no inside: take the mass from the hulls
            vols, cents, covs = [], [], []
            for hv, hf in parts:
                vo, ce, co = _mass_properties(hv, hf)
                vols.append(vo), cents.append(ce), covs.append(co)
            volume = float(sum(vols))
            if volume <= 1e-9 * size ** 3:
                raise ValueError(f"the object is degenerate: its convex hulls enclose {volume:.3g} m³")
            centre = sum(vo * ce for vo, ce in zip(vols, cents)) / volume
            cov = sum(co + vo * np.outer(ce - centre, ce - centre) for vo, ce, co in zip(vols, cents, covs))
    hulls = _hull_vertices(_pybullet(), hulls) if hulls else hulls
    moments, axes = _principal(volume, cov)
    return Decomposition(vertices=v.copy(), faces=f.copy(), method=method, hulls=hulls,
                         closed=closed,
                         volume_m3=float(volume), centre=np.asarray(centre, dtype=np.float64),
                         axes=axes, inertia_m5=moments, seconds=time.perf_counter() - t0, key=key, inner=inner)


# ----------------------------------------------------------------------------------------------
# simulation

def _depth_in_closed(hand_v, hand_f, points, max_penetration_m: float) -> float:
    """How deep the object's vertices lie inside a closed hand/body mesh (0 for an open one, whose
    inside is undefined): Bullet only sees triangles, so an object wholly inside is caught here."""
    from .spatial import MeshIndex
    origin = hand_v.mean(axis=0)
    index = MeshIndex((hand_v - origin).astype(np.float32), hand_f)
    if not index.is_closed:
        return 0.0
    sd = index.signed_distances((points - origin).astype(np.float32), 4.0 * max_penetration_m)
    inside = sd < 0
    if not inside.any():
        return 0.0
    return float(-sd[inside].min())  # -inf distance (deeper than the search) gives inf


def _vertex_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = x[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    out = np.zeros_like(x)
    for k in range(3):
        np.add.at(out, faces[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


def _inward(x, faces, thick_m: float) -> np.ndarray:
    """Every vertex of a closed mesh moved up to ``thick_m`` inwards along its normal, halved down
    to ``thick_m`` / 8 where the object is thinner (the step must stay inside), NaN where even
    that leaves it: the inner corners of the shell's pieces."""
    from .spatial import MeshIndex
    origin = x.mean(axis=0)
    solid = MeshIndex((x - origin).astype(np.float32), faces)
    p, n = x - origin, _vertex_normals(x, faces)
    inner, step = np.full_like(p, np.nan), np.zeros(len(p))
    for t in (thick_m, thick_m / 2, thick_m / 4, thick_m / 8):
        for sign in (1.0, -1.0):  # the winding may be either way; the inside is where sd < 0
            q = p - sign * t * n
            ok = (step == 0) & (solid.signed_distances(q.astype(np.float32), 2 * t) <= -0.5 * t)
            inner[ok], step[ok] = q[ok], t
    return inner + origin


def _shell(x, faces, hand_v, hand_f, cell_m: float, inner: np.ndarray, near_m: float) -> list:
    """A closed object's surface near the hand as convex pieces: per ``cell_m`` cell, the hull of
    its triangles and of their corners moved inwards (``inner``, from ``_inward``).

    A convex decomposition of the whole object (V-HACD) bridges its concavities and stood up to
    9 mm proud of a power drill's handle, right where the fingers wrap. A shell of small pieces
    keeps the surface within a cell's sagitta (0.1 mm for 6 mm on a 35 mm radius), and is thick
    enough for the ≤ 2 mm the fingers may press in; the inward step shrinks where the object is
    thinner (it must stay inside). Only triangles within ``near_m`` of the hand can touch it in
    5 steps; the mass properties are the whole mesh's, from the decomposition."""
    from .spatial import MeshIndex
    origin = x.mean(axis=0)
    lo, hi = x.min(axis=0) - near_m, x.max(axis=0) + near_m
    hand = MeshIndex((hand_v - origin).astype(np.float32), hand_f, within=(lo - origin, hi - origin))
    centres = x[faces].mean(axis=1) - origin
    near = np.isfinite(hand.closest_points(centres.astype(np.float32), near_m).distances)
    if not near.any():
        return []
    pieces = []
    for ids, _ in _by_cell(faces[near], centres[near], cell_m):
        inside = inner[ids]
        pieces.append(np.concatenate([x[ids], inside[np.isfinite(inside).all(axis=1)]]))
    return pieces


def _by_cell(faces, centres, cell_m: float) -> list:
    """``faces`` grouped by the ``cell_m`` cell of their ``centres``, cells in lexicographic order:
    per cell (its vertices, sorted; its faces in their given order, as indices into those), what
    ``np.unique(cell_faces, return_inverse=True)`` gives, for all cells in one pass."""
    cell = np.floor(centres / cell_m).astype(np.int64)
    cell -= cell.min(axis=0)
    span = cell.max(axis=0) + 1
    # one integer per cell, in the cells' lexicographic order (np.unique over rows sorted the same,
    # a fifth of a physics check's time)
    _, label = np.unique((cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2], return_inverse=True)
    label = label.reshape(-1)
    order = np.argsort(label, kind="stable")
    faces, label = faces[order].astype(np.int64), label[order]
    n = int(faces.max()) + 1
    corner_label = np.repeat(label, 3)
    used, inverse = np.unique(corner_label * n + faces.reshape(-1), return_inverse=True)
    starts = np.searchsorted(used // n, np.arange(int(label[-1]) + 1))
    local = (inverse.reshape(-1) - starts[corner_label]).reshape(-1, 3)
    return list(zip(np.split(used % n, starts[1:]), np.split(local, np.flatnonzero(np.diff(label)) + 1)))


def _start_box(d: Decomposition, R, t) -> tuple:
    """The object's bounding box where it starts (world)."""
    x = d.vertices @ R.T + t
    return x.min(axis=0), x.max(axis=0)


def _patches(hand_v, hand_f, box, size_m: float, near_m: float):
    """The fixed mesh's triangles near the object, in patches of about ``size_m``.

    Bullet keeps at most 4 contact points per pair of bodies, so one hand mesh touching a convex
    object keeps 4 contacts, often all on one side of it, and the grasp's opposing contacts are
    dropped. One static body per patch gives each patch its own 4. Triangles farther than
    ``near_m`` from the object's starting box cannot be reached in 5 steps and are left out.
    """
    lo, hi = box[0] - near_m, box[1] + near_m
    # a triangle's box meets it where, per axis, a corner is above lo and a corner below hi
    above, below = hand_v >= lo, hand_v <= hi
    a, b, c = hand_f.T
    near = ((above[a] | above[b] | above[c]) & (below[a] | below[b] | below[c])).all(axis=1)
    faces = hand_f[near]
    if not len(faces):
        return
    for used, local in _by_cell(faces, hand_v[faces].mean(axis=1), size_m):
        yield hand_v[used], local


_LINES: "OrderedDict[bytes, str]" = OrderedDict()  # a shell piece's "v" lines, by its coordinates
_LINES_SIZE = 5_000  # a few kB each: a grasp search's pieces, not a whole session's


def _vertex_lines(h) -> str:
    """The OBJ "v" lines of one convex piece. A shell piece is the same in the object's frame from
    one check to the next wherever the hand stays near it (a grasp search, a take's frames), and
    its text was a tenth of a check's time."""
    h = np.ascontiguousarray(h, dtype=np.float64)
    key = h.tobytes()
    text = _LINES.get(key)
    if text is None:
        text = ("v %.12g %.12g %.12g\n" * len(h)) % tuple(h.ravel().tolist())
        _LINES[key] = text
        if len(_LINES) > _LINES_SIZE:
            _LINES.popitem(last=False)
    return text


class _Session:
    """One DIRECT connection; the object's hull file lives as long as it does."""

    def __init__(self):
        self.pb = _pybullet()
        self._dir = None
        self._files = {}
        self.cid = -1

    def __enter__(self):
        with _quiet():
            try:
                self.cid = self.pb.connect(self.pb.DIRECT)
            except self.pb.error as e:
                raise PhysicsError(f"pybullet could not open a DIRECT connection: {e}") from e
        if self.cid < 0:
            raise PhysicsError("pybullet could not open a DIRECT connection")
        return self

    def __exit__(self, *exc):
        try:
            if self.cid >= 0 and self.pb.isConnected(physicsClientId=self.cid):
                self.pb.disconnect(physicsClientId=self.cid)
        finally:
            self.cid = -1
            if self._dir is not None:
                self._dir.cleanup()
                self._dir = None
        return False

    def hull_file(self, key: str, local_hulls) -> str:
        path = self._files.get(key)
        if path is None:
            if self._dir is None:
                self._dir = tempfile.TemporaryDirectory(prefix="hoikit-physics-")
            path = os.path.join(self._dir.name, f"hulls{len(self._files)}.obj")
            parts, base = [], 1
            for i, h in enumerate(local_hulls):
                # pybullet builds each ``o`` group's hull from the vertices its faces use
                fan = np.stack([np.zeros(len(h) - 2, np.int64), np.arange(1, len(h) - 1),
                                np.arange(2, len(h))], axis=1) + base
                # one %-format per group: a line-by-line f-string took a third of a shell's build
                parts += [f"o hull_{i}\n", _vertex_lines(h),
                          ("f %d %d %d\n" * len(fan)) % tuple(fan.ravel().tolist())]
                base += len(h)
            with open(path, "w") as fh:
                fh.write("".join(parts))
            self._files[key] = path
        return path

    def call(self, what: str, fn, *args, **kwargs):
        try:
            return fn(*args, physicsClientId=self.cid, **kwargs)
        except self.pb.error as e:
            raise PhysicsError(f"pybullet failed while {what}: {e}") from e

    def frame(self, d: Decomposition, R, t, hand_v, hand_f, p: _Params) -> StabilityResult:
        # Simulated in the object's frame (hand and gravity turned into it): the verdict then
        # depends on the grasp alone, not on where in the world it is (the hand's patches and
        # the shell's cells are cut on a grid, and a world grid cut them differently as the
        # actor walked: one carried grasp moved 0.3-4.2 mm in 5 steps at eight places).
        # (A pose within float noise of none is left as is: a box resting flat on a floor has
        # four coplanar contacts, and 1e-16 of turn changes which ones Bullet keeps.)
        gravity = p.gravity
        if not (np.allclose(R, np.eye(3), rtol=0.0, atol=1e-12) and np.allclose(t, 0.0, rtol=0.0, atol=1e-12)):
            hand_v = (np.asarray(hand_v, np.float64) - t) @ R
            gravity = tuple(float(x) for x in np.asarray(R, np.float64).T @ np.asarray(p.gravity, np.float64))
            R, t = np.eye(3), np.zeros(3)
        pb, call = self.pb, self.call
        call("resetting the simulation", pb.resetSimulation)
        call("setting the engine parameters", pb.setPhysicsEngineParameter,
             fixedTimeStep=p.timestep, numSubSteps=0, numSolverIterations=p.solver_iterations,
             useSplitImpulse=0, contactERP=p.contact_erp, erp=p.contact_erp, frictionERP=p.contact_erp,
             enableConeFriction=1, deterministicOverlappingPairs=1, restitutionVelocityThreshold=0.0)
        call("setting gravity", pb.setGravity, *gravity)
        hands = []
        for pv, pf in _patches(hand_v, hand_f, _start_box(d, R, t), PATCH_M, NEAR_M):
            shape = call("building the hand's triangle mesh", pb.createCollisionShape, pb.GEOM_MESH,
                         vertices=pv.tolist(), indices=pf.reshape(-1).tolist(),
                         flags=pb.GEOM_FORCE_CONCAVE_TRIMESH)
            if shape < 0:
                raise PhysicsError("pybullet could not build the hand's triangle mesh")
            hand = call("creating the hand body", pb.createMultiBody, baseMass=0.0, baseCollisionShapeIndex=shape)
            call("setting the hand's contact properties", pb.changeDynamics, hand, -1,
                 lateralFriction=p.friction, restitution=p.restitution, rollingFriction=0.0,
                 spinningFriction=0.0, collisionMargin=p.margin_m)
            hands.append(hand)

        # the object in its principal frame: base pose = centre of mass, principal axes
        rot0 = R @ d.axes
        pos0 = R @ d.centre + t
        if d.method == "shell":
            world = _shell(d.vertices @ R.T + t, d.faces, hand_v, hand_f, SHELL_CELL_M, d.inner @ R.T + t, NEAR_M)
            local, key = [(h - pos0) @ rot0 for h in world], f"shell{len(self._files)}"
        else:
            local, key = [(h - d.centre) @ d.axes for h in d.hulls], d.key + str(id(d))
        if not local:  # no object surface near the hand: it touches nothing and falls
            shape = call("building the object's point", pb.createCollisionShape, pb.GEOM_SPHERE, radius=1e-4)
        elif d.method == "convex":
            shape = call("building the object's convex hull", pb.createCollisionShape, pb.GEOM_MESH,
                         vertices=local[0].tolist())
        else:
            shape = call("loading the object's convex pieces", pb.createCollisionShape,
                         pb.GEOM_MESH, fileName=self.hull_file(key, local))
        if shape < 0:
            raise PhysicsError("pybullet could not build the object's collision shape")
        mass = d.volume_m3 * p.density
        obj = call("creating the object body", pb.createMultiBody, baseMass=mass,
                   baseCollisionShapeIndex=shape, basePosition=pos0.tolist(),
                   baseOrientation=_quat_from_matrix(rot0))
        call("setting the object's dynamics", pb.changeDynamics, obj, -1, mass=mass,
             localInertiaDiagonal=(d.inertia_m5 * p.density).tolist(), lateralFriction=1.0,
             restitution=p.restitution, rollingFriction=0.0, spinningFriction=0.0,
             linearDamping=0.0, angularDamping=0.0, collisionMargin=p.margin_m,
             activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING)

        pts = [c for h in hands for c in (call("measuring the initial overlap", pb.getClosestPoints, obj, h, 0.0) or ())]
        pen = max([0.0] + [-float(c[8]) for c in pts])
        q = (d.vertices - d.centre) @ d.axes  # object vertices in the body frame
        x0 = q @ rot0.T + pos0
        pen = max(pen, _depth_in_closed(hand_v, hand_f, x0, p.max_penetration_m))
        if pen > p.max_penetration_m:
            nan = float("nan")
            depth = (f"more than {4 * p.max_penetration_m * 1e3:g} mm" if not math.isfinite(pen)
                     else f"{pen * 1e3:.1f} mm")
            return StabilityResult(False, nan, nan, nan, pen, p.steps, p.threshold_m,
                                   problem=f"the object starts {depth} inside the hand "
                                           f"(more than max_penetration_m = {p.max_penetration_m * 1e3:g} mm); "
                                           "not simulated")
        for _ in range(p.steps):
            call("stepping the simulation", pb.stepSimulation)
        pos1, q1 = call("reading the object's pose", pb.getBasePositionAndOrientation, obj)
        pos1 = np.asarray(pos1, dtype=np.float64)
        rot1 = _matrix_from_quat(q1)
        if not (np.isfinite(pos1).all() and np.isfinite(rot1).all()):
            raise PhysicsError("the simulation diverged (the object's pose is not finite)")
        x1 = q @ rot1.T + pos1
        centre = q.mean(axis=0)
        disp = float(np.linalg.norm(centre @ rot1.T + pos1 - (centre @ rot0.T + pos0)))
        rel = rot1 @ rot0.T
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1.0) / 2.0))))
        return StabilityResult(bool(disp < p.threshold_m), disp, angle, float(np.linalg.norm(pos1 - pos0)), pen,
                               p.steps, p.threshold_m,
                               max_vertex_displacement_m=float(np.linalg.norm(x1 - x0, axis=1).max()))


def stability(hand_vertices, hand_faces, object_vertices, object_faces, *, steps: int = STEPS,
              threshold_m: float = THRESHOLD_M, gravity=GRAVITY, density: float = DENSITY,
              friction: float = FRICTION, timestep: float = TIMESTEP, restitution: float = RESTITUTION,
              margin_m: float = MARGIN_M, solver_iterations: int = SOLVER_ITERATIONS,
              contact_erp: float = CONTACT_ERP, max_penetration_m: float = MAX_PENETRATION_M,
              vhacd_resolution: int = VHACD_RESOLUTION, rotation=None, translation=None) -> StabilityResult:
    """One frame: is the object held by the fixed hand under gravity? (docs/physics.md)

    hand_vertices (V, 3), hand_faces (F, 3): the hand or whole body, world metres, fixed.
    object_vertices (O, 3), object_faces (T, 3): the object where it is in this frame, or with
    ``rotation`` (3, 3) and ``translation`` (3,) its rest mesh, placed ``R @ v_rest + t``. The
    simulation runs in the frame the object's vertices are given in.
    Raises ValueError for bad input or an object starting deeper than ``max_penetration_m`` inside
    the hand; PhysicsError when pybullet fails; ImportError without pybullet.
    """
    # one frame: a (V, 3) hand and an (O, 3) object, not the sequences stability_over_frames takes
    hand_vertices, object_vertices = _vertices(hand_vertices, "hand_vertices"), _vertices(object_vertices, "object_vertices")
    seq = stability_over_frames(hand_vertices, hand_faces, object_vertices, object_faces, [0],
                                rotations=rotation, translations=translation, steps=steps,
                                threshold_m=threshold_m, gravity=gravity, density=density, friction=friction,
                                timestep=timestep, restitution=restitution, margin_m=margin_m,
                                solver_iterations=solver_iterations, contact_erp=contact_erp,
                                max_penetration_m=max_penetration_m, vhacd_resolution=vhacd_resolution)
    r = seq.results[0]
    if r.problem:
        raise ValueError(r.problem)
    return r


def stability_over_frames(hand_vertices, hand_faces, object_vertices, object_faces, frames=None, *,
                          rotations=None, translations=None, steps: int = STEPS,
                          threshold_m: float = THRESHOLD_M, gravity=GRAVITY, density: float = DENSITY,
                          friction: float = FRICTION, timestep: float = TIMESTEP,
                          restitution: float = RESTITUTION, margin_m: float = MARGIN_M,
                          solver_iterations: int = SOLVER_ITERATIONS, contact_erp: float = CONTACT_ERP,
                          max_penetration_m: float = MAX_PENETRATION_M,
                          vhacd_resolution: int = VHACD_RESOLUTION,
                          rigid_tolerance_m: float = RIGID_TOLERANCE_M) -> SequenceStability:
    """Per-frame verdicts over a sequence with one decomposition and one connection.

    hand_vertices: (F, V, 3) per frame, or (V, 3) for a hand that does not move.
    object_vertices: (F, O, 3) per frame (each one rigid motion of frame 0, within
    ``rigid_tolerance_m``), or the rest mesh (O, 3) with ``rotations`` (F, 3, 3) and
    ``translations`` (F, 3): ``v_world = R @ v_rest + t`` (hoikit.rigid's convention).
    frames: the frame indices to judge (e.g. the grasp frames); default all.
    A frame whose object starts deeper than ``max_penetration_m`` inside the hand is reported
    (``problem``, unstable) rather than raised. Other errors as ``stability``.
    """
    p = _params(steps, threshold_m, gravity, density, friction, timestep, restitution, margin_m,
                solver_iterations, contact_erp, max_penetration_m)
    rigid_tolerance_m = _positive(rigid_tolerance_m, "rigid_tolerance_m")
    hand = np.asarray(hand_vertices)
    obj = np.asarray(object_vertices)
    counts = {}
    if hand.ndim == 3:
        counts["hand_vertices"] = hand.shape[0]
    elif hand.ndim != 2:
        raise ValueError(f"hand_vertices must have shape (F, V, 3) or (V, 3), got {hand.shape}")
    posed = rotations is not None or translations is not None
    if posed:
        if obj.ndim != 2:
            raise ValueError(f"with rotations/translations, object_vertices is the rest mesh (O, 3), got {obj.shape}")
        rot = np.asarray(np.eye(3) if rotations is None else rotations, dtype=np.float64)
        tr = np.asarray(np.zeros(3) if translations is None else translations, dtype=np.float64)
        if rot.ndim == 2:
            rot = rot[None]
        if tr.ndim == 1:
            tr = tr[None]
        if rot.ndim != 3 or rot.shape[1:] != (3, 3):
            raise ValueError(f"rotations must have shape (F, 3, 3), got {rot.shape}")
        if tr.ndim != 2 or tr.shape[1] != 3:
            raise ValueError(f"translations must have shape (F, 3), got {tr.shape}")
        if rotations is not None and rot.shape[0] > 1:
            counts["rotations"] = rot.shape[0]
        if translations is not None and tr.shape[0] > 1:
            counts["translations"] = tr.shape[0]
        for name, a in (("rotations", rot), ("translations", tr)):
            bad = ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
            if bad.any():
                raise ValueError(f"{name} holds NaN or inf (frame {int(np.argmax(bad))})")
        err = np.abs(np.einsum("fij,fkj->fik", rot, rot) - np.eye(3)).max(axis=(1, 2))
        if (err > 1e-4).any() or (np.linalg.det(rot) < 0).any():
            raise ValueError(f"rotations must be proper rotation matrices (frame {int(np.argmax(err))} is not)")
    elif obj.ndim == 3:
        counts["object_vertices"] = obj.shape[0]
    elif obj.ndim == 2:
        pass  # a still object
    else:
        raise ValueError(f"object_vertices must have shape (F, O, 3) or (O, 3), got {obj.shape}")
    if len(set(counts.values())) > 1:
        raise ValueError("frame counts differ: " + ", ".join(f"{k} {n}" for k, n in counts.items()))
    n_frames = next(iter(counts.values()), 1)
    if frames is None:
        frames = np.arange(n_frames)
    else:
        frames = np.asarray(frames)
        if frames.dtype == bool:
            if frames.shape != (n_frames,):
                raise ValueError(f"a boolean frames mask must have {n_frames} entries, got {frames.shape}")
            frames = np.flatnonzero(frames)
        frames = frames.reshape(-1)
        if frames.size and not np.issubdtype(frames.dtype, np.integer):
            raise ValueError(f"frames must be integer indices, got dtype {frames.dtype}")
        frames = frames.astype(np.int64)
        if frames.size and (frames.min() < -n_frames or frames.max() >= n_frames):
            raise ValueError(f"frames must lie in [0, {n_frames}), got {int(frames.min())}..{int(frames.max())}")
        frames = np.where(frames < 0, frames + n_frames, frames)

    hand_f = None
    hv_fixed = None
    if hand.ndim == 2:
        hv_fixed = _vertices(hand, "hand_vertices")
        hand_f = _faces(hand_faces, len(hv_fixed), "hand_faces", "hand_vertices")
    else:
        if hand.shape[-1:] != (3,) or hand.shape[1] == 0:
            raise ValueError(f"hand_vertices must have shape (F, V, 3), got {hand.shape}")
        hand_f = _faces(hand_faces, hand.shape[1], "hand_faces", "hand_vertices")

    if posed:
        rest = _vertices(obj, "object_vertices")
        of = _faces(object_faces, len(rest), "object_faces", "object_vertices")
    else:
        rest = None
        n_obj = obj.shape[-2] if obj.ndim >= 2 else 0
        of = _faces(object_faces, n_obj, "object_faces", "object_vertices")

    _pybullet()
    # The simulation runs in one frame for the whole sequence: the rest mesh's, or the first frame's.
    reference = rest if posed else _vertices(obj if obj.ndim == 2 else obj[0], "object_vertices" if obj.ndim == 2
                                             else "object_vertices[0]")
    decomposition = _decompose(reference, of, int(vhacd_resolution), VHACD_CONCAVITY, VHACD_MAX_HULL_VERTICES)
    # Every pose goes through the rigid fit of the vertices to the reference, frame 0's too: a flat
    # box on a flat floor keeps different contacts under 1e-16 of turn (docs/physics.md, Limits),
    # so equal inputs must take the same computation.
    R0, t0 = _kabsch(decomposition.vertices, reference)[:2]
    if not len(frames):
        return SequenceStability(frames, (), decomposition, 0.0)
    results, t_sim = [], 0.0
    with _quiet(), _Session() as s:
        for fi in frames:
            fi = int(fi)
            hv = hv_fixed if hv_fixed is not None else _vertices(hand[fi], f"hand_vertices[{fi}]")
            if posed:
                Rf, tf = rot[fi if rot.shape[0] > 1 else 0], tr[fi if tr.shape[0] > 1 else 0]
                R, t = Rf @ R0, Rf @ t0 + tf
            elif obj.ndim == 2:
                R, t = R0, t0
            else:
                R, t, resid = _kabsch(reference, _vertices(obj[fi], f"object_vertices[{fi}]"))
                if resid > rigid_tolerance_m:
                    raise ValueError(f"object_vertices[{fi}] are not a rigid motion of frame 0's (they deviate "
                                     f"by {resid * 1e3:.3g} mm, more than rigid_tolerance_m = "
                                     f"{rigid_tolerance_m * 1e3:g} mm)")
            ts = time.perf_counter()
            results.append(s.frame(decomposition, R, t, hv, hand_f, p))
            t_sim += time.perf_counter() - ts
    return SequenceStability(frames, tuple(results), decomposition, t_sim / len(frames))
