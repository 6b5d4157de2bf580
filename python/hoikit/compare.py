"""Judging a body fit against a reference skeleton solve of the same take (``hoikit compare``).

A small marker residual can hide a wrong pose: markers slide to fit it. A vendor's or lab's own
skeleton solve of the same markers (CMU publishes one as the BVH of every trial) is an
independent reference. This module puts the fit and the reference in one world and measures, per
frame, what an animator sees:

- **orientations**: the angle between a fit joint's anatomical frame and the reference joint's
  (pelvis vs ``Hips``, thorax vs ``Spine1``). Both skeletons rest upright facing +Z with the left
  side at +X in their own axes (SMPL-X, the open body, CMU's BVH), so a joint's global rotation
  applied to those axes is its anatomical frame. The constant part of the difference (the mean
  rotation over frames) is reported separately from what varies, so an offset between the two
  skeletons' rest conventions shows as a number;
- **local rotations**: the angle of each spine/neck/head joint's rotation relative to its parent,
  in the fit and in the reference (a kinked spine shows here);
- **segment directions**: thigh, shin, upper arm, forearm, … (a mapped joint to its mapped child);
- **lines**: hip and shoulder lines (left − right joint) against the capture's waist and shoulder
  markers' left–right axes, for the fit and for the reference.

World: the fit file's (an AMASS-style npz written by ``hoikit fit`` / ``fit-joints``, metres).
The reference BVH is mapped into it by ``axes`` (world x, y, z = which signed BVH axis) and
``scale`` (metres per BVH unit). Frames: fit frame k (source frame ``start + k``) is reference
frame ``start + k + offset``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import rotations
from .skeletons import Skeleton

# The spine/neck/head joints whose local rotations the table lists (SMPL-X names).
FIT_LOCAL = ("spine1", "spine2", "spine3", "neck", "head")
# Marker groups of the capture's left–right axes, in the common marker sets (CMU, Plug-in Gait):
# line -> alternatives of (left markers, right markers); the first set the capture has is used.
MARKER_LINES = {
    "hips": ((("LFWT", "LBWT"), ("RFWT", "RBWT")), (("LASI", "LPSI"), ("RASI", "RPSI"))),
    "shoulders": ((("LSHO",), ("RSHO",)),),
}
FIT_LINES = {"hips": ("left_hip", "right_hip"), "shoulders": ("left_shoulder", "right_shoulder")}
# Landmark markers that ride on one segment (Plug-in Gait / CMU names), per fit joint: first set
# the capture has wins. They measure each skeleton's rest convention for that segment.
SEGMENT_MARKERS = {"pelvis": (("LFWT", "RFWT", "LBWT", "RBWT"), ("LASI", "RASI", "LPSI", "RPSI")),
                   "spine3": (("C7", "T10", "CLAV", "STRN"),), "head": (("LFHD", "RFHD", "LBHD", "RBHD"),)}
# The chain between the thorax and the head: its total turn bounds what its joints carry.
NECK_CHAIN = ("spine3", "head")
# Skin landmarks beside a joint (Plug-in Gait / CMU names, side first): fit joint -> markers whose
# centroid it sits near. How far each skeleton puts the joint from them shows where the two place
# their joint centres, from the capture alone.
JOINT_LANDMARKS = {f"{side}_{joint}": tuple(f"{side[0].upper()}{m}" for m in markers)
                   for side in ("left", "right")
                   for joint, markers in (("shoulder", ("SHO",)), ("elbow", ("ELB",)), ("wrist", ("WRA", "WRB")),
                                          ("knee", ("KNE",)), ("ankle", ("ANK",)))}
JOINT_LANDMARKS.update(neck=("C7", "CLAV"), head=("LFHD", "RFHD", "LBHD", "RBHD"))


class CompareError(ValueError):
    """A fit and a reference that cannot be compared; the message names what did not match."""


@dataclass
class Skeletal:
    """A motion as world joint positions and global rotations (anatomical frames)."""
    names: list
    parents: np.ndarray    # (J,) −1 for the root
    positions: np.ndarray  # (F, J, 3) metres
    globals: np.ndarray    # (F, J, 3, 3)
    locals: np.ndarray     # (F, J, 3, 3)
    betas: np.ndarray | None = None  # the fit's shape (None: the model's template, or a reference)

    def index(self, name: str) -> int:
        return self.names.index(name)


def forward_kinematics(parents, rest_offsets, local, root_position) -> tuple[np.ndarray, np.ndarray]:
    """(positions (F, J, 3), globals (F, J, 3, 3)) from local rotations (F, J, 3, 3), each joint's
    offset from its parent (J, 3) (per frame (F, J, 3) allowed) and the root's positions (F, 3)."""
    local = np.asarray(local, np.float64)
    offsets = np.broadcast_to(np.asarray(rest_offsets, np.float64), local.shape[:2] + (3,))
    g = np.empty_like(local)
    p = np.empty(local.shape[:2] + (3,))
    for j, parent in enumerate(parents):
        if parent < 0:
            g[:, j], p[:, j] = local[:, j], root_position
        else:
            g[:, j] = g[:, parent] @ local[:, j]
            p[:, j] = p[:, parent] + np.einsum("fab,fb->fa", g[:, parent], offsets[:, j])
    return p, g


def parse_axes(text: str) -> np.ndarray:
    """``"z,x,y"`` (world x = BVH z, …; a leading ``-`` flips) → the 3×3 matrix taking BVH
    vectors to the world."""
    parts = [s.strip().lower() for s in str(text).split(",")]
    names = [p[1:] if p.startswith("-") else p for p in parts]  # one sign at most: "--x" is malformed
    if len(parts) != 3 or any(n not in ("x", "y", "z") for n in names) or len(set(names)) != 3:
        raise CompareError(f"axes {text!r}: give three comma-separated signed axes, each once, such as 'z,x,y' or 'x,-z,y'")
    m = np.zeros((3, 3))
    for row, (p, n) in enumerate(zip(parts, names)):
        m[row, "xyz".index(n)] = -1.0 if p.startswith("-") else 1.0
    if np.linalg.det(m) < 0:
        raise CompareError(f"axes {text!r} mirror the skeleton (left becomes right); flip one axis")
    return m


def fit_skeletal(npz_path, model) -> tuple[Skeletal, dict]:
    """The fit's motion in its world, and the npz's hoikit metadata."""
    from .motion import read_amass

    seq = read_amass(npz_path)
    if seq.body_kind and seq.body_kind != model.kind:
        hint = "--body open" if seq.body_kind == "open" else f"--body with the {seq.body_kind} model file it was fitted on"
        raise CompareError(f"{npz_path}: the fit was made on the '{seq.body_kind}' body, not on the "
                           f"'{model.kind}' body given (pass {hint})")
    if seq.full_pose.shape[1] != model.num_joints:
        raise CompareError(f"{npz_path}: {seq.full_pose.shape[1]} joints per frame, the {model.kind} body has "
                           f"{model.num_joints}")
    betas = np.asarray(seq.betas, np.float32).ravel()[:model.num_betas] if model.num_betas else None
    betas = betas if betas is not None and len(betas) else None
    rest = model.joints_rest(betas).astype(np.float64)
    parents = np.asarray(model.parents)
    offsets = rest - np.where(parents[:, None] >= 0, rest[np.maximum(parents, 0)], 0.0)
    local = rotations.aa_to_matrix(seq.full_pose).astype(np.float64)
    positions, globals_ = forward_kinematics(parents, offsets, local, rest[0] + np.asarray(seq.trans, np.float64))
    with np.load(npz_path, allow_pickle=False) as npz:
        meta = {k: npz[k] for k in npz.files if k.startswith("hoikit_")}
    return Skeletal(list(model.joint_names), parents, positions, globals_, local, betas), meta


def reference_skeletal(bvh, axes: np.ndarray, scale: float, frames: slice) -> Skeletal:
    """A BVH's motion in the fit's world: positions scaled and turned by ``axes``, global
    rotations turned likewise (the BVH's rest axes become world axes)."""
    local = bvh.local_rotations(frames.start, frames.stop).astype(np.float64)
    positions = bvh.world_positions(frames.start, frames.stop) * scale @ axes.T
    parents = np.asarray(bvh.parents)
    g = np.empty_like(local)
    for j, parent in enumerate(parents):
        g[:, j] = local[:, j] if parent < 0 else g[:, parent] @ local[:, j]
    return Skeletal(list(bvh.joint_names), parents, positions, axes @ g, local)


def _angle_deg(r) -> np.ndarray:
    """Rotation angle of (…, 3, 3) matrices, degrees: atan2(sin, cos) from the skew part and the
    trace (arccos of the trace alone loses small angles: float32 rotations would floor at ~0.02°)."""
    r = np.asarray(r, np.float64)
    cos = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    skew = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    return np.degrees(np.arctan2(np.linalg.norm(skew, axis=-1) / 2.0, cos))


def _between_deg(a, b) -> np.ndarray:
    """Angle between (…, 3) vectors, degrees (NaN where either is zero or missing)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    deg = np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("...i,...i->...", a, b)))
    return np.where((na > 0) & (nb > 0), deg, np.nan)


def _stats(deg) -> dict:
    d = np.asarray(deg, np.float64)
    d = d[np.isfinite(d)]
    if not len(d):
        return {"median": None, "p25": None, "p75": None, "max": None, "frames": 0}
    return {"median": float(np.median(d)), "p25": float(np.percentile(d, 25)), "p75": float(np.percentile(d, 75)),
            "max": float(d.max()), "frames": int(len(d))}


def _mean_rotation(r) -> np.ndarray:
    """The chordal L2 mean of rotations (F, 3, 3): the rotation nearest their average."""
    u, _, vt = np.linalg.svd(r.mean(axis=0))
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def orientation_entry(fit: Skeletal, ref: Skeletal, fit_joint: str, ref_joint: str) -> dict:
    """Fit vs reference anatomical frame: the angle per frame, and the difference split into its
    constant part (a rest-convention offset) and what is left after removing it. ``offset_deg``
    is the constant part as a rotation vector in the reference joint's axes (x = about the left
    axis: pitch, y = about up: yaw, z = about forward: roll)."""
    a, b = ref.globals[:, ref.index(ref_joint)], fit.globals[:, fit.index(fit_joint)]
    relative = np.swapaxes(a, -1, -2) @ b  # in the reference joint's frame
    constant = _mean_rotation(relative)
    left = relative @ constant.T
    offset = rotations.matrix_to_aa(constant.astype(np.float32)).astype(np.float64)
    return {"fit": fit_joint, "reference": ref_joint, "angle_deg": _stats(_angle_deg(relative)),
            "offset_deg": np.degrees(offset).round(2).tolist(), "offset_angle_deg": float(np.degrees(np.linalg.norm(offset))),
            "without_offset_deg": _stats(_angle_deg(left))}


def marker_convention(fit: Skeletal, ref: Skeletal, fit_joint: str, ref_joint: str, captured: dict, placed: dict):
    """The turn between the two skeletons' frames for one segment that the markers alone give, or
    None: the captured landmark markers in the reference joint's frame (median over frames)
    against the fit's own markers on its shaped rest body in the fit joint's frame (Kabsch). The
    pose plays no part, so what it leaves of the orientation difference is the fit's error."""
    from .rigid import fit_rigid

    for names in SEGMENT_MARKERS.get(fit_joint, ()):
        if not all(n in captured and n in placed for n in names):
            continue
        frame = ref.globals[:, ref.index(ref_joint)]  # the rotation alone: Kabsch centres both sets
        local = np.einsum("fba,fkb->fka", frame, np.stack([captured[n] for n in names], 1))
        seen = np.isfinite(local).all(axis=(1, 2))
        if not seen.any():
            return None
        # one rigid fit (Kabsch): the placed markers ≈ turn · (the captured ones in the reference frame)
        fit_once = fit_rigid(np.array([[placed[n] for n in names]]), reference=np.median(local[seen], axis=0))
        turn = fit_once.rotations[0].astype(np.float64)
        relative = np.swapaxes(frame, -1, -2) @ fit.globals[:, fit.index(fit_joint)]
        vector = np.degrees(rotations.matrix_to_aa(turn.astype(np.float32)).astype(np.float64))
        return {"markers": list(names), "turn_deg": vector.round(2).tolist(), "angle_deg": float(np.linalg.norm(vector)),
                "without_deg": _stats(_angle_deg(relative @ turn))}
    return None


def chain_entry(fit: Skeletal, ref: Skeletal, orientations: dict) -> dict:
    """The total turn from the thorax to the head, rest to pose, in each skeleton. A chain of n
    joints carries at least total / n at one of them (the angles of composed rotations add at
    most), so the fit's neck and head cannot both stay under half the total."""
    inverse = {f: r for r, f in orientations.items()}
    turn = lambda s, a, b: _angle_deg(np.swapaxes(s.globals[:, s.index(a)], -1, -2) @ s.globals[:, s.index(b)])  # noqa: E731
    a, b = NECK_CHAIN
    return {"fit": [a, b], "reference": [inverse[a], inverse[b]], "fit_deg": _stats(turn(fit, a, b)),
            "reference_deg": _stats(turn(ref, inverse[a], inverse[b]))}


def local_entries(skeleton: Skeletal, names) -> dict:
    return {n: _stats(_angle_deg(skeleton.locals[:, skeleton.index(n)])) for n in names if n in skeleton.names}


def segment_pairs(fit: Skeletal, joints: dict) -> list[tuple[str, str, str, str]]:
    """(fit joint, fit child, reference joint, reference child) for every mapped joint whose
    mapped child is its child in the fit skeleton."""
    inverse = {v: k for k, v in joints.items()}
    pairs = []
    for child, ref_child in ((c, inverse[c]) for c in fit.names if c in inverse):
        parent = fit.parents[fit.index(child)]
        if parent >= 0 and fit.names[parent] in inverse:
            pairs.append((fit.names[parent], child, inverse[fit.names[parent]], ref_child))
    return pairs


def _turn_between(a, b) -> np.ndarray:
    """The smallest rotation taking unit vector a to unit vector b."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + c) if c > -0.999999 else -np.eye(3)


def segment_entries(fit: Skeletal, ref: Skeletal, joints: dict) -> dict:
    """Per mapped segment, the angle between the fit's and the reference's directions, and the
    same split as for orientations: ``constant_deg``, the angle between the mean directions in
    the reference joint's own axes (where the two skeletons put the segment's end joints), and
    ``without_constant_deg``, what is left per frame once that constant turn is removed."""
    out = {}
    for a, b, ra, rb in segment_pairs(fit, joints):
        fit_dir = fit.positions[:, fit.index(b)] - fit.positions[:, fit.index(a)]
        ref_dir = ref.positions[:, ref.index(rb)] - ref.positions[:, ref.index(ra)]
        frame = ref.globals[:, ref.index(ra)]
        local = [np.einsum("fji,fj->fi", frame, d) for d in (fit_dir, ref_dir)]
        fl, rl = (d / np.linalg.norm(d, axis=1, keepdims=True) for d in local)
        mf, mr = (v.mean(axis=0) / np.linalg.norm(v.mean(axis=0)) for v in (fl, rl))
        turned = fl @ _turn_between(mf, mr).T
        out[f"{a}->{b}"] = {"reference": f"{ra}->{rb}", **_stats(_between_deg(fit_dir, ref_dir)),
                            "constant_deg": float(np.degrees(np.arccos(np.clip(mf @ mr, -1.0, 1.0)))),
                            "without_constant_deg": _stats(_between_deg(turned, rl))}
    return out


def _label_index(labels) -> dict:
    """Capture label (subject prefix and case dropped) → its column."""
    from .fit import normalise_label

    return {normalise_label(n): i for i, n in enumerate(labels)}


def marker_axis(labels, points, line: str):
    """(F, 3) left − right axis of the capture's markers for ``line`` (None when the capture has
    none of the marker sets in ``MARKER_LINES``)."""
    index = _label_index(labels)
    for left, right in MARKER_LINES[line]:
        if all(n.lower() in index for n in left + right):
            # Every marker of the set in a frame, or NaN there: a left-front marker against the
            # mean of the right-front and right-back ones would turn the axis.
            mean = lambda names: points[:, [index[n.lower()] for n in names]].mean(axis=1)  # noqa: E731
            return mean(left) - mean(right), list(left + right)
    return None, None


def line_entries(fit: Skeletal, ref: Skeletal, joints: dict, labels, points) -> dict:
    inverse = {v: k for k, v in joints.items()}
    out = {}
    for line, (left, right) in FIT_LINES.items():
        axis, used = marker_axis(labels, points, line)
        if axis is None:
            continue
        fit_line = fit.positions[:, fit.index(left)] - fit.positions[:, fit.index(right)]
        entry = {"markers": used, "fit": _stats(_between_deg(fit_line, axis))}
        if left in inverse and right in inverse:
            ref_line = ref.positions[:, ref.index(inverse[left])] - ref.positions[:, ref.index(inverse[right])]
            entry.update(reference=_stats(_between_deg(ref_line, axis)), reference_joints=[inverse[left], inverse[right]])
        out[line] = entry
    return out


def landmark_entries(fit: Skeletal, ref: Skeletal, joints: dict, labels, points) -> dict:
    """Per mapped joint with skin landmarks in the capture (``JOINT_LANDMARKS``): the distance,
    mm, from each skeleton's joint centre to the landmarks' centroid (frames missing a landmark
    left out)."""
    index = _label_index(labels)
    out = {}
    for ref_joint, fit_joint in joints.items():
        names = JOINT_LANDMARKS.get(fit_joint)
        if not names or not all(n.lower() in index for n in names):
            continue
        centre = points[:, [index[n.lower()] for n in names]].mean(axis=1)
        distance = lambda s, j: np.linalg.norm(s.positions[:, s.index(j)] - centre, axis=-1) * 1e3  # noqa: E731
        out[fit_joint] = {"reference": ref_joint, "markers": list(names), "fit_mm": _stats(distance(fit, fit_joint)),
                          "reference_mm": _stats(distance(ref, ref_joint))}
    return out


def frame_window(meta: dict, fit_frames: int, ref_frames: int, offset: int | None) -> tuple[slice, int]:
    """Reference frames for the fit's frames, and the offset used. Without ``offset``: the
    reference has the fit's source frames (offset 0) or one more at the start (offset 1, as the
    CMU conversions add a reference pose)."""
    start = int(meta.get("hoikit_source_start", 0))
    source_frames = int(meta["hoikit_source_frames"]) if "hoikit_source_frames" in meta else None
    if offset is None:
        if source_frames is None:
            raise CompareError("the fit file does not record its source's frame count; give --offset "
                               "(reference frame = fit frame + offset)")
        offset = ref_frames - source_frames
        if offset not in (0, 1):
            raise CompareError(f"frame counts do not line up: the reference has {ref_frames} frames, the fit's "
                               f"source {source_frames}; give --offset if they are the same take")
    first = start + offset
    if first < 0 or first + fit_frames > ref_frames:
        raise CompareError(f"the fit's {fit_frames} frames from source frame {start} with offset {offset} run past "
                           f"the reference's {ref_frames} frames")
    return slice(first, first + fit_frames), offset


def check_joints(fit_names, ref_names, skeleton: Skeleton, source) -> None:
    """Every joint the profile names is in the reference (``ref_names``) and in the fit's body."""
    ref_names, fit_names = list(ref_names), list(fit_names)
    missing = [n for n in list(skeleton.joints) + list(skeleton.orientations) + list(skeleton.local)
               if n not in ref_names]
    if missing:
        raise CompareError(f"{source}: the reference has no joint {', '.join(sorted(set(missing)))} of the "
                           f"'{skeleton.name}' skeleton profile (it has {', '.join(ref_names[:8])}, ...)")
    unknown = [v for v in list(skeleton.joints.values()) + list(skeleton.orientations.values()) if v not in fit_names]
    if unknown:
        raise CompareError(f"the '{skeleton.name}' profile maps to joints the fit's body lacks: {', '.join(unknown)}")


def compare(fit_path, reference_path, skeleton: Skeleton, model, *, axes: str | None = None,
            scale: float | None = None, offset: int | None = None, markers=None) -> dict:
    """The comparison report (JSON-able) of a fit npz against a reference BVH; ``markers`` is a
    C3D (path) of the capture the fit was made from, for the hip and shoulder lines."""
    from .bvh import read_bvh

    fit, meta = fit_skeletal(fit_path, model)
    bvh = read_bvh(reference_path)
    from_capture = "hoikit_marker_labels" in meta
    axes = axes or (skeleton.capture_axes if from_capture else None) or "x,y,z"
    turn = parse_axes(axes)
    scale = skeleton.scale_m if scale is None else float(scale)
    if not scale > 0:
        raise CompareError(f"scale {scale:g}: metres per reference unit must be positive")
    check_joints(fit.names, bvh.joint_names, skeleton, reference_path)
    window, offset = frame_window(meta, len(fit.positions), bvh.num_frames, offset)
    ref = reference_skeletal(bvh, turn, scale, window)
    report = {"fit": str(fit_path), "reference": str(reference_path), "skeleton": skeleton.name, "axes": axes,
              "scale_m": scale, "offset": offset, "frames": len(fit.positions),
              "reference_frames": [window.start, window.stop],
              "orientation": {f: orientation_entry(fit, ref, f, r) for r, f in skeleton.orientations.items()},
              "local_deg": {"fit": local_entries(fit, FIT_LOCAL), "reference": local_entries(ref, skeleton.local)},
              "segments_deg": segment_entries(fit, ref, skeleton.joints)}
    ref_pos = np.array([ref.positions[:, ref.index(r)] for r in skeleton.joints]).transpose(1, 0, 2)
    fit_pos = np.array([fit.positions[:, fit.index(f)] for f in skeleton.joints.values()]).transpose(1, 0, 2)
    report["joint_distance_mm"] = _stats(np.linalg.norm(ref_pos - fit_pos, axis=-1).ravel() * 1e3)
    if all(j in skeleton.orientations.values() for j in NECK_CHAIN):
        report["neck_chain_deg"] = chain_entry(fit, ref, skeleton.orientations)
    if markers is not None:
        labels, points = _capture_points(markers, meta, len(fit.positions))
        report["lines_deg"] = line_entries(fit, ref, skeleton.joints, labels, points)
        report["landmarks_mm"] = landmark_entries(fit, ref, skeleton.joints, labels, points)
        placed = _placed_markers(fit, model, meta)
        if placed:
            captured = {n.upper(): points[:, i] for n, i in _label_index(labels).items()}
            for ref_joint, fit_joint in skeleton.orientations.items():
                entry = marker_convention(fit, ref, fit_joint, ref_joint, captured, placed)
                if entry:
                    report["orientation"][fit_joint]["marker_convention"] = entry
    return report


def _placed_markers(fit: Skeletal, model, meta) -> dict:
    """Label (upper case) → the fit's marker place on its shaped rest body (model axes, which are
    every joint's rest frame). Empty when the fit records no placement."""
    from .layouts import from_placement

    keys = ("labels", "vertex", "face", "barycentric", "offset")
    if not all(f"hoikit_marker_{k}" in meta for k in keys):
        return {}
    labels, vertex, face, bary, offset = (meta[f"hoikit_marker_{k}"] for k in keys)
    verts = np.asarray(model.v_template if fit.betas is None else model.shaped_vertices(fit.betas), np.float64)
    layout = from_placement([str(n) for n in labels], vertex, face, bary, offset, model)
    points = layout.surface_points(verts, np.asarray(model.faces))
    return {str(n).upper(): p for n, p in zip(layout.labels, points)}


def _capture_points(path, meta, frames):
    """(labels, (F, P, 3) metres) of the fit's frames of a C3D capture."""
    from .animation import c3d_points_m
    from .c3d import read_c3d

    c3d = read_c3d(path)
    start = int(meta.get("hoikit_source_start", 0))
    if "hoikit_source_frames" in meta and int(meta["hoikit_source_frames"]) != c3d.num_frames:
        raise CompareError(f"{path}: {c3d.num_frames} frames, but the fit was made from a capture of "
                           f"{int(meta['hoikit_source_frames'])}")
    if start + frames > c3d.num_frames:
        raise CompareError(f"{path}: {c3d.num_frames} frames, too few for the fit's {frames} from frame {start}")
    return c3d.labels, c3d_points_m(c3d, start, start + frames).astype(np.float64)


def table(report: dict) -> str:
    """The comparison as the text table ``hoikit compare`` prints."""
    def med(s):
        return "–" if s is None or s.get("median") is None else f"{s['median']:.1f}°"

    def mm(s):
        return "–" if s.get("median") is None else f"{s['median']:.0f} mm"

    rows = [("measure", "fit", "reference")]
    for fit_joint, o in report["orientation"].items():
        rows.append((f"{fit_joint} orientation vs {o['reference']}", med(o["angle_deg"]),
                     f"constant part {o['offset_angle_deg']:.1f}° {o['offset_deg']}, rest {med(o['without_offset_deg'])}"))
        if "marker_convention" in o:
            c = o["marker_convention"]
            rows.append(("  without the markers' rest convention", med(c["without_deg"]),
                         f"convention {c['angle_deg']:.1f}° {c['turn_deg']} from {'/'.join(c['markers'])}"))
    if "neck_chain_deg" in report:
        c = report["neck_chain_deg"]
        rows.append((f"total turn {' -> '.join(c['fit'])} (reference {' -> '.join(c['reference'])})", med(c["fit_deg"]),
                     med(c["reference_deg"])))
    for line, e in report.get("lines_deg", {}).items():
        rows.append((f"{line} line vs {'/'.join(e['markers'])} left-right", med(e["fit"]), med(e.get("reference"))))
    fit_local, ref_local = report["local_deg"]["fit"], report["local_deg"]["reference"]
    rows.append(("local rotation " + " / ".join(fit_local), " / ".join(med(s) for s in fit_local.values()),
                 " / ".join(f"{k} {med(s)}" for k, s in ref_local.items())))
    for seg, s in report["segments_deg"].items():
        rows.append((f"direction {seg}", med(s), f"{s['reference']}: constant part {s['constant_deg']:.1f}°, "
                     f"rest {med(s['without_constant_deg'])}"))
    for joint, e in report.get("landmarks_mm", {}).items():
        rows.append((f"{joint} to {'/'.join(e['markers'])}", mm(e["fit_mm"]), f"{e['reference']} {mm(e['reference_mm'])}"))
    distance = report["joint_distance_mm"]["median"]
    rows.append(("joint distance (mapped joints)", "–" if distance is None else f"{distance:.1f} mm", ""))
    width = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, width)).rstrip() for r in rows)


def write_report(report: dict, path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(report, indent=1, allow_nan=False))
