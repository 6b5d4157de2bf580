"""Prop swap (issue 11): move a captured grasp from the dummy prop onto a replacement mesh.

    result = swap.swap("take.npz", replacement_vertices, replacement_faces, align="principal")
    result.write("new_take.npz"); result.report   # per grasp frame and in total

Steps (docs/swap.md): per frame and hand, the hand's vertices within ``transfer_m`` of the dummy
and where on the dummy they touch (closest point, distance off its surface); that point mapped
through the alignment onto the replacement's surface and put back off it by the same distance
along the replacement's normal (a finger outside the dummy stays outside the replacement); the
hands of the grasp frames re-solved onto those targets in Rust, in parallel (no penetration,
joint limits, near the captured pose); the change ramped in and out around each grasp and
smoothed in time. The body, the arms and the frames away from the prop stay as captured.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import _native, contact, grasp, metrics, rotations
from .physics import _kabsch
from .spatial import MeshIndex, principal_axes

ALIGNMENTS = ("as_is", "principal", "bounds")
TRANSFERS = ("points", "patches")  # per vertex to its closest point, or per hand segment as one rigid patch
METHODS = ("solve", "grip")  # the hands re-solved onto the transferred contacts, or made by GRIP
PRESS_BAND_M = 0.0005  # a vertex this close to the dummy (or inside it) touched it: it may press
TRANSFER_M = 0.004  # hand vertices this close to the dummy carry a contact over (GRAB's ε is 4.5 mm)
CONTACT_M = grasp.CONTACT_M  # a digit within 2 mm of the prop touches it (the report)
REACHED_M = 0.003  # a transferred target counts as reached within 3 mm
# The transition from the captured hand to the solved one before a grasp (and back after it), and
# the Gaussian over the change inside a grasp (no jitter), in seconds: 10 and 2 frames at 30 fps.
# In frames they would make a 120 fps capture close its fingers four times as fast.
RAMP_S = 1.0 / 3.0
SMOOTH_SIGMA_S = 1.0 / 15.0
KEY_ROUNDS = 40  # rounds for each grasp's key frame (the others start from it)
MARGIN_M = 0.0006  # a grip whose probes all move less than this is taken at once (else the best of all)
MAX_DEPTH_M = 0.002  # the limit: a grip that takes the hand deeper is taken only when none stays within it
PATCH_ROUNDS = 4  # closest-point rounds that seat a segment's rigid contact patch on the replacement
PROBES = 7  # frames of each grasp judged per grip: its middle, and evenly to 2σ of the smoothing in from its ends
# Grips a swap can take, the least change first: (how deep the vertices that touched the dummy
# press into the replacement, how far inside the push-only rounds may leave any vertex), metres.
# With the physics check on, each grasp takes the first whose probe frames all hold (docs/swap.md).
GRIPS = ((0.0, 0.0012), (0.0003, 0.0012), (0.0006, 0.0012), (0.001, 0.0012), (0.0003, 0.0002), (0.0006, 0.0002))
PHYSICS_CHUNK = 8  # grasp frames per physics call (progress and cancel between calls)


class SwapError(ValueError):
    """Bad input to a swap (the message names the file or the problem)."""


@dataclass
class SwapResult:
    take: contact.Take
    poses: np.ndarray  # (F, J, 3) the take's poses with the hands re-solved
    replacement_vertices: np.ndarray  # (V, 3) in the dummy's frame (aligned)
    replacement_faces: np.ndarray
    grasp_frames: dict  # side -> (N,) frames where that hand holds the dummy
    report: dict = field(default_factory=dict)

    def write(self, path, replacement_name: str = "replacement") -> Path:
        t = self.take
        return contact.write_take(path, model=_model_ref(t), poses=self.poses, trans=t.trans,
                                  betas=t.betas if len(t.betas) else None, framerate=t.framerate,
                                  object_vertices=self.replacement_vertices, object_faces=self.replacement_faces,
                                  object_rotations=t.object_rotations, object_translations=t.object_translations,
                                  object_name=replacement_name, up_axis=t.up_axis)


def _model_ref(t: contact.Take) -> str:
    m = t.model
    return "open" if m == "open" else str(m)


# ---------------------------------------------------------------------------------- alignment

def _principal_axes(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = v.mean(axis=0)
    w, axes = principal_axes(np.cov((v - c).T))
    axes = axes[:, ::-1]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return c, axes


def _axis_turns():
    """The 24 rotations that map the coordinate axes onto each other (signed permutations, det +1)."""
    import itertools
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[list(perm), range(3)] = signs
            if np.linalg.det(m) > 0:
                yield m


def _surface_gap(v: np.ndarray, faces, dummy: np.ndarray) -> float:
    """Mean distance of the dummy's vertices to the surface of the mesh ``(v, faces)``."""
    return float(MeshIndex(v.astype(np.float32), faces).closest_points(dummy.astype(np.float32)).distances.mean())


def align(replacement, dummy, how: str = "as_is", offset=(0.0, 0.0, 0.0), replacement_faces=None) -> np.ndarray:
    """The replacement's vertices in the dummy's frame.

    ``as_is``: as given (the user placed it on the dummy); ``principal``: its centroid on the
    dummy's and its principal axes along the dummy's, of the 24 ways to pair them the one whose
    surface lies nearest the dummy's vertices (needs ``replacement_faces``); ``bounds``: its bounding box centred on the dummy's and scaled uniformly so that the
    longest sides match. ``offset`` (dummy frame, metres) is added last."""
    v = np.asarray(replacement, np.float64)
    d = np.asarray(dummy, np.float64)
    if how == "as_is":
        out = v.copy()
    elif how == "principal":
        cv, av = _principal_axes(v)
        cd, ad = _principal_axes(d)
        out = min(((v - cv) @ (ad @ turn @ av.T).T + cd for turn in _axis_turns()),
                  key=lambda x: _surface_gap(x, replacement_faces, d))
    elif how == "bounds":
        lo, hi = v.min(axis=0), v.max(axis=0)
        dlo, dhi = d.min(axis=0), d.max(axis=0)
        scale = (dhi - dlo).max() / max((hi - lo).max(), 1e-12)
        out = (v - (lo + hi) / 2) * scale + (dlo + dhi) / 2
    else:
        raise SwapError(f"unknown alignment {how!r}; use one of {', '.join(ALIGNMENTS)}")
    return out + np.asarray(offset, np.float64).reshape(3)


# ------------------------------------------------------------------------------- the checks

def _check_replacement(v: np.ndarray, f: np.ndarray, dummy: np.ndarray, name: str) -> MeshIndex:
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.isfinite(v).all():
        raise SwapError(f"{name}: the replacement needs (V, 3) finite vertices, got {v.shape}")
    f = np.asarray(f)
    if f.ndim != 2 or f.shape[1] != 3 or not len(f) or f.min() < 0 or f.max() >= len(v):
        raise SwapError(f"{name}: the replacement's triangles must be (T, 3) indices into its {len(v)} vertices")
    index = MeshIndex(v.astype(np.float32), f)
    if not index.is_closed:
        raise SwapError(f"{name}: the replacement mesh is open or non-manifold; a swap needs a closed mesh "
                        "(its inside decides penetration): close its holes first")
    size, dsize = np.ptp(v, axis=0).max(), np.ptp(dummy, axis=0).max()
    if size < 0.005:
        raise SwapError(f"{name}: the replacement is {size * 1e3:.1f} mm across: too small for a hand (units?)")
    if size > 2.0:
        raise SwapError(f"{name}: the replacement is {size:.1f} m across: too large for a hand prop (units?)")
    gap = np.linalg.norm(v.mean(axis=0) - dummy.mean(axis=0))
    if gap > max(size, dsize):
        raise SwapError(f"{name}: the replacement's centre is {gap:.2f} m from the dummy's, more than either is "
                        "across: align it to the dummy (align='principal' or 'bounds', or move it)")
    return index


# ------------------------------------------------------------------------------ the transfer

def _normals(index_v: np.ndarray, faces: np.ndarray, tri: np.ndarray) -> np.ndarray:
    t = index_v[faces[tri]]
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def _outward(index: MeshIndex, points: np.ndarray, normals: np.ndarray, step: float = 1e-4) -> np.ndarray:
    """Face normals turned to point out of the mesh (whatever its winding)."""
    sd = index.signed_distances((points + step * normals).astype(np.float32), 10 * step)
    return np.where((sd < 0)[:, None], -normals, normals)


@dataclass
class _Transfer:
    vertices: np.ndarray  # (N,) model vertices
    points: np.ndarray  # (N, 3) targets in the object's frame (pressed ones on the surface)
    dummy_points: np.ndarray  # (N, 3) where they touched the dummy
    normals: np.ndarray  # (N, 3) the replacement's outward normal at each target's surface point
    pressed: np.ndarray  # (N,) bool: the vertex touched or pressed into the dummy

    def pressing(self, press_m: float) -> np.ndarray:
        """The targets with the touching vertices ``press_m`` inside the replacement."""
        return self.points - self.normals * (press_m * self.pressed)[:, None]


def _transfer(local: np.ndarray, verts_ids: np.ndarray, dummy: MeshIndex, dummy_v, dummy_f,
              rep: MeshIndex, rep_v, rep_f, transfer_m: float, segments=None) -> _Transfer:
    """One frame and hand: its vertices near the dummy (``local``: object-frame positions of
    ``verts_ids``) and their targets on the replacement, which is aligned in the same frame: a
    touch point goes to the replacement's closest surface point. With ``segments`` (per vertex
    its dominant joint) each segment's targets are then made one rigid patch (``_as_patches``)."""
    cp = dummy.closest_points(local.astype(np.float32), transfer_m)
    near = np.isfinite(cp.distances)
    if not near.any():
        return _Transfer(np.zeros(0, np.uint32), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool))
    p, at = local[near], cp.points[near].astype(np.float64)
    n_d = _outward(dummy, at, _normals(dummy_v, dummy_f, cp.triangles[near]))
    # The vertex's offset from its touch point, outside only (a pressed vertex targets the
    # surface), shrunk quadratically towards it (d² / transfer_m: 4 mm stays 4, the 2 mm of
    # "touching" becomes 1): a digit that touched the dummy keeps touching the replacement, with
    # room for the solver's residual.
    signed = np.einsum("ij,ij->i", p - at, n_d)
    off = (p - at) * (np.clip(signed, 0.0, None) / transfer_m)[:, None]
    rc = rep.closest_points(at.astype(np.float32))
    on = rc.points.astype(np.float64)
    n_r = _outward(rep, on, _normals(rep_v, rep_f, rc.triangles))
    tr = _Transfer(verts_ids[near].astype(np.uint32), on + _turn(n_d, n_r, off), at, n_r, signed <= PRESS_BAND_M)
    return tr if segments is None else _as_patches(tr, p, segments[near], rep, rep_v, rep_f)


def _as_patches(tr: _Transfer, local: np.ndarray, segment: np.ndarray, rep: MeshIndex, rep_v, rep_f) -> _Transfer:
    """The targets of each hand segment (``segment``: per target its dominant joint) made one rigid
    motion of its captured vertices (``local``), seated on the replacement by closest-point rounds
    from the per-vertex targets: a segment is rigid, and a pad that lay flat on the dummy keeps its
    shape instead of its contacts spreading over a curve. The vertices that touched end on the
    surface, the others where the motion takes them, or on the surface where that is inside."""
    points, normals = tr.points.copy(), tr.normals.copy()
    for j in np.unique(segment):
        m = np.flatnonzero(segment == j)
        if len(m) < 4:  # too few points to fix a rotation: the per-vertex targets stay
            continue
        goal = points[m]
        for _ in range(PATCH_ROUNDS):
            R, t, _ = _kabsch(local[m], goal)
            moved = local[m] @ R.T + t
            rc = rep.closest_points(moved.astype(np.float32))
            on = rc.points.astype(np.float64)
            inside = rep.signed_distances(moved.astype(np.float32), REACHED_M) < 0
            goal = np.where((tr.pressed[m] | inside)[:, None], on, moved)
        points[m] = goal
        normals[m] = _outward(rep, on, _normals(rep_v, rep_f, rc.triangles))
    return _Transfer(tr.vertices, points, tr.dummy_points, normals, tr.pressed)


def _turn(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Each x turned by the smallest rotation taking unit a onto unit b (row by row), so an offset
    keeps its angle to the surface's normal from the dummy to the replacement."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis, axis=1), np.einsum("ij,ij->i", a, b)
    k = np.divide(axis, s[:, None], out=np.zeros_like(axis), where=s[:, None] > 1e-12)
    kx = np.cross(k, x)
    out = x * c[:, None] + kx * s[:, None] + k * np.einsum("ij,ij->i", k, x)[:, None] * (1 - c)[:, None]
    flip = (s <= 1e-12) & (c < 0)  # opposite normals: the offset mirrored through the surface
    out[flip] = x[flip] - 2 * a[flip] * np.einsum("ij,ij->i", a[flip], x[flip])[:, None]
    return out


def _holds(local_digits: list, index: MeshIndex, contact_m: float) -> tuple[bool, list]:
    d = [float(index.closest_points(x.astype(np.float32), contact_m).distances.min()) if len(x) else np.inf
         for x in local_digits]
    touching = [name for name, x in zip(grasp.DIGITS, d) if x <= contact_m]
    return ("thumb" in touching and len(touching) >= 2), touching


def _windows(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True as (first, last)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def _near(mask: np.ndarray, ramp: int) -> np.ndarray:
    """The grasp frames and the ``ramp`` frames on each side of every grasp."""
    near = mask.copy()
    for a, b in _windows(mask):
        near[max(0, a - ramp):b + ramp + 1] = True
    return near


def _transitions(x: np.ndarray, free: np.ndarray, hold_ends: bool = False) -> np.ndarray:
    """(F, ...) with each run of ``free`` frames replaced by the path of least acceleration (the
    sum of squared second differences) between the fixed frames around it: the hand leaves the
    captured motion and meets the solved grasp with no jump in velocity, whatever the change.
    A run at the take's start or end has fixed frames on one side only: it stays as it is, or
    with ``hold_ends`` it holds the value of the fixed frame next to it (no room to ease)."""
    out = x.reshape(len(x), -1).copy()
    for a, b in _windows(free):
        if a == 0 or b == len(x) - 1:
            if hold_ends and not (a == 0 and b == len(x) - 1):
                out[a:b + 1] = out[b + 1] if a == 0 else out[a - 1]
            continue
        span = np.arange(max(0, a - 2), min(len(x) - 1, b + 2) + 1)
        d2 = np.diff(np.eye(len(span)), 2, axis=0)  # rows (1, −2, 1): the second differences
        unknown = (span >= a) & (span <= b)
        rhs = -d2[:, ~unknown] @ out[span[~unknown]]
        out[a:b + 1] = np.linalg.lstsq(d2[:, unknown], rhs, rcond=None)[0]
    return out.reshape(x.shape)


def _gaussian_smooth(x: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """Smooth (F, ...) along frames within each run of ``mask`` (edges by renormalising)."""
    if sigma <= 0:
        return x
    out = x.copy()
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    for a, b in _windows(mask):
        seg = x[a:b + 1]
        acc, norm = np.zeros_like(seg), np.zeros(len(seg))
        for o, w in zip(range(-r, r + 1), k):
            lo, hi = max(0, -o), min(len(seg), len(seg) - o)
            if lo < hi:
                acc[lo:hi] += w * seg[lo + o:hi + o]
                norm[lo:hi] += w
        out[a:b + 1] = acc / norm.reshape((-1,) + (1,) * (seg.ndim - 1))
    return out


# ------------------------------------------------------------------------------------- swap

def swap(take, replacement_vertices, replacement_faces, *, model=None, align_how: str = "as_is",
         offset=(0.0, 0.0, 0.0), sides=("right", "left"), transfer_m: float = TRANSFER_M,
         rounds: int = 4, stay: float = 0.01, wrist_range_rad: float = 0.0, ramp_frames: int | None = None, smooth_sigma: float | None = None,
         physics: bool = True, physics_every: int = 1, progress=None, name: str = "replacement",
         method: str = "solve", grip_assets=None, grip_search: bool = True, transfer: str = "patches") -> SwapResult:
    """Swap the take's dummy prop for the replacement (``align_how``: see ``align``).

    ``method`` "solve" re-solves the hands onto the contacts transferred from the dummy (no
    checkpoint); "grip" is the thesis' grasp transfer: GRIP makes both hands anew for the body
    and the replacement moving as the dummy did (``grip_assets``: ``hoikit.grip.load_assets``;
    an SMPL-X body). The report is the same for both.

    ``wrist_range_rad``: how far the wrists may turn (0: the arms stay as captured).
    ``transfer`` (``TRANSFERS``): "points" takes each touching vertex's target to the replacement's
    closest point; "patches" (the default) then makes each hand segment's targets one rigid patch
    seated on the replacement (docs/swap.md: as many or more targets reached on every replacement
    measured, the same frames stable).
    ``ramp_frames``, ``smooth_sigma``: the transitions' length and the smoothing inside a grasp,
    in frames (default ``RAMP_S`` and ``SMOOTH_SIGMA_S`` at the take's frame rate).
    ``grip_search`` (with ``physics``): each grasp tries the ``GRIPS`` in turn on ``PROBES`` of
    its frames in the physics check and takes the first that holds them all (else the best).
    ``progress(done, total) -> bool``: called between stages and chunks of frames; returning
    False cancels (``SwapError('cancelled')``, nothing written). ``physics_every``: judge every
    k-th grasp frame in the physics check (1 = all). Raises SwapError for bad input."""
    started = time.perf_counter()
    if method not in METHODS:
        raise SwapError(f"unknown method '{method}' (one of {', '.join(METHODS)})")
    if not (np.isfinite(wrist_range_rad) and 0.0 <= wrist_range_rad <= np.pi):
        raise SwapError(f"wrist_range_rad {wrist_range_rad!r}: give a turn from 0 to pi radians")
    if transfer not in TRANSFERS:
        raise SwapError(f"unknown transfer '{transfer}' (one of {', '.join(TRANSFERS)})")
    if method == "grip" and grip_assets is None:
        raise SwapError("the GRIP method needs its checkpoints: grip_assets=hoikit.grip.load_assets(folder)")
    take = take if isinstance(take, contact.Take) else contact.read_take(take)
    model = take.resolve_model(model)
    betas = np.asarray(take.betas, np.float64)
    dv, df = np.asarray(take.object_vertices, np.float64), np.asarray(take.object_faces, np.int64)
    rf = np.asarray(replacement_faces, np.int64)
    rv = align(replacement_vertices, dv, align_how, offset, rf)
    rep = _check_replacement(rv, rf, dv, name)
    dummy = MeshIndex(dv.astype(np.float32), df)
    frames = take.num_frames
    R, T = np.asarray(take.object_rotations, np.float64), np.asarray(take.object_translations, np.float64)
    src = np.asarray(take.poses, np.float64)
    trans = np.asarray(take.trans, np.float64)
    ramp_frames = max(1, round(RAMP_S * take.framerate)) if ramp_frames is None else int(ramp_frames)
    smooth_sigma = SMOOTH_SIGMA_S * take.framerate if smooth_sigma is None else float(smooth_sigma)

    def tick(done, total):
        if progress is not None and progress(done, total) is False:
            raise SwapError("cancelled")

    hand_ids = {s: grasp.hand_vertices(model, s) for s in sides}
    digits = {s: grasp.digit_vertices(model, s) for s in sides}
    dominant = np.asarray(model.weights).argmax(axis=1)
    segments = {s: dominant[hand_ids[s]] if transfer == "patches" else None for s in sides}
    targets = {s: [None] * frames for s in sides}
    held = {s: np.zeros(frames, bool) for s in sides}
    touching_src = {s: [[] for _ in range(frames)] for s in sides}
    chunk = 32
    for a in range(0, frames, chunk):
        tick(a, 3 * frames)
        b = min(frames, a + chunk)
        verts, _ = model.forward(src[a:b].astype(np.float32), betas=betas if len(betas) else None,
                                 transl=trans[a:b].astype(np.float32))
        for k, f in enumerate(range(a, b)):
            local = (verts[k].astype(np.float64) - T[f]) @ R[f]
            for s in sides:
                h, touching = _holds([local[d] for d in digits[s]], dummy, CONTACT_M)
                held[s][f], touching_src[s][f] = h, touching
                if h:
                    targets[s][f] = _transfer(local[hand_ids[s]], hand_ids[s], dummy, dv, df, rep, rv, rf, transfer_m,
                                              segments[s])
    if not any(m.any() for m in held.values()):
        raise SwapError(f"{take.path}: no frame has a hand holding the dummy (thumb and a finger within "
                        f"{CONTACT_M * 1e3:g} mm of it): nothing to swap")
    solve = np.flatnonzero(np.logical_or.reduce([held[s] for s in sides]))
    tick(frames, 3 * frames)
    extra = {}
    if method == "grip":
        t0 = time.perf_counter()
        poses, extra["grip"] = _grip(model, src, trans, betas, rv, R, T, take.framerate, grip_assets,
                                     lambda done, total: tick(frames + done * frames // max(total, 1), 3 * frames))
        solve_seconds, solve = time.perf_counter() - t0, np.arange(frames)
    else:
        judge = _judge(model, take, betas, trans, rv, rf, R, T) if physics and grip_search else None
        poses, solve_seconds, extra["grips"], judging = _solve(
            model, rep, src, trans, R, T, betas, sides, solve, targets, held, rounds, stay, wrist_range_rad,
            ramp_frames, smooth_sigma, tick, judge)
        extra["grip_search_physics_seconds"] = round(judging, 3)
    result = SwapResult(take, poses.astype(np.float32), rv, rf, {s: np.flatnonzero(held[s]) for s in sides})
    tick(2 * frames, 3 * frames)
    result.report = _report(model, take, src, poses, rv, rf, rep, held, targets, sides, digits, physics,
                            physics_every, ramp_frames, lambda done, total: tick(2 * frames + done * frames // max(total, 1),
                                                                                3 * frames))
    result.report.update({"alignment": align_how, "offset": [float(x) for x in offset], "replacement": name,
                          "transfer": transfer, "wrist_range_rad": float(wrist_range_rad),
                          "method": method, **extra,
                          "solve_frames": int(len(solve)), "solve_seconds": round(solve_seconds, 3),
                          "solve_frames_per_second": round(len(solve) / max(solve_seconds, 1e-9), 1),
                          "seconds": round(time.perf_counter() - started, 3)})
    tick(3 * frames, 3 * frames)
    return result


def _judge(model, take, betas, trans, rv, rf, R, T):
    """The physics verdicts of solved frames (rows, poses), or None when pybullet is missing."""
    from . import physics as bullet
    if not bullet.available():
        return None
    gravity = _gravity(take)

    def judge(rows, poses):
        verts, _ = model.forward(poses.astype(np.float32), betas=betas if len(betas) else None,
                                 transl=trans[rows].astype(np.float32))
        return bullet.stability_over_frames(verts, model.faces, rv, rf, rotations=R[rows], translations=T[rows],
                                            gravity=gravity).results
    return judge


def _gravity(take) -> tuple:
    return (0.0, -9.81, 0.0) if take.up_axis == "y" else (0.0, 0.0, -9.81)


def _grip(model, src, trans, betas, rv, R, T, framerate, assets, tick):
    """GRIP's hands for the body and the replacement moving as the dummy did."""
    from . import grip

    def progress(done, total):
        tick(done, total)
        return True

    try:
        return grip.generate(model, src, trans, betas, rv, R, T, framerate, assets, progress=progress)
    except grip.GripError as e:
        raise SwapError(f"GRIP: {e}") from e


def _solve(model, rep, src, trans, R, T, betas, sides, solve, targets, held, rounds, stay, wrist_range_rad,
           ramp_frames, smooth_sigma, tick, judge=None):
    """The hands re-solved onto the transferred targets in the grasp frames, with transitions around them.
    ``judge(rows, poses)``: the physics verdicts of solved frames, or None (no grip search).
    Returns the poses, the solve's seconds and per grasp the grip it took."""
    frames = len(src)
    per_frame = [[targets[s][f] for s in sides] for f in solve]
    solved = np.asarray(src, np.float32).copy()
    t0, judging = time.perf_counter(), 0.0
    empty = (np.zeros(0, np.uint32), np.zeros((0, 3)))

    def run(rows, n_rounds, grip, init=None):  # rows: frames, all in `solve`
        press, clean = grip
        wanted = [[(t.vertices.tolist(), t.pressing(press).tolist()) if t is not None else empty for t in per_frame[i]]
                  for i in np.searchsorted(solve, rows)]
        return _native.grasp_resolve_frames(
            model._m, rep._native, betas.tolist(), np.ascontiguousarray(src[rows]), np.ascontiguousarray(trans[rows]),
            np.ascontiguousarray(R[rows]), np.ascontiguousarray(T[rows]), wanted, list(sides), rounds=n_rounds,
            stay=stay, init=init, wrist_range_rad=wrist_range_rad, squeeze_m=max(grasp.SQUEEZE_M, press),
            clean_m=clean).astype(np.float64)

    grips = []
    for a, b in _windows(np.isin(np.arange(frames), solve)):
        tick(frames + np.searchsorted(solve, a) * frames // max(len(solve), 1), 3 * frames)
        # The middle frame first, with many rounds (the replacement may need the fingers far from
        # where they held the dummy); every frame of the grasp then starts from its solution.
        key = (a + b) // 2
        half = PROBES // 2 + 1
        edge = round(2 * smooth_sigma)  # the smoothing's reach into the grasp
        probes = np.unique(np.r_[np.linspace(min(a + edge, key), key, half), np.linspace(key, max(b - edge, key), half)]
                           .round().astype(int))
        rows = np.arange(a, b + 1)
        best = None
        for grip in GRIPS if judge is not None else GRIPS[:1]:
            trial = solved.copy()
            start = np.repeat(run(np.array([key]), KEY_ROUNDS, grip), len(rows), axis=0)
            for c in range(0, len(rows), 64):
                trial[rows[c:c + 64]] = run(rows[c:c + 64], rounds, grip, np.ascontiguousarray(start[c:c + 64]))
            t1 = time.perf_counter()
            # judged as the take will have them: smoothed in time, with the transitions around the grasp
            verdicts, within = [], True  # (no search without the check: the first grip is taken)
            if judge is not None:
                blended = _blend(model, src, trial, held, sides, ramp_frames, smooth_sigma)
                verdicts = judge(probes, blended[probes])
                # a deeper grip must not take the hand past the 2 mm (press + trim reach 2.2 mm)
                within = _deepest(model, blended, rows, betas, trans, rep, R, T) <= MAX_DEPTH_M
            judging += time.perf_counter() - t1
            score = (within, sum(r.stable for r in verdicts), -max([r.displacement_m for r in verdicts] or [0.0]))
            if best is None or score > best[2]:
                best = (grip, trial, score, verdicts)
            if within and score[1] == len(verdicts) and -score[2] < MARGIN_M:
                break
        grip, solved, _, verdicts = best
        grips.append({"frames": [int(a), int(b)], "press_mm": grip[0] * 1e3, "clean_mm": grip[1] * 1e3,
                      "probe_frames": [int(f) for f in probes] if verdicts else [],
                      "probe_stable": [bool(r.stable) for r in verdicts]})
    solve_seconds = time.perf_counter() - t0 - judging
    return _blend(model, src, solved, held, sides, ramp_frames, smooth_sigma), solve_seconds, grips, judging


def _deepest(model, poses, rows, betas, trans, rep, R, T) -> float:
    """The deepest any body vertex goes into the replacement in frames ``rows`` of ``poses`` (m)."""
    deepest = 0.0
    for c in range(0, len(rows), 64):
        r = rows[c:c + 64]
        verts, _ = model.forward(poses[r].astype(np.float32), betas=betas if len(betas) else None,
                                 transl=trans[r].astype(np.float32))
        deepest = max(deepest, float(np.max(metrics.penetration(rep, verts, R[r], T[r])["max"])))
    return deepest


def _acceleration(x: np.ndarray) -> np.ndarray:
    """(F − 2, J): each joint's |second difference| of its axis-angle, per inner frame."""
    return np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1)


def _eased(src: np.ndarray, x: np.ndarray, free: np.ndarray) -> np.ndarray:
    """The change x − src eased along the least-acceleration path in the ``free`` frames, with
    the least share of the captured motion there replaced by its own least-acceleration path that
    keeps the motion's acceleration over the take at the captured one's (none when nothing
    changed, all when even that does not). A transition cut by the take's start or end keeps the
    captured motion and holds the grasp's change.

    A replacement the fingers must close further on makes them travel further in the same
    frames; the share taken spreads the closing over the whole transition."""
    change = src + _transitions(x - src, free, hold_ends=True)
    detail = np.where(free.reshape((-1,) + (1,) * (x.ndim - 1)), src - _transitions(src, free), 0.0)
    limit = _acceleration(src).sum()
    for share in np.linspace(0.0, 1.0, 11):
        out = change - share * detail
        if _acceleration(out).sum() <= limit:
            break
    return out


def _blend(model, src, solved, held, sides, ramp, sigma) -> np.ndarray:
    """The captured poses with each hand's change smoothed inside its grasps, and in the ``ramp``
    frames around them a transition from the captured motion to it and back (``_eased`` for the
    fingers; the wrist keeps its captured path and only its change is eased in)."""
    out = src.copy()
    names = model.joint_names
    for s in sides:
        joints = [names.index(n) for n in grasp.hand_joint_names(names, s)]
        cap = rotations.aa_to_matrix(src[:, joints].astype(np.float32)).astype(np.float64)
        new = rotations.aa_to_matrix(solved[:, joints].astype(np.float32)).astype(np.float64)
        delta = rotations.matrix_to_aa(np.einsum("fjki,fjkl->fjil", cap, new).astype(np.float32)).astype(np.float64)
        delta = _gaussian_smooth(delta, held[s], sigma)
        rows = np.flatnonzero(held[s])
        if not len(rows):
            continue
        turn = rotations.aa_to_matrix(delta[rows].astype(np.float32)).astype(np.float64)
        out[rows[:, None], joints] = rotations.matrix_to_aa(np.einsum("fjik,fjkl->fjil", cap[rows], turn).astype(np.float32))
        free = _near(held[s], ramp) & ~held[s]
        fingers = [j for j in joints if not names[j].endswith("wrist")]
        out[:, fingers] = _eased(src[:, fingers], out[:, fingers], free)
        # the wrist keeps its captured path (the arm's motion): only its change is eased in and out
        wrist = [j for j in joints if j not in fingers]
        out[:, wrist] = src[:, wrist] + _transitions(out[:, wrist] - src[:, wrist], free, hold_ends=True)
    return out


def _finger_acceleration(model, poses, sides) -> float:
    names = model.joint_names
    joints = [names.index(n) for s in sides for n in grasp.hand_joint_names(names, s) if not n.endswith("wrist")]
    return float(_acceleration(poses[:, joints]).mean()) if len(poses) >= 3 else 0.0


def _frame_metrics(model, take, poses, frames, rep, held, targets, sides, digits) -> tuple[dict, np.ndarray, dict]:
    """Per grasp frame of ``poses``: penetration into the replacement, digits in contact, whether
    each holding hand holds, the share of its targets reached. Returns (per-frame lists, per
    target its flags "reached" and "bound" (``_segment_bound``), the posed vertices by frame)."""
    betas = np.asarray(take.betas, np.float32)
    R, T = np.asarray(take.object_rotations, np.float64), np.asarray(take.object_translations, np.float64)
    per = {k: [] for k in ("frame", "penetration_depth_mm", "penetration_volume_cm3", "fingers_in_contact",
                           "holds", "targets_reached")}
    reached, bound, posed = [], [], {}
    dominant = np.asarray(model.weights).argmax(axis=1)
    for a in range(0, len(frames), 32):
        rows = frames[a:a + 32]
        verts, _ = model.forward(poses[rows].astype(np.float32), betas=betas if len(betas) else None,
                                 transl=np.asarray(take.trans, np.float32)[rows])
        for k, f in enumerate(rows):
            local = (verts[k].astype(np.float64) - T[f]) @ R[f]
            posed[int(f)] = verts[k]
            pen = metrics.penetration(rep, local.astype(np.float32))
            vol = metrics.penetration_volume((local.astype(np.float32), model.faces), rep)
            touching, ok_all, ratio = [], True, []
            for s in sides:
                if not held[s][f]:
                    continue
                ok, t = _holds([local[d] for d in digits[s]], rep, CONTACT_M)
                touching += [f"{s}_{x}" for x in t]
                ok_all &= ok
                tr = targets[s][f]
                if tr is not None and len(tr.vertices):
                    ratio.append(np.linalg.norm(local[tr.vertices.astype(np.int64)] - tr.points, axis=1) <= REACHED_M)
                    bound.append(_segment_bound(local, tr, dominant))
            reached += ratio
            per["frame"].append(int(f))
            per["penetration_depth_mm"].append(round(float(pen["max"]) * 1e3, 3))
            per["penetration_volume_cm3"].append(round(float(vol), 4))
            per["fingers_in_contact"].append(touching)
            per["holds"].append(bool(ok_all))
            per["targets_reached"].append(round(float(np.concatenate(ratio).mean()) if ratio else float("nan"), 4))
    flags = {k: np.concatenate(x) if x else np.zeros(0, bool) for k, x in (("reached", reached), ("bound", bound))}
    return per, flags, posed


def _segment_bound(local: np.ndarray, tr: _Transfer, dominant: np.ndarray) -> np.ndarray:
    """Per target, whether the best rigid motion of its hand segment (the target vertices whose
    dominant joint is the same), each segment free of the others, brings it within REACHED_M:
    about the most any pose can reach. Targets whose shape on the replacement no rigid segment can
    match (a flat pad's contacts spread over a curved prop) are out of every pose's reach."""
    ids = tr.vertices.astype(np.int64)
    out = np.zeros(len(ids), bool)
    for j in np.unique(dominant[ids]):
        m = dominant[ids] == j
        R, t, _ = _kabsch(local[ids[m]], tr.points[m])
        out[m] = np.linalg.norm(local[ids[m]] @ R.T + t - tr.points[m], axis=1) <= REACHED_M
    return out


def _summary(per: dict, flags: dict) -> dict:
    holds = np.array(per["holds"], bool)
    return {"penetration_depth_mm": max(per["penetration_depth_mm"], default=0.0),
            "penetration_volume_cm3": max(per["penetration_volume_cm3"], default=0.0),
            "contact_ratio": float(holds.mean()) if len(holds) else None,
            "targets_within_3mm": float(flags["reached"].mean()) if len(flags["reached"]) else None,
            "targets_segment_bound": float(flags["bound"].mean()) if len(flags["bound"]) else None}


def _away_change(model, take, src, poses, near, sides) -> float:
    """The largest hand-vertex change (m) in the frames outside the grasps and their transitions."""
    far = np.flatnonzero(~near)
    hand_all = np.concatenate([grasp.hand_vertices(model, s) for s in sides])
    betas = np.asarray(take.betas, np.float32)
    change = 0.0
    for a in range(0, len(far), 32):
        rows = far[a:a + 32]
        kw = dict(betas=betas if len(betas) else None, transl=np.asarray(take.trans, np.float32)[rows])
        new_v, _ = model.forward(poses[rows].astype(np.float32), **kw)
        old_v, _ = model.forward(src[rows].astype(np.float32), **kw)
        change = max(change, float(np.linalg.norm(new_v[:, hand_all] - old_v[:, hand_all], axis=2).max()))
    return change


def _report(model, take, src, poses, rv, rf, rep, held, targets, sides, digits, physics, every, ramp, tick) -> dict:
    """After the swap, and before it (the captured hands against the replacement). ``tick(done,
    total)`` between chunks of the physics check (it may raise to cancel)."""
    from . import physics as bullet
    frames = len(poses)
    R, T = np.asarray(take.object_rotations, np.float64), np.asarray(take.object_translations, np.float64)
    grasp_frames = np.flatnonzero(np.logical_or.reduce([held[s] for s in sides]))
    near = np.logical_or.reduce([_near(held[s], ramp) for s in sides])
    per, reached, posed = _frame_metrics(model, take, poses, grasp_frames, rep, held, targets, sides, digits)
    before, reached0, _ = _frame_metrics(model, take, src, grasp_frames, rep, held, targets, sides, digits)
    stable = {"stable": None, "stable_ratio": None}
    if physics and not bullet.available():
        stable["physics_problem"] = f"pybullet is not installed (pip install {bullet.PYBULLET_REQUIREMENT})"
    elif physics:
        judged = grasp_frames[::max(1, int(every))]
        gravity = _gravity(take)
        results = []
        for a in range(0, len(judged), PHYSICS_CHUNK):  # in chunks: progress and cancel between them
            tick(a, len(judged))
            rows = judged[a:a + PHYSICS_CHUNK]
            results += bullet.stability_over_frames(np.stack([posed[int(f)] for f in rows]), model.faces, rv, rf,
                                                    rotations=R[rows], translations=T[rows], gravity=gravity).results
        ok = np.array([r.stable for r in results], bool)
        stable = {"stable_frames": [int(f) for f in judged], "stable": [bool(x) for x in ok],
                  "stable_ratio": float(ok.mean()) if len(ok) else None,
                  "object_displacement_mm": [round(float(r.displacement_m) * 1e3, 3) for r in results]}
    return {"kind": "swap", "frames": frames, "grasp_frames": int(len(grasp_frames)),
            "per_frame": per, **stable, **_summary(per, reached),
            "before": {**_summary(before, reached0), "per_frame": before},
            "finger_acceleration_source": _finger_acceleration(model, src, sides),
            "finger_acceleration": _finger_acceleration(model, poses, sides),
            "away_frames_change_mm": round(_away_change(model, take, src, poses, near, sides) * 1e3, 4),
            "largest_finger_change_deg": _largest_change(model, src, poses, sides)}


def _largest_change(model, src, poses, sides) -> float:
    names = model.joint_names
    joints = [names.index(n) for s in sides for n in grasp.hand_joint_names(names, s)]
    a = rotations.aa_to_matrix(src[:, joints].astype(np.float32)).astype(np.float64)
    b = rotations.aa_to_matrix(poses[:, joints].astype(np.float32)).astype(np.float64)
    rel = np.einsum("fjki,fjkl->fjil", a, b)
    cos = np.clip((np.trace(rel, axis1=2, axis2=3) - 1) / 2, -1, 1)
    return round(float(np.degrees(np.arccos(cos)).max()), 3)
