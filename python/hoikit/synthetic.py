"""A synthetic pick-and-carry take (issue 11's swap tests and benchmark, and a demo of *Swap prop*).

The open body walks up to a box standing in front of its right hand, closes the hand on it with
an auto-grasp, lifts it, carries it for ``carry_s`` seconds, puts it down, opens the hand and walks
on. Everything is built from the body model and the grasp solver, nothing is keyed by hand:

    take = synthetic.pick_and_carry()        # dict of write_take's arguments
    contact.write_take("carry.npz", **take)

``carry_with_both_hands`` does the same with both hands on one prop (a handle in each).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import grasp
from .physics import _kabsch


def box_mesh(size) -> tuple[np.ndarray, np.ndarray]:
    """A closed box centred on the origin, triangles counter-clockwise seen from outside,
    each face split into a 6 × 6 grid (so the contact module sees its vertices)."""
    size = np.asarray(size, np.float64) / 2
    verts, faces = [], []
    n = 6
    for axis in range(3):
        for sign in (1.0, -1.0):
            u, w = [(axis + 1) % 3, (axis + 2) % 3][:: int(sign)]
            g = np.linspace(-1.0, 1.0, n + 1)
            base = len(verts)
            for a in g:
                for b in g:
                    p = np.zeros(3)
                    p[axis], p[u], p[w] = sign, a, b
                    verts.append(p * size)
            for i in range(n):
                for j in range(n):
                    k = base + i * (n + 1) + j
                    faces += [[k, k + n + 1, k + n + 2], [k, k + n + 2, k + 1]]
    v, f = np.array(verts), np.array(faces, np.int64)
    # one orientation for all: outward normals
    tri = v[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", normal, tri.mean(axis=1)) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def _walk(model, frames: int, phase0: float = 0.0) -> np.ndarray:
    """(frames, J, 3) hip and knee swings of a walk (1 step per 0.5 s at 30 fps)."""
    names = model.joint_names
    pose = np.zeros((frames, model.num_joints, 3))
    t = phase0 + np.arange(frames) * (2 * np.pi / 30.0)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pose[:, names.index(f"{side}_hip"), 0] = 0.35 * sign * np.sin(t)
        pose[:, names.index(f"{side}_knee"), 0] = 0.5 * np.maximum(0.0, sign * np.sin(t + 1.2))
    return pose


def _smooth(n: int) -> np.ndarray:
    x = np.linspace(0.0, 1.0, n)
    return x * x * (3 - 2 * x)


def pick_and_carry(model=None, size=(0.06, 0.14, 0.06), side: str = "right", fps: float = 30.0,
                   carry_s: float = 3.0, walk_m: float = 0.6, lift_m: float = 0.08) -> dict:
    """The take's arrays (``contact.write_take`` keywords; object embedded, model "open").

    Phases, at ``fps``: approach (1 s, walking ``walk_m``), close the hand (0.33 s), lift and carry
    (``carry_s``, walking 1.5 ``walk_m``), put down (the last 0.33 s of the carry), open the hand
    (0.33 s), walk on (1 s). The box stands with its long side across the fingers."""
    from . import open_body
    model = model or open_body()
    box_v, box_f = box_mesh(size)
    rot, rest_centre, closed = _box_in_hand(model, side, size, box_v, box_f)
    hand = [model.joint_names.index(n) for n in grasp.hand_joint_names(model.joint_names, side)]

    pose, trans, amount, (b, n_close, n_carry) = _timeline(model, fps, carry_s, walk_m, 1.5 * walk_m)
    frames = len(pose)
    pose[:, hand] = amount[:, None, None] * closed.pose[hand].astype(np.float64)
    # lift and lower by the shoulder (the box follows the palm rigidly while it is held)
    shoulder = model.joint_names.index(f"{side}_shoulder")
    lift = np.zeros(frames)
    lift[b:b + n_close] = _smooth(n_close)
    lift[b + n_close:b + n_carry - n_close] = 1.0
    lift[b + n_carry - n_close:b + n_carry] = _smooth(n_close)[::-1]
    pose[:, shoulder] = lift[:, None] * _raise(model, side, shoulder, lift_m)
    palm = _palm_vertices(model, side)
    verts, _ = model.forward(pose.astype(np.float32), transl=trans.astype(np.float32))
    obj_r = np.repeat(rot[None], frames, axis=0)
    obj_t = np.repeat(rest_centre[None], frames, axis=0)
    ref = verts[b][palm].astype(np.float64)
    for f in range(b, b + n_carry):
        r, t, _ = _kabsch(ref, verts[f][palm].astype(np.float64))
        obj_r[f], obj_t[f] = r @ rot, r @ rest_centre + t
    obj_r[b + n_carry:], obj_t[b + n_carry:] = obj_r[b + n_carry - 1], obj_t[b + n_carry - 1]
    return {"model": "open", "poses": pose.astype(np.float32), "trans": trans.astype(np.float32),
            "object_vertices": box_v, "object_faces": box_f, "object_name": "box",
            "object_rotations": obj_r, "object_translations": obj_t, "framerate": fps}


def _timeline(model, fps: float, carry_s: float, walk_m: float, carry_m: float):
    """The takes' phases at ``fps``: approach (1 s, walking ``walk_m``), close the hand (1/3 s,
    standing), carry (``carry_s``, walking ``carry_m``), open the hand (1/3 s, standing), walk on
    (1 s). Returns the legs' poses (F, J, 3), the body's translation (F, 3), how far the hands are
    closed (F,: 0 open, 1 closed) and (first carry frame, closing frames, carry frames)."""
    n_walk, n_close, n_carry = int(fps), int(fps / 3), int(carry_s * fps)
    frames = 2 * n_walk + 2 * n_close + n_carry
    pose = _walk(model, frames)
    forward = np.array([0.0, 0.0, 1.0])
    speed = np.zeros(frames)
    speed[:n_walk] = walk_m / n_walk
    speed[n_walk + n_close:n_walk + n_close + n_carry] = carry_m / n_carry
    speed[frames - n_walk:] = walk_m / n_walk
    pose[speed == 0] = 0.0
    travel = np.concatenate([[0.0], np.cumsum(speed)[:-1]])
    trans = travel[:, None] * forward - walk_m * forward
    amount = np.zeros(frames)
    a, b = n_walk, n_walk + n_close
    amount[a:b] = _smooth(n_close)
    amount[b:b + n_carry] = 1.0
    amount[b + n_carry:b + n_carry + n_close] = _smooth(n_close)[::-1]
    return pose, trans, amount, (b, n_close, n_carry)


def _box_in_hand(model, side: str, size, box_v, box_f):
    """(rotation, centre, grasp): the box standing 12 mm in front of the rest pose's ``side``
    palm (moved off until the hand is clear of it), its long side across the fingers, and the
    hand's auto-grasp on it."""
    centre, normal, fingers = grasp.palm_frame(model, side)
    long_axis = np.cross(normal, fingers)
    rot = np.stack([fingers, long_axis, normal], axis=1)  # box x across the palm, y along it
    # the box axes: its size[1] (long) along long_axis, size[0] along fingers, size[2] along normal
    rest_centre = centre + normal * (size[2] / 2 + 0.012)
    zero, hand_v = np.zeros((model.num_joints, 3)), grasp.hand_vertices(model, side)
    for _ in range(20):  # the rest thumb stands out of the palm: move the box off until clear
        world_box = box_v @ rot.T + rest_centre
        depth = grasp.start_depth(model, grasp.MeshIndex(world_box.astype(np.float32), box_f), hand_v, zero, np.zeros(3))
        if depth <= 0.0:
            break
        rest_centre = rest_centre + normal * (depth + 0.002)
    return rot, rest_centre, grasp.auto_grasp(model, world_box, box_f, pose=zero, side=side)


def carry_with_both_hands(model=None, size=(0.06, 0.14, 0.06), fps: float = 30.0, carry_s: float = 2.0,
                          walk_m: float = 0.6) -> dict:
    """A two-handed take (``contact.write_take`` keywords): one rigid prop with a handle box in
    front of each rest palm (as ``pick_and_carry`` places its box), both hands closing on it
    together, carrying it ``carry_s`` seconds while walking ``walk_m``, and letting go. The arms
    stay as they rest (only the legs walk), so the prop moves with the body."""
    from . import open_body
    model = model or open_body()
    box_v, box_f = box_mesh(size)
    pose, trans, amount, (b, _, n_carry) = _timeline(model, fps, carry_s, walk_m, walk_m)
    frames = len(pose)
    verts, faces = [], []
    for side in ("right", "left"):
        rot, centre, closed = _box_in_hand(model, side, size, box_v, box_f)
        faces.append(box_f + sum(len(v) for v in verts))
        verts.append(box_v @ rot.T + centre)
        hand = [model.joint_names.index(n) for n in grasp.hand_joint_names(model.joint_names, side)]
        pose[:, hand] = amount[:, None, None] * closed.pose[hand].astype(np.float64)
    # the prop stands where the hands close on it, moves with the body while held, then stays
    obj_t = np.zeros((frames, 3))
    obj_t[b:b + n_carry] = trans[b:b + n_carry] - trans[b]
    obj_t[b + n_carry:] = obj_t[b + n_carry - 1]
    return {"model": "open", "poses": pose.astype(np.float32), "trans": trans.astype(np.float32),
            "object_vertices": np.concatenate(verts), "object_faces": np.concatenate(faces), "object_name": "handles",
            "object_rotations": np.repeat(np.eye(3)[None], frames, axis=0), "object_translations": obj_t,
            "framerate": fps}


def _palm_vertices(model, side: str) -> np.ndarray:
    wrist = model.joint_names.index(f"{side}_wrist")
    return np.flatnonzero(np.asarray(model.weights)[:, wrist] > 0.9)


def _raise(model, side: str, shoulder: int, lift_m: float) -> np.ndarray:
    """The shoulder's axis-angle about the body's forward axis that raises the hand by ``lift_m``."""
    joints = model.joints_rest().astype(np.float64)
    wrist = joints[model.joint_names.index(f"{side}_wrist")]
    arm = wrist - joints[shoulder]
    angle = lift_m / np.hypot(arm[0], arm[1])
    return np.array([0.0, 0.0, angle if arm[0] > 0 else -angle])


BOX_MARKERS = (0, 3, 5, 6, 7, 2)  # six of the box's eight corners: no three in a line
HAND_MARKER_OFFSET_M = 0.004  # small finger markers


def _far_vertex(model, joint: str) -> int:
    """The vertex mostly skinned to ``joint`` farthest from it (a fingertip on a distal joint)."""
    j = model.joint_names.index(joint)
    ids = np.flatnonzero(np.asarray(model.weights).argmax(axis=1) == j)
    return int(ids[np.argmax(np.linalg.norm(model.v_template[ids] - model.joints_rest()[j], axis=1))])


def hand_layout(model, base: str = "cmu41"):
    """``base`` plus seven markers a hand (five fingertips, the index and pinky knuckles): what a
    capture needs for the fingers to be fitted, and so for the hand's contacts with the prop."""
    from . import layouts

    data = layouts.load(base).to_dict()
    data["name"], data["description"] = f"{base}_hands", f"{base} with 7 markers on each hand (synthetic captures)"
    for side, s in (("left", "L"), ("right", "R")):
        for finger in ("thumb", "index", "middle", "ring", "pinky"):
            data["markers"].append({"label": f"{s}{finger[:3].upper()}T", "vertex": _far_vertex(model, f"{side}_{finger}3"),
                                    "offset_m": HAND_MARKER_OFFSET_M})
        for finger in ("index", "pinky"):
            data["markers"].append({"label": f"{s}{finger[:3].upper()}K", "vertex": _far_vertex(model, f"{side}_{finger}1"),
                                    "offset_m": HAND_MARKER_OFFSET_M})
    return layouts.from_dict(data, source=data["name"])


def write_capture(folder, layout: str = "cmu41", carry_s: float = 1.5, fps: float = 60.0, offset_m: float = 0.006,
                  hands: bool = False, **carry) -> dict:
    """A synthetic optical capture of ``pick_and_carry`` on the open body, as a real one arrives:
    ``capture.c3d`` (millimetres, Z up) with the ``layout``'s body markers (with ``hands``, seven
    more on each hand, ``hand_layout``; the layout is written as ``layout.json``) and six markers
    on the box (subject ``box``), ``box.obj`` (the dummy prop, metres) and ``box_markers.json``
    (the markers' places on it, for ``fit-object --mesh --correspondence``). Returns their paths
    and the true motion (``pick_and_carry``'s arrays)."""
    from . import layouts, open_body
    from .c3d import write_c3d

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    model = open_body()
    truth = pick_and_carry(model, carry_s=carry_s, fps=fps, **carry)
    verts, _ = model.forward(truth["poses"], transl=truth["trans"])
    body = hand_layout(model, layout) if hands else layouts.load(layout)
    body_points = np.stack([body.surface_points(v, model.faces) for v in verts])
    box_v, box_f = truth["object_vertices"], truth["object_faces"]
    places = layouts.new("box", ("mesh", len(box_v)), [
        {"label": f"B{k + 1}", "vertex": int(i), "offset_m": offset_m} for k, i in enumerate(BOX_MARKERS)])
    world_box = np.einsum("fij,vj->fvi", truth["object_rotations"], box_v) + truth["object_translations"][:, None]
    box_points = np.stack([places.surface_points(v, box_f) for v in world_box])
    points = layouts.model_to_world(np.concatenate([body_points, box_points], axis=1), up="z")
    labels = list(body.labels) + [f"box:B{k + 1}" for k in range(len(BOX_MARKERS))]
    paths = {"c3d": folder / "capture.c3d", "mesh": folder / "box.obj", "correspondence": folder / "box_markers.json",
             "layout": body.save(folder / "layout.json")}
    write_c3d(paths["c3d"], labels, points * 1000.0, fps, "mm")
    paths["mesh"].write_text("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in box_v)
                             + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in box_f))
    places.save(paths["correspondence"])
    return {**paths, "truth": truth}
