"""Auto-grasp (issue 11): close a placed hand onto an object, without any checkpoint.

``auto_grasp`` closes the fingers of a posed body's hand (and turns its wrist a little) until
they touch the object, pushing every hand vertex out of it, within the joint limits and near the
flat hand (``hoikit-fit``'s ``grasp``; the method is in its module docs). ``place_hand`` puts
the body so that its hand's palm faces the object from an approach direction, fingers across the
object's long axis, for a grasp with no captured pose to start from.

Coordinates are model coordinates (metres, Y up), for the body and the object alike.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from . import _native, rotations
from .spatial import MeshIndex, principal_axes

DIGITS = ("thumb", "index", "middle", "ring", "pinky")
CONTACT_M = 0.002  # a digit this close to the surface touches it (the 2 mm)
# (wrap axis, palm shift / half length, fingers turned up), tried in turn: fingers across the
# longest axis, across the next, the palm a third of the way to either end; then the same with the
# hand turned over (fingers up, thumb below); then two thirds of the way to either end.
PLACEMENTS = ((0, 0.0, False), (1, 0.0, False), (0, 0.33, False), (0, -0.33, False),
              (0, 0.0, True), (1, 0.0, True), (0, 0.33, True), (0, -0.33, True),
              (0, 0.66, False), (0, -0.66, False), (0, 0.66, True), (0, -0.66, True))
DOWN = np.array([0.0, -1.0, 0.0])  # gravity in model axes (Y up), as the physics check has it
PALM_GAP_M = 0.012  # place_hand puts the palm this far in front of the object
PALM_RADIUS_M = 0.03  # place_hand puts the palm over the object's material within this of its centre line
SQUEEZE_M: float = _native.GRASP_SQUEEZE_M  # how deep the fingertips press in (the solver's default)
PINCH_GAP_M = 0.03  # a pinch's palm is held this far off: only the fingertips reach
LATERAL_GAP_M = 0.001  # a lateral grasp's index finger is placed this far below the object
LATERAL_MAX_THICKNESS_M = 0.02  # what fits between the thumb and the curled index
LATERAL_REACH_M = 0.06  # how far into the object from its end a lateral grasp may hold it
# A lateral grasp's fingers curled into a fist: flexion (rad) of each finger's joints 1-3, the
# index a little more open (the object lies on the side of its middle segment)
CURL_RAD = {"index": (1.2, 1.5, 0.6), "middle": (1.4, 1.6, 0.8), "ring": (1.4, 1.6, 0.8), "pinky": (1.4, 1.6, 0.8)}
# How the curled index's middle segment meets the object: the object leaves the fist this far
# (degrees) from the fingers' direction towards the palm's normal
LATERAL_EXIT_DEG = 60.0
# (how far in from the object's end the index holds it (m), the thumb below the object), tried in turn
LATERAL_PLACEMENTS = ((0.03, False), (0.015, False), (0.045, False), (0.03, True), (0.015, True), (0.045, True))


class Kind(NamedTuple):
    digits: tuple  # which digits close onto the object (DIGITS order)
    gap: float  # how far from the object the hand is placed
    held: tuple = (False,) * 5  # which digits keep their start pose (a lateral grasp's fist)
    needs: tuple = ("thumb",)  # the grasp holds when these digits touch...
    count: int = 3  # ...and at least this many in all


# A power grasp closes the whole hand with the palm near the object; a pinch (precision) grasp
# closes the thumb, index and middle finger with the palm held off, so only the fingertips reach;
# a lateral (key) grasp curls the fingers into a fist and presses a thin object between the thumb
# pad and the side of the index finger.
KINDS = {"power": Kind((True,) * 5, PALM_GAP_M), "pinch": Kind((True, True, True, False, False), PINCH_GAP_M),
         "lateral": Kind((True, True, False, False, False), LATERAL_GAP_M, (False, False, True, True, True),
                         needs=("thumb", "index"), count=2)}


@dataclass
class Grasp:
    pose: np.ndarray            # (J, 3) local axis-angle, the hand's joints closed
    betas: np.ndarray
    transl: np.ndarray          # (3,)
    side: str
    digit_distance_m: np.ndarray  # (5,) per digit (DIGITS order), its outer segments' distance to the surface
    penetration_depth_m: float
    rounds: int
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    def touching(self, contact_m: float = CONTACT_M) -> list[str]:
        return [d for d, x in zip(DIGITS, self.digit_distance_m) if x <= contact_m]

    def _enough(self, digits: list[str]) -> bool:
        """What the grasp's kind holds by (``Kind.needs``, ``Kind.count``) is among ``digits``."""
        kind = KINDS[self.info.get("kind", "power")]
        return set(kind.needs) <= set(digits) and len(digits) >= kind.count

    def holds(self, contact_m: float = CONTACT_M) -> bool:
        """Thumb plus at least two fingers touch (a lateral grasp: thumb and index)."""
        return self._enough(self.touching(contact_m))

    def pressed(self) -> list[str]:
        """The digits pressing into the object (at least half the squeeze): a digit that only
        comes near holds nothing in the physics check."""
        depth = -0.5 * self.info.get("squeeze_m", 0.0)
        return [d for d, x in zip(DIGITS, self.info.get("digit_signed_m", ())) if x <= min(depth, 0.0)]

    def grips(self) -> bool:
        """Holds, and the digits it holds by press."""
        return self.holds() and self._enough(self.pressed())


def _object_index(vertices, triangles) -> MeshIndex:
    v = np.ascontiguousarray(vertices, dtype=np.float32)
    if v.ndim != 2 or v.shape[1] != 3 or not len(v):
        raise ValueError(f"object vertices must have shape (V, 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("object vertices contain NaN or infinite values")
    return MeshIndex(v, triangles)


def palm_frame(model, side: str = "right", betas=None):
    """(centre, normal out of the palm, fingers' direction) of the rest pose's hand."""
    names = model.joint_names
    j = dict(zip(names, model.joints_rest(betas).astype(np.float64)))
    try:
        wrist, index1, pinky1, middle1 = (j[f"{side}_{n}"] for n in ("wrist", "index1", "pinky1", "middle1"))
    except KeyError:
        raise ValueError(f"{model.kind} body: no {side} hand joints (side must be 'left' or 'right')") from None
    normal = np.cross(index1 - wrist, pinky1 - wrist) * (1.0 if side == "right" else -1.0)
    fingers = middle1 - wrist
    normal /= np.linalg.norm(normal)
    fingers -= normal * (fingers @ normal)
    return (wrist + middle1) / 2.0, normal, fingers / np.linalg.norm(fingers)


def _frame(x, y):
    """The rotation whose columns are x, y and x × y (x, y orthonormal)."""
    return np.stack([x, y, np.cross(x, y)], axis=1)


def place_hand(model, vertices, triangles, approach=(0.0, 0.0, -1.0), side: str = "right", betas=None,
               gap: float = PALM_GAP_M, index: MeshIndex | None = None, wrap: int = 0, shift: float = 0.0,
               fingers_up: bool = False):
    """A body pose ``(pose (J, 3), transl (3,))`` that puts the ``side`` hand ``gap`` metres in
    front of the object, coming along ``approach`` (the direction from the hand to the object),
    palm towards it, fingers across the object's longest axis (``wrap=1``: across the next one),
    the palm ``shift`` metres along that axis from the centre. The fingers point down where they
    can (they curl under the object and carry its weight; ``fingers_up`` turns the hand over).
    The rest of the body is its rest pose turned and moved as a whole (no arm reaching is solved)."""
    v = np.asarray(vertices, dtype=np.float64)
    a = _direction(approach)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    # fingers wrap the object: across its longest principal axis that is not the approach
    axes = principal_axes(np.cov((v - v.mean(axis=0)).T))[1][:, ::-1]
    usable = [x for x in axes.T if abs(x @ a) < 0.9] or [axes[:, 0]]
    long_axis = usable[min(wrap, len(usable) - 1)]
    long_axis = long_axis - a * (long_axis @ a)
    long_axis /= np.linalg.norm(long_axis)
    centre = centre + long_axis * shift
    fingers = np.cross(long_axis, a)
    fingers /= np.linalg.norm(fingers)
    if (fingers @ DOWN < -1e-9) != fingers_up:  # the principal axis' sign is arbitrary: choose it
        fingers = -fingers
    palm, normal, rest_fingers = palm_frame(model, side, betas)
    rot = _frame(a, fingers) @ _frame(normal, rest_fingers).T  # the palm faces along the approach
    # the palm over material: the object's nearest face within a palm's radius of the centre line
    rel = v - centre
    depth = rel @ -a
    across = np.linalg.norm(rel - np.outer(rel @ a, a), axis=1)
    near = across <= max(PALM_RADIUS_M, float(np.sort(across)[min(len(across) - 1, 16)]))
    target = centre - a * (depth[near].max() + gap)
    # The rest hand is not flat (the thumb stands out of the palm): back off until nothing is
    # inside, the forearm included (the grasp only moves the hand).
    return _body_at(model, np.zeros((model.num_joints, 3), np.float64), rot, palm, target, -a,
                    index or _object_index(vertices, triangles), betas)


def _direction(approach) -> np.ndarray:
    a = np.asarray(approach, dtype=np.float64).reshape(3)
    if not np.linalg.norm(a) > 0 or not np.all(np.isfinite(a)):
        raise ValueError(f"approach {tuple(a)} is not a direction")
    return a / np.linalg.norm(a)


def _body_at(model, pose, rot, point, target, back, index: MeshIndex, betas):
    """``(pose, transl)``: the body in ``pose`` turned as a whole by ``rot`` about its pelvis and
    moved so that its rest-frame ``point`` lands on ``target``, then moved along ``back`` until
    no vertex is inside the object."""
    pelvis = model.joints_rest(betas).astype(np.float64)[0]
    transl = target - pelvis - rot @ (point - pelvis)
    pose[0] = rotations.matrix_to_aa(rot.astype(np.float32)).astype(np.float64)
    body = np.arange(model.num_vertices)
    for _ in range(20):
        depth = start_depth(model, index, body, pose, transl, betas)
        if depth <= 0.0:
            break
        transl = transl + back * (depth + 0.002)
    return pose, transl


def curled(model, pose, side: str = "right", betas=None) -> np.ndarray:
    """``pose`` (J, 3) with the ``side`` hand's fingers curled into a fist (``CURL_RAD``), each
    joint flexed about its hinge: across its bone, towards the palm (the limits' convention)."""
    names = model.joint_names
    rest = model.joints_rest(betas).astype(np.float64)
    normal = palm_frame(model, side, betas)[1]
    out = np.array(pose, np.float64).reshape(model.num_joints, 3)
    for digit, angles in CURL_RAD.items():
        chain = [names.index(f"{side}_{digit}{k}") for k in (1, 2, 3)]
        for k, (j, angle) in enumerate(zip(chain, angles)):
            bone = rest[chain[k + 1]] - rest[j] if k < 2 else rest[j] - rest[chain[k - 1]]
            hinge = np.cross(bone, normal)
            out[j] = angle * hinge / np.linalg.norm(hinge)
    return out


def _lateral_axes(vertices, approach):
    """(thin axis pointing up, the approach across it) for a lateral grasp of the object from
    ``approach``, or ValueError when the object is too thick where the hand would hold it."""
    v = np.asarray(vertices, np.float64)
    a = _direction(approach)
    thin = principal_axes(np.cov((v - v.mean(axis=0)).T))[1][:, 0]
    if abs(thin @ a) > 0.9:
        raise ValueError("a lateral grasp holds a thin object by its flat sides: this approach meets one of "
                         "them face on (approach along the object's length or width instead)")
    thin = thin if thin @ -DOWN >= 0 else -thin
    across = a - thin * (a @ thin)
    across /= np.linalg.norm(across)
    along = v @ across
    end = v[along <= along.min() + LATERAL_REACH_M]
    thick = float(np.ptp(end @ thin))
    if thick > LATERAL_MAX_THICKNESS_M:
        raise ValueError(f"the object is {thick * 1e3:.0f} mm thick where a lateral grasp would hold it; "
                         f"it holds things up to {LATERAL_MAX_THICKNESS_M * 1e3:.0f} mm thick between the thumb "
                         "and the side of the index finger")
    return thin, across


def place_lateral(model, vertices, triangles, approach=(1.0, 0.0, 0.0), side: str = "right", betas=None,
                  inset: float = 0.03, thumb_below: bool = False, index: MeshIndex | None = None):
    """A body pose ``(pose (J, 3), transl (3,))`` for a lateral grasp: the fingers curled into a
    fist, the side of the index finger's middle segment ``LATERAL_GAP_M`` under the thin object's
    flat side, ``inset`` metres in from its end nearest the hand (coming along ``approach``), the
    thumb above the object (``thumb_below``: turned over). ValueError when the object is too
    thick or the approach meets its flat side face on."""
    v = np.asarray(vertices, dtype=np.float64)
    thin, across = _lateral_axes(v, approach)
    if thumb_below:
        thin = -thin
    names = model.joint_names
    pose = curled(model, np.zeros((model.num_joints, 3)), side, betas)
    verts, _ = model.forward(pose[None].astype(np.float32), betas=betas)
    centre, normal, fingers = palm_frame(model, side, betas)
    joints = model.joints_rest(betas).astype(np.float64)
    radial = joints[names.index(f"{side}_index1")] - joints[names.index(f"{side}_middle1")]
    radial -= normal * (radial @ normal) + fingers * (radial @ fingers)
    radial /= np.linalg.norm(radial)
    # where the object rests: the most radial points of the curled index's middle segment
    middle = verts[0][np.asarray(model.weights).argmax(axis=1) == names.index(f"{side}_index2")].astype(np.float64)
    out = (middle - centre) @ radial
    rest_point = middle[out >= out.max() - 0.002].mean(axis=0)
    exit_ = math.cos(math.radians(LATERAL_EXIT_DEG)) * fingers + math.sin(math.radians(LATERAL_EXIT_DEG)) * normal
    rot = _frame(thin, across) @ _frame(radial, exit_ / np.linalg.norm(exit_)).T
    along = v @ across
    held = v[along <= along.min() + 2 * inset]
    lowest = float((held @ thin).min())
    target = v.mean(axis=0) + across * (along.min() + inset - v.mean(axis=0) @ across)
    target += thin * (lowest - target @ thin - LATERAL_GAP_M)
    # the thumb or a knuckle in the object: slide the hand back off its end
    return _body_at(model, pose, rot, rest_point, target, -across, index or _object_index(vertices, triangles), betas)


def hand_joint_names(names, side: str) -> list[str]:
    """The ``side`` hand's joints among ``names``: the wrist and the digits' three joints each."""
    return [n for n in names if n == f"{side}_wrist" or
            (n.startswith(f"{side}_") and n[len(side) + 1:].rstrip("123") in DIGITS)]


def digit_vertices(model, side: str) -> list[np.ndarray]:
    """Per digit (DIGITS order), the vertices whose dominant joint is its middle or end segment
    (the Rust solver's "two outer segments")."""
    names = model.joint_names
    dominant = np.asarray(model.weights).argmax(axis=1)
    return [np.flatnonzero(np.isin(dominant, [names.index(f"{side}_{d}{k}") for k in (2, 3)])) for d in DIGITS]


def hand_vertices(model, side: str) -> np.ndarray:
    """Indices of the vertices skinned to the ``side`` hand (weight ≥ 0.5 on wrist and digits)."""
    names = model.joint_names
    joints = [names.index(n) for n in hand_joint_names(names, side)]
    return np.flatnonzero(np.asarray(model.weights)[:, joints].sum(axis=1) >= 0.5)


def start_depth(model, index: MeshIndex, hand, pose, transl, betas=None) -> float:
    """How deep (m) the posed hand's deepest vertex is inside the object (0 when none is)."""
    verts, _ = model.forward(np.asarray(pose, np.float32)[None], betas=None if betas is None or not len(betas) else betas,
                             transl=np.asarray(transl, np.float32)[None])
    p = verts[0][hand]
    lo, hi = index.bounds
    p = p[((p >= lo) & (p <= hi)).all(axis=1)]  # only these can be inside (most of a body is far)
    return float(max(0.0, -index.signed_distances(p).min())) if len(p) else 0.0


def auto_grasp(model, vertices, triangles, pose=None, transl=None, betas=None, side: str = "right", approach=None,
               rounds: int = 40, contact_m: float = CONTACT_M, wrist_range_rad: float = 0.15,
               squeeze_m: float = SQUEEZE_M, correctives: bool = True, physics: bool = True,
               kind: str = "auto") -> Grasp:
    """Close the ``side`` hand of the body posed by ``pose`` (J, 3), ``transl`` and ``betas`` onto
    the object ``(vertices, triangles)``. Without ``pose`` the hand is placed first
    (``place_hand`` along ``approach``, default −Z: coming from in front of the object), and the
    placements are tried in turn until one grips or, with ``physics`` (and pybullet installed),
    until one holds the object in the thesis' physics check. A hand that starts more than 1 cm
    inside the object is refused (ValueError). ``kind`` (``KINDS``): "power" closes the whole hand,
    "pinch" the thumb, index and middle finger with the palm held off the object, "lateral" curls
    the fingers into a fist and closes the thumb on a thin object lying on the side of the index
    (``place_lateral``; a given ``pose`` keeps its thumb and wrist, its fingers made a fist);
    "auto" tries the power placements, then the pinch ones, then, when the object is thin enough,
    the lateral ones (a given ``pose``: power)."""
    if kind not in KINDS and kind != "auto":
        raise ValueError(f"unknown grasp kind {kind!r}; use one of auto, {', '.join(KINDS)}")
    kinds = tuple(KINDS) if kind == "auto" else (kind,)
    index = _object_index(vertices, triangles)
    betas = np.zeros(0) if betas is None else np.asarray(betas, np.float64).ravel()
    solve = lambda p, t, n, k: _close(model, index, p, t, betas, side, n, contact_m, wrist_range_rad,  # noqa: E731
                                      squeeze_m, correctives, KINDS[k].digits, KINDS[k].held)
    if pose is not None:
        if kinds[0] == "lateral":  # the user's hand and thumb, the fingers made a fist
            pose = curled(model, pose, side, betas if len(betas) else None)
        g = solve(pose, transl, rounds, kinds[0])
        g.info["kind"] = kinds[0]
        return g
    from . import physics as bullet

    judge = physics and bullet.available()
    started, best = time.perf_counter(), None
    a = approach if approach is not None else (0.0, 0.0, -1.0)
    half = 0.5 * float(np.ptp(np.asarray(vertices, np.float64), axis=0).max())
    score = lambda x: (x.info.get("stable", False), x.grips(), x.holds(contact_m), len(x.pressed()),  # noqa: E731
                       len(x.touching(contact_m)), -x.penetration_depth_m)
    if "lateral" in kinds:
        try:
            _lateral_axes(vertices, a)
        except ValueError:
            if kind == "lateral":
                raise
            kinds = tuple(k for k in kinds if k != "lateral")  # "auto": the object does not allow one
    # A candidate is judged once it holds (thumb plus two fingers within contact_m), taken once it
    # grips (they press) or, judged, once it holds the object in the physics check.
    for name, k, placement in _candidates(kinds):
        p, t, g_info = _place(model, vertices, triangles, a, side, betas if len(betas) else None, index, name, placement, half)
        g = solve(p, t, rounds if k == 0 else max(1, rounds // 2), name)  # the fallbacks get half the rounds
        g.info["placement"] = {"candidate": k, **g_info}
        g.info["kind"] = name
        if judge and g.holds(contact_m):
            g.info["physics"] = _physics(model, g, vertices, triangles)
            g.info["stable"] = g.info["physics"]["stable"]
        if best is None or score(g) > score(best):
            best = g
        if g.info.get("stable") if judge else g.grips():
            break
    best.seconds = time.perf_counter() - started
    return best


def candidates(model, vertices, triangles, approach=None, side: str = "right", betas=None, **options):
    """A few distinct grasps to choose from: one per kind the object allows (``KINDS`` order), each
    the search ``auto_grasp`` runs for that kind. Returns ``(grasps, refused)``: the grasps, and per
    kind the object does not allow (a lateral grasp of a thick object) the reason."""
    grasps, refused = [], {}
    for kind in KINDS:
        try:
            grasps.append(auto_grasp(model, vertices, triangles, side=side, betas=betas, approach=approach, kind=kind,
                                     **options))
        except ValueError as err:
            if kind != "lateral" or not grasps:  # bad input fails the first kind already
                raise
            refused[kind] = str(err)
    return grasps, refused


def _candidates(kinds):
    """(kind, number, placement) in the order they are tried."""
    for name in kinds:
        for k, placement in enumerate(LATERAL_PLACEMENTS if name == "lateral" else PLACEMENTS):
            yield name, k, placement


def _place(model, vertices, triangles, approach, side, betas, index, name, placement, half):
    """(pose, transl, what the report says of the placement) of one candidate."""
    if name == "lateral":
        inset, below = placement
        p, t = place_lateral(model, vertices, triangles, approach, side, betas, inset=inset, thumb_below=below, index=index)
        return p, t, {"inset_m": inset, "thumb_below": below}
    wrap, shift, up = placement
    p, t = place_hand(model, vertices, triangles, approach, side, betas, gap=KINDS[name].gap, index=index, wrap=wrap,
                      shift=shift * half, fingers_up=up)
    return p, t, {"wrap": wrap, "shift_m": round(shift * half, 4), "fingers_up": up}


def _physics(model, g: Grasp, vertices, triangles) -> dict:
    """The thesis' check of one grasp (the body fixed, gravity on the object)."""
    from . import physics as bullet

    verts, _ = model.forward(g.pose[None], betas=g.betas if len(g.betas) else None,
                             transl=np.asarray(g.transl, np.float32)[None])
    try:
        r = bullet.stability(verts[0], model.faces, np.asarray(vertices, np.float32), np.asarray(triangles))
        return {"stable": bool(r.stable), "stable_ratio": float(r.stable), "object_displacement_mm": float(r.displacement_m) * 1e3}
    except ValueError as err:  # e.g. the object deep inside the body: no simulation, no hold
        return {"stable": False, "stable_ratio": 0.0, "object_displacement_mm": None, "physics_problem": str(err)}


def _close(model, index, pose, transl, betas, side, rounds, contact_m, wrist_range_rad, squeeze_m, correctives,
           digits=KINDS["power"].digits, held=KINDS["power"].held) -> Grasp:
    pose = np.ascontiguousarray(np.asarray(pose, np.float64).reshape(model.num_joints, 3))
    transl = np.zeros(3) if transl is None else np.asarray(transl, np.float64).reshape(3)
    started = time.perf_counter()
    d = _native.grasp_auto(model._m, index._native, pose, betas.tolist(), transl.tolist(), side=side, rounds=rounds,
                           contact_m=contact_m, wrist_range_rad=wrist_range_rad, squeeze_m=squeeze_m,
                           correctives=correctives, digits=list(digits), held=list(held))
    return Grasp(np.asarray(d["pose"], np.float32), betas, transl, side, np.asarray(d["digit_distance_m"]),
                 float(d["penetration_depth_m"]), int(d["rounds"]), time.perf_counter() - started,
                 {"digit_signed_m": [float(x) for x in d["digit_signed_m"]], "squeeze_m": float(squeeze_m)})


def report(model, grasp: Grasp, vertices, triangles, contact_m: float = CONTACT_M, physics: bool = True) -> dict:
    """The issue's per-grasp report: penetration volume (cm³) and depth (mm) of the posed body in
    the object, the digits in contact, whether the grasp holds (thumb plus two fingers) and, with
    ``physics``, the thesis' stability verdict (``hoikit.physics``: the body fixed, gravity on the
    object, stable when it moves under 1 mm in 5 steps)."""
    from . import metrics
    from . import physics as bullet

    verts, _ = model.forward(grasp.pose[None], betas=grasp.betas if len(grasp.betas) else None,
                             transl=np.asarray(grasp.transl, np.float32)[None])
    obj = (np.asarray(vertices, np.float32), np.asarray(triangles))
    verdict = {}
    if physics and not bullet.available():  # Blender's bundled wheel has no pybullet
        verdict = {"stable": None, "stable_ratio": None, "object_displacement_mm": None,
                   "physics_problem": f"pybullet is not installed (pip install {bullet.PYBULLET_REQUIREMENT})"}
    elif physics:  # the check auto_grasp ran on this very grasp, or a new one
        verdict = grasp.info.get("physics") or _physics(model, grasp, vertices, triangles)
    return {**verdict, "side": grasp.side, "kind": grasp.info.get("kind", "power"), "fingers_in_contact": grasp.touching(contact_m),
            "digit_distance_mm": [round(float(d) * 1e3, 3) for d in grasp.digit_distance_m],
            "holds": grasp.holds(contact_m), "contact_ratio": 1.0 if grasp.holds(contact_m) else 0.0,
            "penetration_depth_mm": float(metrics.penetration(obj, verts[0])["max"]) * 1e3,
            "penetration_volume_cm3": metrics.penetration_volume((verts[0], model.faces), obj),
            "rounds": grasp.rounds, "seconds": round(grasp.seconds, 4), "placement": grasp.info.get("placement")}
