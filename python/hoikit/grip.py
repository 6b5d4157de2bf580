"""GRIP (thesis §5.4; official-models.md §4): both hands' motion for a body and an object that
move, from the official checkpoints, on the CPU.

The body's own hands are replaced by the MANO mean pose (the "_h" body the networks were
trained on); at GRIP's 30 frames/s ANet first corrects the shoulders and elbows (each frame
from a window of the captured arms ahead of it), then the proximity sensor (99 sampled vertices per hand against
2048 sampled object points), the ambient sensor (a 1024-point half ball of 20 cm carried by each
wrist) and the future distances feed CNet; CNet's hands are posed, their 778 MANO vertices per
hand measured against the object again, and RNet refines them. The result goes back to the
scene's frame rate (slerp) and replaces the hands' 30 joints and ANet's 4: the rest of the body
is kept exactly.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import checkpoints, motion, nets, rotations

FPS = 30.0  # GRIP's frame rate (every 4th frame of GRAB's 120)
OBJECT_POINTS = 2048
OBJECT_SEED = 100
BASIS_RADIUS_M = 0.2
# SMPL-X joints (official-models.md §4.4, §7.3)
WRIST = {"right": 21, "left": 20}
MIDDLE1 = {"right": 43, "left": 28}
HANDS = slice(25, 55)  # left 25–39, then right 40–54: the networks' 30 hand joints
ARMS = slice(16, 20)  # shoulders and elbows: what ANet corrects
BETAS = 10
FUTURE_FRAMES = 10  # CNet's window looks this far ahead
CHUNK = 512  # frames per network call (bounds the memory; larger batches make faster matrix products)


class GripError(ValueError):
    """GRIP cannot run: a missing or wrong file, a body that is not SMPL-X, too short a take."""


@dataclass
class Assets:
    cnet: nets.Net
    rnet: nets.Net
    anet: nets.Net | None
    sampled: dict  # side -> (99,) SMPL-X vertex ids, the proximity sensor's
    mano: dict  # side -> (778,) SMPL-X vertex ids in MANO order
    basis: np.ndarray = field(default_factory=lambda: nets.bps_hemisphere(nets.BASIS_POINTS, BASIS_RADIUS_M, "-y"))


def load_assets(folder, verify_md5: bool = True) -> Assets:
    """The networks and constant files from a checkpoints folder (``hoikit checkpoints``).
    ``verify_md5=False`` accepts constant files other than the official ones (tests)."""
    items = checkpoints.verified_items(folder, "GRIP", verify_md5, GripError)
    load = lambda name: checkpoints.vertex_ids(items, name)  # noqa: E731
    ids400 = load("verts_ids_0512.npy")
    mano = {"right": load("rhand_smplx_ids.npy"), "left": load("lhand_smplx_ids.npy")}
    sampled = {s: ids400[np.isin(ids400, mano[s])] for s in mano}
    for s, ids in sampled.items():
        if len(ids) != nets.HAND_SAMPLES or len(mano[s]) != 778:
            raise GripError(f"{folder}: the vertex lists give {len(ids)} sampled {s}-hand vertices and "
                            f"{len(mano[s])} MANO vertices (GRIP needs {nets.HAND_SAMPLES} and 778)")
    net = lambda kind, name: nets.load(kind, items[name].path)  # noqa: E731
    return Assets(net("grip_cnet", "cnet.pt"), net("grip_rnet", "rnet.pt"), net("grip_anet", "anet.pt"), sampled, mano)


def global_rotations(parents, local) -> np.ndarray:
    """(T, J, 3, 3) world rotations from local ones along the kinematic tree."""
    g = np.empty_like(local)
    for j, p in enumerate(parents):
        g[:, j] = local[:, j] if p < 0 else g[:, p] @ local[:, j]
    return g


def _check_body(model, assets: Assets):
    if model.num_joints != 55 or getattr(model, "kind", "") == "open":
        raise GripError(f"GRIP needs an SMPL-X body (55 joints); this one is {model.kind} with {model.num_joints}")
    top = max(int(a.max()) for a in list(assets.sampled.values()) + list(assets.mano.values()))
    if top >= model.num_vertices:
        raise GripError(f"the GRIP vertex lists reach vertex {top}; the body has {model.num_vertices} (not SMPL-X)")


def _mean_hands(model, poses) -> np.ndarray:
    """The poses with both hands in the MANO mean pose (flat_hand_mean=False)."""
    out = poses.copy()
    out[:, 25:40] = np.asarray(model.hand_mean("left"), np.float32).reshape(15, 3)
    out[:, 40:55] = np.asarray(model.hand_mean("right"), np.float32).reshape(15, 3)
    return out


def _poses(net, x) -> np.ndarray:
    """The network's ``pose`` output (the other heads are not computed), in chunks of rows."""
    return np.concatenate([net.forward(x[a:a + CHUNK], outputs=("pose",))["pose"] for a in range(0, len(x), CHUNK)])


def _hands(pose6d) -> np.ndarray:
    """(N, 180) row 6D → (N, 30, 3, 3)."""
    return nets.rot6d_to_matrix(pose6d.reshape(-1, 30, 6), "row")


def generate(model, poses, trans, betas, object_vertices, object_rotations, object_translations, framerate: float,
             assets: Assets, progress=None, denoise_arms: bool = True) -> tuple[np.ndarray, dict]:
    """New (F, 55, 3) poses whose hands GRIP made for the body and object motion given at
    ``framerate`` (object: ``v' = R v + t`` per frame); with ``denoise_arms`` ANet corrects the
    shoulders and elbows first. Returns the poses and a report with the time of each stage.
    ``progress(done, total)`` may return False to cancel (GripError)."""
    _check_body(model, assets)
    poses = np.asarray(poses, np.float32)
    frames = len(poses)
    at30 = motion.resample_frame_count(frames, framerate, FPS) if frames else 0
    if at30 < FUTURE_FRAMES:
        raise GripError(f"GRIP looks {FUTURE_FRAMES} frames ahead at 30 frames/s ({FUTURE_FRAMES / FPS:.2f} s): "
                        f"the take has {frames} frames at {framerate:g} frames/s ({at30} at 30)")
    if object_vertices is None or len(object_vertices) == 0:
        raise GripError("the take's object has no mesh: GRIP measures the hands against its vertices")
    tick = progress or (lambda done, total: True)
    times, started = {}, time.perf_counter()

    def stage(name, done):
        times[name] = round(time.perf_counter() - t0, 4)
        if tick(done, 6) is False:
            raise GripError("cancelled")
        return time.perf_counter()

    t0 = time.perf_counter()
    p30 = motion.resample_aa(poses, framerate, FPS)
    tr30 = motion.resample_linear(np.asarray(trans, np.float32), framerate, FPS)
    r30 = rotations.aa_to_matrix(motion.resample_aa(rotations.matrix_to_aa(np.asarray(object_rotations, np.float32))[:, None],
                                                    framerate, FPS)[:, 0])
    t30 = motion.resample_linear(np.asarray(object_translations, np.float32), framerate, FPS)
    b = np.zeros(BETAS, np.float32)
    given = np.asarray(betas if betas is not None else [], np.float32).ravel()[:BETAS]
    b[:len(given)] = given
    ov = np.asarray(object_vertices, np.float32)
    ids = nets.sample_ids(len(ov), min(OBJECT_POINTS, len(ov)), OBJECT_SEED)
    points = np.einsum("tij,pj->tpi", r30, ov[ids]) + t30[:, None]
    t0 = stage("resample", 1)

    local = rotations.aa_to_matrix(_mean_hands(model, p30))
    verts, joints = model.forward(local, rot="matrix", betas=b, transl=tr30)
    if denoise_arms:
        rh, lh = verts[:, assets.sampled["right"]], verts[:, assets.sampled["left"]]
        x = nets.grip_anet_inputs(local, local, b, rh, lh, rh, lh, points, t30, FPS)
        local[:, ARMS] = nets.grip_anet_apply(local, _poses(assets.anet, x))
        verts, joints = model.forward(local, rot="matrix", betas=b, transl=tr30)
        t0 = stage("anet", 2)
    world = global_rotations(model.parents, local)
    x = nets.grip_cnet_inputs(local, b, verts[:, assets.sampled["right"]], verts[:, assets.sampled["left"]], points,
                              world[:, WRIST["right"]], world[:, WRIST["left"]], joints[:, MIDDLE1["right"]],
                              joints[:, MIDDLE1["left"]], assets.basis, assets.basis, FPS)
    t0 = stage("sensors", 3)
    full = local.copy()
    full[:, HANDS] = _hands(_poses(assets.cnet, x)[0::2])  # each window's first frame is its own
    t0 = stage("cnet", 4)
    verts, _ = model.forward(full, rot="matrix", betas=b, transl=tr30)
    x = nets.grip_rnet_inputs(full, b, verts[:, assets.mano["right"]], verts[:, assets.mano["left"]], points)
    t0 = stage("proximity", 5)
    full[:, HANDS] = _hands(_poses(assets.rnet, x))
    t0 = stage("rnet", 6)

    changed = [*range(ARMS.start, ARMS.stop)] * denoise_arms + [*range(HANDS.start, HANDS.stop)]
    new = motion.resample_aa(rotations.matrix_to_aa(full[:, changed].astype(np.float32)), FPS, framerate)
    out = poses.copy()
    n = min(frames, len(new))
    out[:n, changed] = new[:n]
    if n < frames:  # the last scene frames past GRIP's last 30 fps frame keep its pose
        out[n:, changed] = new[n - 1]
    seconds = time.perf_counter() - started
    report = {"frames": frames, "grip_frames": len(p30), "framerate": framerate, "seconds": round(seconds, 3),
              "grip_frames_per_second": round(len(p30) / max(seconds, 1e-9), 1), "stages_seconds": times,
              "anet": "the shoulders and elbows denoised" if denoise_arms else "not run: the arms as captured"}
    return out, report


OPEN_BODY_NOTE = ("GRIP ran on SMPL-X (mean shape) with the open body's joint rotations; its finger rotations "
                  "are applied to the open body, which has the same skeleton but other hand proportions, so the "
                  "fingers' contact with the object is approximate")


def generate_take(take, assets: Assets, model=None, progress=None, denoise_arms: bool = True) -> tuple[np.ndarray, dict]:
    """``generate`` for a take (``hoikit.contact.read_take``). For a take on the open body,
    ``model`` is the SMPL-X model GRIP runs on (mean shape); its finger (and arm) rotations are
    then the open body's, an approximation the report states."""
    m = take.resolve_model(model)
    on_open = take.model == "open" and m.kind != "open"
    poses, report = generate(m, take.poses, take.trans, None if on_open else take.betas, take.object_vertices,
                             take.object_rotations, take.object_translations, take.framerate, assets, progress,
                             denoise_arms)
    if on_open:
        report["open_body"] = OPEN_BODY_NOTE
    return poses, report


def assets_folder_help() -> str:
    return (f"GRIP needs cnet.pt, rnet.pt, anet.pt and the constant files verts_ids_0512.npy, rhand_smplx_ids.npy, "
            f"lhand_smplx_ids.npy from {checkpoints.GRIP_SITE} in one folder (or its snapshots/ and consts/).")

