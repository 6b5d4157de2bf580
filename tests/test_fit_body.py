"""Body fitting (hoikit.fit) on synthetic mocap following the thesis' protocol (Table 2.1).

The test body is animated through varied poses with moving hands and face; virtual markers sit on
the posed meshes (vertex + offset along the posed vertex normal), get 3-D Gaussian noise of 1 mm
variance, and up to 5 random markers drop out per frame. Stage I starts from marker guesses in the
1-ring neighbourhood of the truth. The placement error is measured on the rest-pose body
(latent marker at the fitted shape vs. the true marker at the true shape); the Stage-II error is
the mean vertex-to-vertex distance of the fitted meshes to the true ones.
"""
from __future__ import annotations

import numpy as np
import pytest

SEED = 4
FPS = 60.0
SUIT_OFFSET_M = 0.0095  # body-suit markers (thesis); hand and face markers are glued (0)

# dominant joint → markers on that segment, per side for the L/R joints (53 body markers)
BODY_MARKERS = {"pelvis": 4, "spine1": 2, "spine2": 2, "spine3": 4, "neck": 1, "head": 4,
                "hip": 3, "knee": 2, "ankle": 2, "foot": 2, "collar": 1, "shoulder": 3,
                "elbow": 3, "wrist": 2}
HAND_MARKERS = {f"{f}{k}": 1 for f in ("index", "middle", "ring", "pinky", "thumb") for k in (1, 2, 3)}
HAND_MARKERS["wrist"] = 3
FACE_MARKERS = {"jaw": 3, "head": 6}


# --------------------------------------------------------------------------------------------
# Synthetic capture (shared with scripts/bench_fit.py)


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals of a (V, 3) or (F, V, 3) mesh."""
    v = verts[None] if verts.ndim == 2 else verts
    frames, nv = v.shape[:2]
    a, b, c = (v[:, faces[:, i]] for i in range(3))
    fn = np.cross(b - a, c - a)
    n = np.zeros(v.shape)
    for i in range(3):
        idx = (np.arange(frames)[:, None] * nv + faces[None, :, i]).ravel()
        for k in range(3):
            n[..., k] += np.bincount(idx, weights=fn[..., k].ravel(), minlength=frames * nv).reshape(frames, nv)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return n[0] if verts.ndim == 2 else n


def _spread(points: np.ndarray, count: int) -> list[int]:
    """``count`` well-spread points: farthest-point sampling, then two Lloyd steps, so the
    markers sit inside their region rather than on its rim (a rim vertex's 1-ring neighbours all
    lie inwards, which would bias the 1-ring guesses)."""
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(0), axis=1)))]
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < min(count, len(points)):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(points - points[chosen[-1]], axis=1))
    for _ in range(2):
        cell = np.argmin(np.linalg.norm(points[:, None] - points[chosen][None], axis=2), axis=1)
        centres = [points[cell == k].mean(0) for k in range(len(chosen))]
        chosen = [int(np.argmin(np.linalg.norm(points - c, axis=1))) for c in centres]
    return chosen


def _group_markers(model, groups: dict, sides: bool, select=None) -> list[tuple[str, int]]:
    names = model.joint_names
    dom = np.argmax(model.weights, axis=1)
    verts = model.v_template
    out = []
    for base, count in groups.items():
        for side in (("left_", "right_") if base not in ("pelvis", "spine1", "spine2", "spine3", "neck", "head", "jaw")
                     and sides else ("",)):
            j = names.index(side + base)
            ids = np.flatnonzero(dom == j)
            if select is not None:
                ids = ids[select(verts[ids])]
            for k in _spread(verts[ids], count):
                out.append((f"{side}{base}_{k}", int(ids[k])))
    return out


def dense_layout(model, hands=True, face=True):
    """(labels, vertices, offsets): 53 body markers, plus 18 per hand and 9 on the face."""
    body = _group_markers(model, BODY_MARKERS, True)
    offsets = [SUIT_OFFSET_M] * len(body)
    extra = []
    if hands:  # on the back of the hand and fingers (T-pose: palms down, back = +Y)
        extra += [("hand_" + n, v) for n, v in _group_markers(model, HAND_MARKERS, True,
                                                              lambda p: p[:, 1] >= np.median(p[:, 1]))]
    if face:  # the front of the face
        extra += [("face_" + n, v) for n, v in _group_markers(model, FACE_MARKERS, False,
                                                              lambda p: p[:, 2] > np.percentile(p[:, 2], 70))]
    offsets += [0.0] * len(extra)
    pairs = body + extra
    return [n for n, _ in pairs], np.array([v for _, v in pairs]), np.array(offsets, np.float32)


def _wave(rng, frames, lo, hi, size=()):
    """Smooth random signal in [lo, hi]: two sinusoids of 0.15–0.7 Hz."""
    t = np.arange(frames) / FPS
    f = rng.uniform(0.15, 0.7, size + (2,))
    ph = rng.uniform(0, 2 * np.pi, size + (2,))
    s = 0.5 * (np.sin(2 * np.pi * f[..., 0, None] * t + ph[..., 0, None])
               + np.sin(2 * np.pi * f[..., 1, None] * t + ph[..., 1, None]))
    return lo + (hi - lo) * (0.5 + 0.5 * s)


def animate(model, frames: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Varied body poses, moving hands and face: (poses (F,J,3), transl (F,3), expression (F,E))."""
    names = model.joint_names
    pose = np.zeros((model.num_joints, 3, frames))
    j = names.index

    def set_(name, axis, lo, hi):
        pose[j(name), axis] = _wave(rng, frames, lo, hi)

    for s, sign in (("left_", 1.0), ("right_", -1.0)):
        set_(s + "hip", 0, -0.9, 0.3)
        set_(s + "hip", 1, -0.2, 0.2)
        set_(s + "hip", 2, *sorted((-0.1 * sign, 0.25 * sign)))
        set_(s + "knee", 0, 0.05, 1.4)
        set_(s + "ankle", 0, -0.3, 0.4)
        set_(s + "foot", 0, -0.2, 0.2)
        set_(s + "collar", 2, -0.15, 0.15)
        set_(s + "shoulder", 0, -0.5, 0.5)
        set_(s + "shoulder", 1, -0.5, 0.5)
        set_(s + "shoulder", 2, *sorted((-1.2 * sign, -0.3 * sign)))
        set_(s + "elbow", 1, *sorted((-0.1 * sign, -1.6 * sign)))
        for a in range(3):
            set_(s + "wrist", a, -0.35, 0.35)
        curl = -sign  # left fingers curl about −z, right about +z (palm down)
        for finger in ("index", "middle", "ring", "pinky"):
            grip = _wave(rng, frames, 0.0, 1.0)
            for k, gain in ((1, 0.9), (2, 1.1), (3, 0.8)):
                pose[j(f"{s}{finger}{k}"), 2] = curl * gain * grip
            set_(f"{s}{finger}1", 1, -0.15, 0.15)
        for k in (1, 2, 3):
            for a in range(3):
                set_(f"{s}thumb{k}", a, -0.3, 0.3)
    for name in ("spine1", "spine2", "spine3", "neck", "head"):
        for a in range(3):
            set_(name, a, -0.2, 0.2)
    set_("jaw", 0, 0.0, 0.35)
    pose[0, 1] = 2.0 * np.pi * 0.1 * np.arange(frames) / FPS + rng.uniform(0, 6.28)  # turning
    set_("pelvis", 0, -0.1, 0.1)
    set_("pelvis", 2, -0.1, 0.1)
    transl = np.stack([_wave(rng, frames, -0.8, 0.8), _wave(rng, frames, -0.03, 0.03),
                       _wave(rng, frames, -0.8, 0.8)], 1)
    expression = _wave(rng, frames, -1.5, 1.5, (model.num_expression,)).T
    return pose.transpose(2, 0, 1).astype(np.float32), transl.astype(np.float32), expression.astype(np.float32)


def capture(model, frames: int, seed: int, hands=True, face=True, betas=None, noise_m=1e-3, drop=5):
    """The synthetic protocol: truth meshes, noisy markers with drop-outs, 1-ring guesses."""
    rng = np.random.default_rng(seed)
    labels, verts_idx, offsets = dense_layout(model, hands, face)
    if betas is None:
        betas = rng.normal(0, 0.8, min(10, model.num_betas)).astype(np.float32)
    poses, transl, expression = animate(model, frames, rng)
    expr = expression if face and model.num_expression else None
    verts, _ = model.forward(poses, betas=betas, expression=expr, transl=transl)
    normals = vertex_normals(verts, model.faces)
    truth = verts[:, verts_idx] + offsets[None, :, None] * normals[:, verts_idx]
    markers = truth + rng.normal(0, noise_m, truth.shape)
    for f in range(frames):
        k = rng.integers(0, drop + 1)
        markers[f, rng.choice(len(labels), k, replace=False)] = np.nan
    ring = _rings(model.faces, model.num_vertices)
    guesses = np.array([rng.choice(ring[v]) for v in verts_idx])
    return dict(labels=labels, vertices=verts_idx, offsets=offsets, guesses=guesses, betas=betas,
                poses=poses, transl=transl, expression=expr, verts=verts, markers=markers.astype(np.float32))


def _rings(faces, nv):
    ring = [set() for _ in range(nv)]
    for a, b, c in faces:
        ring[a] |= {b, c}
        ring[b] |= {a, c}
        ring[c] |= {a, b}
    return [sorted(r) for r in ring]


class Layout:
    """A minimal layout object (what hoikit.layouts provides): labels, vertices, offsets."""

    def __init__(self, labels, vertices, offsets):
        self.labels, self.vertices, self.offsets = list(labels), np.asarray(vertices), np.asarray(offsets)


def rest_markers(model, betas, vertices, faces_bary, offsets):
    """Rest-pose marker positions Σ bᵢ(vᵢ + d·nᵢ) on the body shaped by ``betas`` (numpy)."""
    v = model.shaped_vertices(betas)
    n = vertex_normals(v, model.faces)
    corners = np.asarray(vertices)
    bary = np.asarray(faces_bary)
    return np.einsum("mk,mkc->mc", bary, v[corners] + np.asarray(offsets)[:, None, None] * n[corners])


def placement_errors(model, fit, cap) -> np.ndarray:
    """Per marker: fitted latent marker vs. true marker in the rest pose, metres, after removing
    the mean offset (a translation of the whole rest body is invisible in the data: the per-frame
    translation absorbs it)."""
    est = rest_markers(model, fit.betas, fit.placement.vertices, fit.placement.bary, fit.placement.offset)
    m = len(cap["vertices"])
    true = rest_markers(model, cap["betas"], np.repeat(cap["vertices"][:, None], 3, 1),
                        np.tile([1.0, 0.0, 0.0], (m, 1)), cap["offsets"])
    est += (true - est).mean(0)
    return np.linalg.norm(est - true, axis=1)


def v2v_errors(model, fit, cap) -> np.ndarray:
    """Per frame: mean vertex-to-vertex distance of the fitted meshes to the truth, metres."""
    expr = fit.expression if fit.expression.shape[1] else None
    verts, _ = model.forward(fit.poses, betas=fit.betas, expression=expr, transl=fit.transl)
    return np.linalg.norm(verts - cap["verts"], axis=2).mean(1)


# --------------------------------------------------------------------------------------------
# Tests


@pytest.fixture(scope="module")
def body(test_body_path):
    import hoikit

    return hoikit.load_model(str(test_body_path))


@pytest.fixture(scope="module")
def protocol(body):
    """Stage I + II on the dense layout, run once for the acceptance tests."""
    from hoikit.fit import fit_body

    cap = capture(body, 240, SEED)
    layout = Layout(cap["labels"], cap["guesses"], cap["offsets"])
    fit = fit_body(body, cap["markers"], cap["labels"], layout)
    return cap, fit


def test_stage1_placement_error_meets_the_thesis(body, protocol):
    cap, fit = protocol
    err = placement_errors(body, fit, cap) * 1e3
    start = np.linalg.norm(body.v_template[cap["guesses"]] - body.v_template[cap["vertices"]], axis=1).mean() * 1e3
    print(f"Stage I placement: {err.mean():.2f} ± {err.std():.2f} mm, median {np.median(err):.2f} mm "
          f"(1-ring guesses start {start:.1f} mm off); betas {np.round(fit.betas, 2)} vs {np.round(cap['betas'], 2)}")
    assert start > 10.0, "the guesses must start well away from the truth"
    assert err.mean() <= 3.09


def test_stage2_v2v_error_meets_the_thesis(body, protocol):
    cap, fit = protocol
    err = v2v_errors(body, fit, cap) * 1e3
    print(f"Stage II v2v: {err.mean():.2f} ± {err.std():.2f} mm, median {np.median(err):.2f} mm; "
          f"{fit.timings['frames_per_s']:.0f} frames/s, Stage I {fit.timings['stage1_s']:.1f} s")
    assert err.mean() <= 4.86
    assert fit.expression.shape == (240, body.num_expression), "face markers solve the expression"
    assert {"left_index3", "right_thumb2", "jaw"} <= set(fit.active_joints)
