"""GOAL (thesis §4.4; official-models.md §3): a whole-body approach to an object and its grasp,
from the official checkpoints, on the CPU.

1. **GNet** decodes a static whole-body grasp from a latent draw, the body's shape and the
   object (its translation and BPS distances, in GNet's frame: the object moved horizontally to
   x = z = 0). Its other heads, the right hand's offsets to the object and the head direction,
   drive the **grasp optimisation**: Adam (lr 5e-3, 200 steps) over the global orientation, body
   and right-hand pose and translation, with the offsets, the head direction, a foot–ground term
   and the coupling to GNet's values.
2. **MNet** walks the body from its start (the last 10 frames and the current one, at 30
   frames/s) to that goal, 10 frames a step, the last 5 fed back, each step in the frame of its
   current body (y up, facing +z). Once a predicted right hand comes within 10 cm of the goal's,
   the **approach optimisation** pulls it along the straight line to the goal hand at MNet's own
   hand speed (thesis Eq. 4.12) and the rest of the body keeps MNet's motion. The roll-out stops
   when the hand reaches the goal (the optimisation's interpolation arrives, or the hand stops
   moving), when a sampled vertex touches the object (3 mm) with the hand within 20 cm of the
   goal, or after 10 steps.

Poses are SMPL-X axis-angle (55 joints), in model coordinates with y up. Gradients come from
``Model.subset`` (analytic reverse-mode LBS), checked against finite differences in the tests.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import checkpoints, motion, nets, rotations

FPS = 30.0
LATENT = 16
BETAS = 10
BASIS_RADIUS_M = 0.15  # GOAL's bps['obj']: 1024 points, seed 13
HISTORY = 11  # 10 past frames and the current one
FED_BACK = 5  # of which MNet sees the last 5 (pose and translation)
FUTURE = 10  # frames per MNet step
MAX_STEPS = 10
GAZE = (386, 387)  # positions in the 400 sampled vertices: the head direction is v[386] − v[387]
RIGHT_HAND = slice(40, 55)
BODY = slice(1, 22)
LEFT_HAND = slice(25, 40)
NEAR_GOAL_M = 0.1
TOUCH_M = 0.003
OFFSET_STOP_M = 0.2
HAND_STOP_M_PER_S = 0.02
TRAINED_DISTANCE_M = (0.5, 1.5)
DIVERGED_M_PER_S = 10.0  # faster than any person: MNet's motion has blown up


@dataclass(frozen=True)
class Adam:
    lr: float = 5e-3
    steps: int = 200
    betas: tuple = (0.9, 0.999)
    eps: float = 1e-8


GNET_OPT = Adam()
MNET_OPT = Adam()


class GoalError(ValueError):
    """GOAL cannot run: a missing or wrong file, a body that is not SMPL-X, a degenerate object."""


@dataclass
class Assets:
    gnet: nets.GNet
    mnet: nets.Net
    sampled: np.ndarray  # (400,) SMPL-X vertex ids
    right_hand: np.ndarray  # (99,) positions in `sampled` on the right hand
    mano_right: np.ndarray  # (778,) SMPL-X ids of the right hand, MANO order
    basis: np.ndarray = field(default_factory=lambda: nets.bps_sphere(nets.BASIS_POINTS, BASIS_RADIUS_M))


def load_assets(folder, verify_md5: bool = True) -> Assets:
    """GNet, MNet and the vertex lists from a checkpoints folder (``hoikit checkpoints``).
    ``verify_md5=False`` accepts constant files other than the official ones (tests)."""
    items = checkpoints.verified_items(folder, "GOAL", verify_md5, GoalError)
    load = lambda name: checkpoints.vertex_ids(items, name)  # noqa: E731
    ids400, mano = load("verts_ids_0512.npy"), load("rhand_smplx_ids.npy")
    right = np.flatnonzero(np.isin(ids400, mano))
    if len(ids400) != 400 or len(right) != nets.HAND_SAMPLES or len(mano) != 778:
        raise GoalError(f"{folder}: the vertex lists give {len(ids400)} sampled vertices, {len(right)} on the right "
                        f"hand and {len(mano)} MANO vertices (GOAL needs 400, {nets.HAND_SAMPLES} and 778)")
    return Assets(nets.load("goal_gnet", items["gnet.pt"].path), nets.load("goal_mnet", items["mnet.pt"].path),
                  ids400, right, mano)


def assets_folder_help() -> str:
    return (f"GOAL needs gnet.pt, mnet.pt and the constant files verts_ids_0512.npy, rhand_smplx_ids.npy from "
            f"{checkpoints.GOAL_SITE} in one folder (or its snapshots/ and consts/).")


# -------------------------------------------------------------------------------- pieces


def adam(x0, value_and_grad, opt: Adam, mask=None, progress=None):
    """Adam from ``x0`` (an array) on ``value_and_grad(x) -> (value, grad)``; ``mask`` (same shape)
    scales each entry's step (0 keeps it fixed). Returns the x of the lowest energy seen (Adam on
    L1 terms oscillates by about its step) and the energies before each step and after the last."""
    x = np.array(x0, np.float64)
    m, v = np.zeros_like(x), np.zeros_like(x)
    (b1, b2), values = opt.betas, []
    scale = np.ones_like(x) if mask is None else np.asarray(mask, np.float64)
    best = (np.inf, x)
    for k in range(1, opt.steps + 2):
        value, g = value_and_grad(x)
        values.append(float(value))
        if value < best[0]:
            best = (float(value), x)
        if k > opt.steps:
            break
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g * g
        x = x - scale * opt.lr * (m / (1 - b1 ** k)) / (np.sqrt(v / (1 - b2 ** k)) + opt.eps)
        if progress is not None and progress() is False:
            raise GoalError("cancelled")
    return best[1], values


rotate_body = motion.turn_body


def heading_frame(global_orient, transl, root) -> tuple[np.ndarray, np.ndarray]:
    """MNet's frame of a body (official-models.md §3.4): the rotation about y that turns its
    forward axis (the pelvis' z) to +z, and the offset that then puts its translation at
    x = z = 0. A point p maps to R·p − offset."""
    f = rotations.aa_to_matrix(np.asarray(global_orient, np.float32))[:, 2].astype(np.float64)
    yaw = np.arctan2(f[0], f[2])
    c, s = np.cos(-yaw), np.sin(-yaw)
    r = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    off = r @ (np.asarray(transl, np.float64) + root) - root
    off[1] = 0.0
    return r, off


def _row6d(rotmats) -> np.ndarray:
    return np.asarray(rotmats)[..., :2, :].reshape(len(rotmats), -1)


def _object_index(vertices) -> nets.PointIndex:
    v = np.asarray(vertices, np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4:
        raise GoalError(f"the object needs a mesh of at least 4 vertices, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise GoalError("the object's vertices hold NaN or infinite values")
    if np.ptp(v, axis=0).max() < 1e-4:
        raise GoalError(f"the object is degenerate: its extent is {np.ptp(v, axis=0).max() * 1e3:.3f} mm")
    return nets.PointIndex(v)


@dataclass
class Body:
    """The fixed-shape SMPL-X body GOAL poses: its sampled vertices and right hand, with gradients."""
    model: object
    betas: np.ndarray
    root: np.ndarray
    sampled: object  # Subset of the 400
    hand: object  # Subset of their 99 on the right hand
    mano: object  # Subset of the right hand's 778

    @classmethod
    def of(cls, model, betas, assets: Assets) -> "Body":
        if model.num_joints != 55 or getattr(model, "kind", "") == "open":
            raise GoalError(f"GOAL needs an SMPL-X body (55 joints); this one is {model.kind} with {model.num_joints}")
        top = int(max(assets.sampled.max(), assets.mano_right.max()))
        if top >= model.num_vertices:
            raise GoalError(f"the GOAL vertex lists reach vertex {top}; the body has {model.num_vertices} (not SMPL-X)")
        b = np.zeros(BETAS)
        given = np.asarray([] if betas is None else betas, np.float64).ravel()[:BETAS]
        b[:len(given)] = given
        root = np.asarray(model.joints_rest(b.astype(np.float32))[0], np.float64)
        return cls(model, b, root, model.subset(assets.sampled, b), model.subset(assets.sampled[assets.right_hand], b),
                   model.subset(assets.mano_right, b))


# ----------------------------------------------------------------------------------- GNet


def gnet_inputs(betas, object_index: nets.PointIndex, object_translation, basis, z) -> np.ndarray:
    """GNet's decoder input (S, 1053): [betas, object translation, its BPS distances, z]."""
    t = np.asarray(object_translation, np.float64)
    bps = object_index.distances(basis + t)
    z = np.atleast_2d(z)
    fixed = np.concatenate([np.asarray(betas, np.float64)[:BETAS], t, bps])
    return np.concatenate([np.repeat(fixed[None], len(z), 0), z], axis=1).astype(np.float32)


def gnet_decode(assets: Assets, dec_x) -> dict:
    """GNet's outputs as a body: ``aa`` (S, 55, 3), ``transl`` (S, 3), ``offsets`` (S, 99, 3), ``gaze`` (S, 3)."""
    out = assets.gnet.decode(dec_x)
    r = nets.rot6d_to_matrix(out["pose"].reshape(-1, 55, 6), "row")
    return {"aa": rotations.matrix_to_aa(r).astype(np.float64), "transl": out["trans"].astype(np.float64),
            "offsets": out["dist"].reshape(-1, nets.HAND_SAMPLES, 3).astype(np.float64),
            "gaze": out["gaze"].astype(np.float64)}


GNET_OPTIMISED = np.zeros((55, 3))
GNET_OPTIMISED[[0, *range(1, 22), *range(40, 55)]] = 1.0


def gnet_energy(body: Body, assets: Assets, object_index: nets.PointIndex, object_points, net: dict):
    """The grasp optimisation's energy of one body (aa (55, 3), transl (3,)) and its gradient:
    ``f(x)`` with x = [aa.ravel(), transl] (168,). ``net`` holds GNet's aa, transl, offsets, gaze."""
    w = np.exp(-5.0 * np.linalg.norm(net["offsets"], axis=1))[:, None]
    rh = assets.right_hand
    pts = np.asarray(object_points, np.float64)

    def f(x):
        aa, t = x[:165].reshape(55, 3), x[165:]
        v = body.sampled.forward(aa[None], t[None])[0]
        gv = np.zeros_like(v)
        d = pts[object_index.nearest(v[rh])] - v[rh]
        r = w * d - w * net["offsets"]
        e = 2.0 * np.abs(r).mean()
        gv[rh] -= 2.0 * w * np.sign(r) / r.size
        low = int(np.argmin(v[:, 1]))
        if v[low, 1] < -0.02:
            e += (v[low, 1] + 0.01) ** 2
            gv[low, 1] += 2.0 * (v[low, 1] + 0.01)
        g = v[GAZE[0]] - v[GAZE[1]]
        n = np.linalg.norm(g)
        q = g / max(n, 1e-12)
        e += np.abs(net["gaze"] - q).mean()
        dq = -np.sign(net["gaze"] - q) / 3.0
        dg = (dq - q * (q @ dq)) / max(n, 1e-12)
        gv[GAZE[0]] += dg
        gv[GAZE[1]] -= dg
        ga, gt = body.sampled.gradient(aa[None], gv[None])
        ga, gt = ga[0], gt[0]
        da = aa - net["aa"]
        for part, k in ((slice(0, 1), 1.0), (BODY, 1.0), (LEFT_HAND, 1.0), (RIGHT_HAND, 0.3)):
            e += k * (da[part] ** 2).mean()
            ga[part] += k * 2.0 * da[part] / da[part].size
        dt = t - net["transl"]
        e += np.abs(dt).mean()
        gt = gt + np.sign(dt) / 3.0
        return e, np.concatenate([ga.ravel(), gt])

    return f


def optimise_grasp(body: Body, assets: Assets, object_index, object_points, net: dict, opt: Adam = GNET_OPT,
                   progress=None) -> tuple[np.ndarray, np.ndarray, list]:
    """GNet's grasp refined (its aa and transl): the optimised aa (55, 3), transl (3,), energies."""
    f = gnet_energy(body, assets, object_index, object_points, net)
    x0 = np.concatenate([net["aa"].ravel(), net["transl"]])
    mask = np.concatenate([GNET_OPTIMISED.ravel(), np.ones(3)])
    x, values = adam(x0, f, opt, mask, progress)
    return x[:165].reshape(55, 3), x[165:], values


# ----------------------------------------------------------------------------------- MNet


def _local_rotmats(aa) -> np.ndarray:
    return rotations.aa_to_matrix(np.asarray(aa, np.float32)).astype(np.float64)


def mnet_inputs(body: Body, assets: Assets, history_aa, history_transl, goal_aa, goal_transl, object_translation,
                ) -> tuple[np.ndarray, dict]:
    """MNet's input (1, 7543) for the 11 history frames (the last is the current one) and the goal,
    in the current body's heading frame, and that frame's pieces the outputs need."""
    r, off = heading_frame(history_aa[-1, 0], history_transl[-1], body.root)
    h_aa, h_t = rotate_body(history_aa, history_transl, r, body.root)
    h_t = h_t - off
    g_aa, g_t = rotate_body(goal_aa[None], goal_transl[None], r, body.root)
    g_t = g_t - off
    v = body.sampled.forward(h_aa[-2:], h_t[-2:])
    goal_v = body.sampled.forward(g_aa, g_t)[0]
    goal_hand = body.mano.forward(g_aa, g_t)[0]
    rh = assets.right_hand
    to_goal = v[1, rh] - goal_v[rh]
    basis = assets.basis + (r @ np.asarray(object_translation, np.float64) - off)
    bps_rh = goal_hand[nets.PointIndex(goal_hand).nearest(basis)] - basis
    x = np.concatenate([
        _row6d(_local_rotmats(h_aa[-FED_BACK:]).reshape(-1, 3, 3)).ravel(), h_t[-FED_BACK:].ravel(), body.betas,
        ((v[1] - v[0]) * FPS).ravel(), np.exp(-5.0 * np.linalg.norm(to_goal, axis=1)), v[1].ravel(),
        to_goal.ravel(), bps_rh.ravel()])
    frame = {"rotation": r, "offset": off, "aa": h_aa[-1], "transl": h_t[-1], "verts": v[1], "to_goal": to_goal,
             "goal_verts": goal_v}
    return x[None].astype(np.float32), frame


def mnet_step(body: Body, assets: Assets, x, frame: dict) -> dict:
    """One MNet call: the next 10 frames in world coordinates (``aa`` (10, 55, 3), ``transl``
    (10, 3)), MNet's own sampled vertices ``verts`` (10, 400, 3) and right-hand-to-goal offsets
    ``to_goal`` (10, 99, 3) (those in the heading frame, rotation-only quantities)."""
    out = assets.mnet.forward(x)
    delta = nets.rot6d_to_matrix(out["pose"].reshape(FUTURE, 55, 6), "row").astype(np.float64)
    local = delta @ _local_rotmats(frame["aa"])[None]
    aa = rotations.matrix_to_aa(local.astype(np.float32)).astype(np.float64)
    transl = out["trans"].reshape(FUTURE, 3) + frame["transl"]
    r, off = frame["rotation"], frame["offset"]
    aa, transl = rotate_body(aa, transl + off, r.T, body.root)
    verts = 0.01 * out["xyz"].reshape(FUTURE, 400, 3) + frame["verts"]
    to_goal = 0.01 * out["rh2last"].reshape(FUTURE, nets.HAND_SAMPLES, 3) + frame["to_goal"]
    return {"aa": aa, "transl": transl, "verts": (verts + off) @ r, "to_goal": to_goal @ r}


def hand_targets(current_hand, predicted_hands, goal_hand) -> tuple[np.ndarray, np.ndarray, bool]:
    """Thesis Eq. 4.12: each future frame's right hand moved from the current one straight
    towards the goal at MNet's mean hand speed. Returns the targets (10, 99, 3), each frame's
    blend weight w (1 = at the goal) and whether the approach is over (the goal reached or the
    hand stopped)."""
    path = np.concatenate([current_hand[None], predicted_hands])
    speed = np.linalg.norm(np.diff(path, axis=0), axis=2).mean()
    gap = np.linalg.norm(goal_hand - current_hand, axis=1).mean()
    steps = np.arange(1, len(predicted_hands) + 1)
    w = np.minimum(1.0, steps * speed / max(gap, 1e-9))
    targets = current_hand[None] + w[:, None, None] * (goal_hand - current_hand)[None]
    return targets, w, bool(w[-1] >= 1.0 or speed * FPS < HAND_STOP_M_PER_S)


MNET_OPTIMISED = np.zeros((55, 3))
MNET_OPTIMISED[[*range(1, 22), *range(40, 55)]] = 1.0
# Adam moves every entry by about its learning rate whatever the gradient: a 5 mm step of the
# translations costs 2000 × 5 mm = 10 in the approach energy, fifty times the hand term. Their
# steps are 1 % of it, so the coupling holds them as its weight intends.
MNET_TRANSL_STEP = 0.01


def approach_energy(body: Body, assets: Assets, object_index, object_points, net: dict, goal: dict, targets, w):
    """The approach optimisation's energy over the 10 predicted frames, x = [aa (10·165), transl
    (10·3)]: the right hand on its straight-line targets, its pose blended towards the goal's
    by w, its offsets to the object the goal's where w = 1, and the coupling to MNet's pose and
    translation."""
    n = len(targets)
    pts = np.asarray(object_points, np.float64)
    arrived = w >= 1.0

    def f(x):
        aa, t = x[:n * 165].reshape(n, 55, 3), x[n * 165:].reshape(n, 3)
        hv = body.hand.forward(aa, t)
        r = hv - targets
        e = 20.0 * np.abs(r).mean()
        gv = 20.0 * np.sign(r) / r.size
        if arrived.any():
            d = pts[object_index.nearest(hv[arrived])] - hv[arrived]
            rr = d - goal["offsets"][None]
            e += 5.0 * np.abs(rr).mean()
            gv[arrived] -= 5.0 * np.sign(rr) / rr.size
        ga, gt = body.hand.gradient(aa, gv)
        dh = aa[:, RIGHT_HAND] - goal["aa"][None, RIGHT_HAND]
        e += 0.1 * (w[:, None, None] * dh ** 2).mean()
        ga[:, RIGHT_HAND] += 0.1 * 2.0 * w[:, None, None] * dh / dh.size
        da = aa - net["aa"]
        for part, k in ((BODY, 0.5), (RIGHT_HAND, 0.02)):
            e += 20.0 * k * (da[:, part] ** 2).mean()
            ga[:, part] += 20.0 * k * 2.0 * da[:, part] / da[:, part].size
        dt = t - net["transl"]
        e += 2000.0 * np.abs(dt).mean()
        gt = gt + 2000.0 * np.sign(dt) / dt.size
        return e, np.concatenate([ga.ravel(), gt.ravel()])

    return f


def optimise_approach(body: Body, assets: Assets, object_index, object_points, step: dict, goal: dict, current_hand,
                      opt: Adam = MNET_OPT, progress=None) -> tuple[dict, bool, list]:
    """MNet's 10 frames with the right hand pulled towards the goal (thesis §4.4.4); frames past
    the first that reaches the goal become the goal. Returns the frames, whether the approach is
    over, and the energies."""
    goal_hand = _goal_hand(body, goal)
    targets, w, over = hand_targets(current_hand, step["verts"][:, assets.right_hand], goal_hand)
    f = approach_energy(body, assets, object_index, object_points, step, goal, targets, w)
    x0 = np.concatenate([step["aa"].ravel(), step["transl"].ravel()])
    mask = np.concatenate([np.tile(MNET_OPTIMISED.ravel(), len(w)), np.full(3 * len(w), MNET_TRANSL_STEP)])
    x, values = adam(x0, f, opt, mask, progress)
    aa, transl = x[:len(w) * 165].reshape(-1, 55, 3), x[len(w) * 165:].reshape(-1, 3)
    keep = int(np.argmax(w >= 1.0)) + 1 if (w >= 1.0).any() else len(w)
    return {"aa": aa[:keep], "transl": transl[:keep]}, over, values


# ------------------------------------------------------------------------------- pipeline


def _history(start_aa, start_transl) -> tuple[np.ndarray, np.ndarray]:
    """The last 11 frames of the start motion, the first repeated before it when shorter."""
    aa = np.asarray(start_aa, np.float64).reshape(-1, 55, 3)
    t = np.asarray(start_transl, np.float64).reshape(-1, 3)
    if len(aa) == 0 or len(aa) != len(t):
        raise GoalError(f"the start needs matching poses and translations, got {len(aa)} and {len(t)} frames")
    pad = max(0, HISTORY - len(aa))
    return (np.concatenate([np.repeat(aa[:1], pad, 0), aa])[-HISTORY:],
            np.concatenate([np.repeat(t[:1], pad, 0), t])[-HISTORY:])


def check_placement(body: Body, aa, transl, object_translation) -> list[str]:
    """Warnings when the object is outside what GOAL was trained on: 0.5–1.5 m from the body
    (horizontally) and roughly in front of it."""
    r, _ = heading_frame(aa[0], transl, body.root)
    pelvis = body.root + np.asarray(transl, np.float64)
    d = np.asarray(object_translation, np.float64) - pelvis
    ahead = r @ d
    dist = float(np.hypot(ahead[0], ahead[2]))
    notes = []
    lo, hi = TRAINED_DISTANCE_M
    if not lo <= dist <= hi:
        notes.append(f"the object is {dist:.2f} m from the body; GOAL was trained on {lo}–{hi} m, expect a poor motion")
    if dist > 1e-6 and ahead[2] < 0.0:
        angle = np.degrees(np.arctan2(abs(ahead[0]), ahead[2]))
        notes.append(f"the object is {angle:.0f}° off the body's facing (behind it); GOAL was trained on objects "
                     "roughly in front")
    return notes


def generate(model, start_aa, start_transl, betas, object_vertices, object_rotation, object_translation,
             assets: Assets, samples: int = 1, seed: int | None = None, progress=None) -> list[dict]:
    """``samples`` approach-and-grasp motions (different latent draws) of the body from its
    start (the last frames of ``start_aa`` (F, 55, 3) and ``start_transl`` (F, 3), at 30
    frames/s, y up) to the object (mesh vertices in its own frame, placed ``v' = R v + t``).
    Each motion: ``aa`` (N, 55, 3) and ``transl`` (N, 3) at 30 frames/s, starting with the
    current frame; the goal grasp before and after optimisation; how the roll-out ended; the
    energies; the time of each stage; warnings. ``progress(done, total)`` may return False to
    cancel (GoalError)."""
    if samples < 1:
        raise GoalError(f"samples must be at least 1, got {samples}")
    body = Body.of(model, betas, assets)
    h_aa, h_t = _history(start_aa, start_transl)
    t_obj = np.asarray(object_translation, np.float64).reshape(3)
    world = np.asarray(object_vertices, np.float64) @ np.asarray(object_rotation, np.float64).reshape(3, 3).T + t_obj
    index = _object_index(world)
    warnings = check_placement(body, h_aa[-1], h_t[-1], t_obj)
    shift = np.array([t_obj[0], 0.0, t_obj[2]])  # GNet's frame: the object at x = z = 0
    z = np.random.RandomState(seed).normal(size=(samples, LATENT))
    per_sample = 1 + MAX_STEPS  # the grasp optimisation, then at most MAX_STEPS MNet steps
    done = [0]

    def tick(to=None):
        done[0] = done[0] + 1 if to is None else to
        if progress is not None and progress(done[0], samples * per_sample) is False:
            raise GoalError("cancelled")

    t0 = time.perf_counter()
    gnet_index = _object_index(world - shift)
    nets_out = gnet_decode(assets, gnet_inputs(body.betas, gnet_index, t_obj - shift, assets.basis, z))
    gnet_s = time.perf_counter() - t0
    results = []
    for s in range(samples):
        results.append(_one(body, assets, (index, world), (gnet_index, shift), {k: v[s] for k, v in nets_out.items()},
                            h_aa, h_t, t_obj, tick))
        results[-1]["seconds"]["gnet"] = round(gnet_s / samples, 4)
        tick(to=(s + 1) * per_sample)  # a roll-out that stopped early finishes its share
        results[-1]["warnings"] = list(warnings)
    return results


def _one(body, assets, objects, gnet_frame, net, h_aa, h_t, t_obj, tick) -> dict:
    """One sample: GNet's grasp optimised, then MNet's roll-out to it."""
    (index, world), (gnet_index, shift) = objects, gnet_frame
    times = {}
    t0 = time.perf_counter()
    aa, t, grasp_energy = optimise_grasp(body, assets, gnet_index, world - shift, net)
    goal = {"aa": aa, "transl": t + shift, "offsets": net["offsets"]}
    times["grasp_optimisation"] = round(time.perf_counter() - t0, 4)
    tick()
    frames_aa, frames_t = [h_aa[-1]], [h_t[-1]]
    times.update(mnet=0.0, approach_optimisation=0.0, features=0.0)
    ended, approach_energies = f"{MAX_STEPS} steps", []
    for step_no in range(MAX_STEPS):
        t0 = time.perf_counter()
        x, frame = mnet_inputs(body, assets, h_aa, h_t, goal["aa"], goal["transl"], t_obj)
        t1 = time.perf_counter()
        step = mnet_step(body, assets, x, frame)
        t2 = time.perf_counter()
        times["features"] += t1 - t0
        times["mnet"] += t2 - t1
        speed = np.linalg.norm(np.diff(np.concatenate([h_t[-1:], step["transl"]]), axis=0), axis=1).max() * FPS
        if not np.isfinite(speed) or speed > DIVERGED_M_PER_S:
            ended = (f"MNet's motion diverged at step {step_no + 1} (the body moved at {speed:.3g} m/s); "
                     "the frames before it are kept")
            break
        current_hand = body.hand.forward(h_aa[-1:], h_t[-1:])[0]
        gap = np.linalg.norm(step["verts"][:, assets.right_hand] - _goal_hand(body, goal)[None], axis=2)
        over = False
        if gap.min() < NEAR_GOAL_M:
            new, over, values = optimise_approach(body, assets, index, world, step, goal, current_hand)
            approach_energies.append(values)
            step = new
            times["approach_optimisation"] += time.perf_counter() - t2
        frames_aa.extend(step["aa"])
        frames_t.extend(step["transl"])
        h_aa = np.concatenate([h_aa, step["aa"]])[-HISTORY:]
        h_t = np.concatenate([h_t, step["transl"]])[-HISTORY:]
        tick()
        if over:
            ended = f"the hand reached the goal (step {step_no + 1})"
            break
        if _touching(body, assets, index, h_aa[-1], h_t[-1], step):
            ended = f"the body touched the object with the hand near the goal (step {step_no + 1})"
            break
    reached = ended.startswith(("the hand reached", "the body touched"))
    if reached:
        frames_aa.append(goal["aa"])
        frames_t.append(goal["transl"])
    return {"aa": np.array(frames_aa), "transl": np.array(frames_t), "goal_aa": goal["aa"],
            "goal_transl": goal["transl"], "gnet_aa": net["aa"], "gnet_transl": net["transl"] + shift,
            "ended": ended, "reached": reached, "grasp_energy": grasp_energy, "approach_energy": approach_energies,
            "seconds": {k: round(v, 4) for k, v in times.items()}}


def _goal_hand(body, goal) -> np.ndarray:
    return body.hand.forward(goal["aa"][None], goal["transl"][None])[0]


def _touching(body, assets, index, aa, transl, step) -> bool:
    """The official stop rule: a sampled vertex within 3 mm of the object, and MNet's predicted
    hand-to-goal offsets all under 20 cm."""
    v = body.sampled.forward(aa[None], transl[None])[0]
    offsets = step.get("to_goal")
    if offsets is None:  # the approach optimisation replaced MNet's frames: measure them
        return False
    return bool(index.distances(v).min() < TOUCH_M and np.linalg.norm(offsets[-1], axis=1).max() < OFFSET_STOP_M)


# --------------------------------------------------------------------------------- output


def resampled(motion_aa, motion_transl, framerate: float) -> tuple[np.ndarray, np.ndarray]:
    """A 30 frames/s motion at ``framerate`` (slerp, linear)."""
    if abs(framerate - FPS) < 1e-9:
        return np.asarray(motion_aa, np.float32), np.asarray(motion_transl, np.float32)
    return (motion.resample_aa(np.asarray(motion_aa, np.float32), FPS, framerate),
            motion.resample_linear(np.asarray(motion_transl, np.float32), FPS, framerate))


# ------------------------------------------------------------------------ start and takes

Z_UP_TO_Y_UP = motion.Z_UP_TO_Y_UP
OPEN_BODY_NOTE = ("GOAL ran on SMPL-X (mean shape) from the open body's joint rotations; its motion is applied "
                  "to the open body, which has the same skeleton but other proportions, so the hand's contact "
                  "with the object is approximate")


@dataclass
class Start:
    """Where a motion starts: up to 11 frames at 30 frames/s ending at the start frame, y up."""
    aa: np.ndarray
    transl: np.ndarray
    betas: np.ndarray | None
    framerate: float  # of the source
    up: str  # of the source: "y" or "z"
    model: object  # the SMPL-X Model GOAL runs on
    body: str  # what the output take records: "open" or the model file


def start_from(poses, trans, framerate: float, frame: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The history MNet needs from a motion at ``framerate``: the frames up to ``frame`` (default
    the last) covering 10/30 s, at 30 frames/s."""
    poses, trans = np.asarray(poses, np.float32), np.asarray(trans, np.float32)
    n = len(poses)
    frame = n - 1 if frame is None else frame
    if not 0 <= frame < n:
        raise GoalError(f"frame {frame} asked for; the motion has {n} frames (0–{n - 1})")
    first = max(0, frame - int(np.ceil((HISTORY - 1) * framerate / FPS)))
    p, t = poses[first:frame + 1], trans[first:frame + 1]
    if len(p) > 1 and abs(framerate - FPS) > 1e-9:
        p, t = motion.resample_aa(p[::-1], framerate, FPS)[::-1], motion.resample_linear(t[::-1], framerate, FPS)[::-1]
    return np.asarray(p, np.float64), np.asarray(t, np.float64)


def read_start(path, frame: int | None = None, model=None) -> Start:
    """The start of a hoikit take or an AMASS/SMPL-X ``.npz`` (z up), on ``model`` (a Model or
    file; default: the take's). An open-body take runs on the SMPL-X ``model`` (mean shape)."""
    from . import contact, load_model
    from ._model import Model

    try:
        take = contact.read_take(path)
    except (ValueError, OSError):
        take = None
    if take is None:
        seq = motion.read_amass(path)
        m = model if isinstance(model, Model) else load_model(model) if model else None
        if m is None:
            raise GoalError(f"{path}: an AMASS file names no model file; pass the SMPL-X model (--model)")
        aa, t = start_from(seq.full_pose, seq.trans, seq.rate, frame)
        return Start(aa, t, np.asarray(seq.betas), seq.rate, "z", m, str(getattr(m, "path", "") or model))
    on_open = take.model == "open"
    if on_open and model is None:
        raise GoalError(f"{path}: the take is on the open body; GOAL needs an SMPL-X model file to run on (--model)")
    m = take.resolve_model(model)
    aa, t = start_from(take.poses, take.trans, take.framerate, frame)
    body = "open" if on_open else str(model if model is not None else take.model)
    return Start(aa, t, None if on_open else take.betas, take.framerate, take.up_axis, m, body)


def to_y_up(aa, transl, root, up: str) -> tuple[np.ndarray, np.ndarray]:
    return rotate_body(aa, transl, Z_UP_TO_Y_UP, root) if up == "z" else (np.asarray(aa), np.asarray(transl))


def from_y_up(aa, transl, root, up: str) -> tuple[np.ndarray, np.ndarray]:
    return rotate_body(aa, transl, Z_UP_TO_Y_UP.T, root) if up == "z" else (np.asarray(aa), np.asarray(transl))


def generate_in_frame(model, start_aa, start_transl, betas, up: str, object_vertices, object_rotation,
                      object_translation, assets: Assets, samples: int = 1, seed: int | None = None,
                      framerate: float = FPS, progress=None) -> list[dict]:
    """``generate`` for a body and object given in a frame whose up axis is ``up`` ("y" or "z",
    the start at 30 frames/s); each motion's ``aa`` and ``transl`` come back in that frame at
    ``framerate``."""
    b = np.zeros(BETAS, np.float32)
    given = np.ravel([] if betas is None else betas)[:BETAS]
    b[:len(given)] = given
    root = np.asarray(model.joints_rest(b)[0], np.float64)
    aa, t = to_y_up(start_aa, start_transl, root, up)
    turn = Z_UP_TO_Y_UP if up == "z" else np.eye(3)
    rotation = turn @ np.asarray(object_rotation, np.float64).reshape(3, 3)
    results = generate(model, aa, t, b, object_vertices, rotation, turn @ np.asarray(object_translation, np.float64),
                       assets, samples=samples, seed=seed, progress=progress)
    for r in results:
        p, tr = from_y_up(r["aa"], r["transl"], root, up)
        r["aa"], r["transl"] = resampled(p, tr, framerate)
        r["framerate"] = framerate
    return results


def generate_take(take, assets: Assets, model=None, samples: int = 1, seed: int | None = None, progress=None
                  ) -> tuple[list[dict], dict]:
    """GOAL from a take's last frame (and the 1/3 s before it) to its object where it is at that
    frame, at the take's frame rate. For a take on the open body, ``model`` is the SMPL-X model GOAL
    runs on (mean shape) and the motion is the open body's, an approximation the report states.
    Returns the motions (``generate``) and a report."""
    m = take.resolve_model(model)
    on_open = take.model == "open" and m.kind != "open"
    aa, t = start_from(take.poses, take.trans, take.framerate)
    results = generate_in_frame(m, aa, t, None if on_open else take.betas, take.up_axis, take.object_vertices,
                                take.object_rotations[-1], take.object_translations[-1], assets, samples, seed,
                                take.framerate, progress)
    report = {"samples": [{"frames": len(r["aa"]), "ended": r["ended"], "reached": r["reached"],
                           "seconds": r["seconds"]} for r in results],
              "warnings": results[0]["warnings"], "framerate": take.framerate}
    if on_open:
        report["open_body"] = OPEN_BODY_NOTE
    return results, report
