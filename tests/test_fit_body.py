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


def vertex_normals_at(verts: np.ndarray, faces: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Area-weighted normals of vertices ``ids`` of (F, V, 3) meshes, from their faces only."""
    ids = np.asarray(ids)
    near = faces[np.isin(faces, ids).any(1)]
    local = np.full(verts.shape[1], -1)
    local[ids] = np.arange(len(ids))
    a, b, c = (verts[:, near[:, i]] for i in range(3))
    fn = np.cross(b - a, c - a)
    n = np.zeros((verts.shape[0], len(ids), 3))
    for i in range(3):
        hit = local[near[:, i]] >= 0
        np.add.at(n, (slice(None), local[near[hit, i]]), fn[:, hit])
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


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
            for i, k in enumerate(_spread(verts[ids], count)):
                out.append((f"{side}{base}_{i}", int(ids[k])))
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


def animate(model, frames: int, rng, hands=True, face=True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Varied body poses, moving hands and face: (poses (F,J,3), transl (F,3), expression (F,E)).
    Without ``hands``/``face`` the fingers and the jaw stay still (nothing would observe them)."""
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
    if not hands:
        pose[[k for k, n in enumerate(names) if any(f in n for f in ("index", "middle", "ring", "pinky", "thumb"))]] = 0
    if not face:
        pose[j("jaw")] = 0
    return pose.transpose(2, 0, 1).astype(np.float32), transl.astype(np.float32), expression.astype(np.float32)


def capture(model, frames: int, seed: int, hands=True, face=True, betas=None, noise_m=1e-3, drop=5):
    """The synthetic protocol: truth meshes, noisy markers with drop-outs, 1-ring guesses."""
    rng = np.random.default_rng(seed)
    labels, verts_idx, offsets = dense_layout(model, hands, face)
    if betas is None:
        betas = rng.normal(0, 0.8, min(10, model.num_betas)).astype(np.float32)
    poses, transl, expression = animate(model, frames, rng, hands, face)
    expr = expression if face and model.num_expression else None
    verts, _ = model.forward(poses, betas=betas, expression=expr, transl=transl)
    normals = vertex_normals_at(verts, model.faces, verts_idx)
    truth = verts[:, verts_idx] + offsets[None, :, None] * normals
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

MOSH_ADAPTED = {"stage1_mean_mm": 3.09, "stage2_mean_mm": 4.86}  # thesis Table 2.1, shape known
MOSH_VANILLA = {"stage1_mean_mm": 4.76, "stage2_mean_mm": 5.59}  # thesis Table 2.1, shape fitted
PROTOCOL_FRAMES = 240


@pytest.fixture(scope="module")
def full_body(tmp_path_factory):
    """The test body at SMPL-X's 10,475 vertices: its 1-ring (about 1.5 cm) matches SMPL-X's, which
    is what the thesis' "guesses in the 1-ring" protocol assumes."""
    import hoikit
    from hoikit.testbody import write_test_body

    path = write_test_body(tmp_path_factory.mktemp("models") / "SMPLX_TEST_FULL.npz", seed=0, size="full")
    return hoikit.load_model(str(path))


@pytest.fixture(scope="module")
def body(test_body_path):
    import hoikit

    return hoikit.load_model(str(test_body_path))


@pytest.fixture(scope="module")
def protocol_capture(full_body):
    return capture(full_body, PROTOCOL_FRAMES, SEED)


def _report(name, fit, cap, model):
    place = placement_errors(model, fit, cap) * 1e3
    v2v = v2v_errors(model, fit, cap) * 1e3
    print(f"{name}: Stage I placement {place.mean():.2f} ± {place.std():.2f} mm (median {np.median(place):.2f}), "
          f"Stage II v2v {v2v.mean():.2f} ± {v2v.std():.2f} mm (median {np.median(v2v):.2f}); "
          f"{fit.timings['frames_per_s']:.0f} frames/s, Stage I {fit.timings['stage1_s']:.1f} s")
    return place, v2v


def test_synthetic_protocol_with_known_shape_meets_adapted_mosh(full_body, protocol_capture):
    """The thesis' adapted MoSh++ uses the subject's scanned shape: placement and pose are fitted."""
    from hoikit.fit import fit_body

    cap = protocol_capture
    layout = Layout(cap["labels"], cap["guesses"], cap["offsets"])
    fit = fit_body(full_body, cap["markers"], cap["labels"], layout, betas=cap["betas"], fit_shape=False)
    place, v2v = _report("known shape", fit, cap, full_body)
    start = np.linalg.norm(full_body.v_template[cap["guesses"]] - full_body.v_template[cap["vertices"]], axis=1)
    assert start.mean() > 0.012, "the 1-ring guesses start well away from the truth"
    assert place.mean() <= MOSH_ADAPTED["stage1_mean_mm"]
    assert v2v.mean() <= MOSH_ADAPTED["stage2_mean_mm"]
    assert fit.expression.shape == (PROTOCOL_FRAMES, full_body.num_expression), "face markers solve the expression"
    assert {"left_index3", "right_thumb2", "jaw"} <= set(fit.active_joints)
    np.testing.assert_allclose(fit.betas, cap["betas"], atol=1e-6)


def test_synthetic_protocol_with_fitted_shape_meets_vanilla_mosh(full_body, protocol_capture):
    """Shape, placement and poses all fitted (vanilla MoSh++ fits the shape too)."""
    from hoikit.fit import fit_body

    cap = protocol_capture
    layout = Layout(cap["labels"], cap["guesses"], cap["offsets"])
    fit = fit_body(full_body, cap["markers"], cap["labels"], layout)
    place, v2v = _report("fitted shape", fit, cap, full_body)
    assert place.mean() <= MOSH_VANILLA["stage1_mean_mm"]
    assert v2v.mean() <= MOSH_VANILLA["stage2_mean_mm"]
    height = full_body.height(fit.betas) - full_body.height(cap["betas"])
    assert abs(height) < 0.01, f"height off by {height * 1e3:.1f} mm"
    assert len(fit.stage1["frames"]) == 12


# --------------------------------------------------------------------------------------------
# Bad input and edge cases (small body, body markers, Stage II alone for speed)


@pytest.fixture(scope="module")
def body_capture(body):
    return capture(body, 60, 1, hands=False, face=False)


def _fit(body, cap, markers=None, labels=None, **kw):
    from hoikit.fit import fit_body

    layout = Layout(cap["labels"], cap["vertices"], cap["offsets"])
    kw.setdefault("stage1", False)
    return fit_body(body, cap["markers"] if markers is None else markers, cap["labels"] if labels is None else labels,
                    layout, betas=cap["betas"], **kw)


def test_missing_markers_and_frames_are_held_and_flagged(body, body_capture):
    from hoikit import fit

    cap = body_capture
    markers = cap["markers"].copy()
    markers[20:24] = np.nan                      # four frames with no marker at all
    markers[30, :40] = np.inf                    # non-finite samples count as missing
    result = _fit(body, cap, markers)
    assert np.all(result.flags[20:24] & fit.MISSING)
    np.testing.assert_allclose(result.poses[20:24], result.poses[19:20].repeat(4, 0), atol=1e-6)
    assert result.flags[30] & fit.FEW
    assert np.isnan(result.residuals[20:24]).all() and np.isnan(result.residuals[30, :40]).all()
    assert np.isnan(result.residuals[np.isnan(markers[..., 0])]).all()
    err = v2v_errors(body, result, cap)
    assert err[np.r_[0:20, 24:60]].mean() < 0.004 and np.isfinite(result.poses).all()


def test_swapped_markers_are_left_out_and_flagged(body, body_capture):
    from hoikit import fit

    cap = body_capture
    markers = cap["markers"].copy()
    a, b = cap["labels"].index("left_knee_0"), cap["labels"].index("right_elbow_0")
    markers[10:15, [a, b]] = markers[10:15, [b, a]]
    result = _fit(body, cap, markers)
    assert np.all(result.flags[10:15] & fit.OUTLIERS)
    assert not np.any(result.flags[:10] & fit.OUTLIERS)
    assert np.all(result.residuals[10:15, [a, b]] > 0.3), "the swapped markers are reported far off"
    assert np.nanmax(np.delete(result.residuals[10:15], [a, b], axis=1)) < 0.01, "the rest still fit"


def test_labels_match_ignoring_prefix_and_case_and_unknowns_are_reported(body, body_capture):
    cap = body_capture
    labels = ["Subject:" + name.upper() for name in cap["labels"]]
    markers = np.concatenate([cap["markers"], np.zeros((60, 1, 3), np.float32)], axis=1)
    result = _fit(body, cap, markers, labels + ["Subject:STRAY"])
    assert result.unmatched == ["Subject:STRAY"] and result.absent == []
    assert np.isnan(result.residuals[:, -1]).all() and result.residuals.shape == (60, len(labels) + 1)
    assert np.nanmedian(result.residuals) < 0.003


def test_bad_input_is_a_clear_error(body, body_capture):
    from hoikit.fit import fit_body

    cap = body_capture
    bad = Layout(cap["labels"], cap["vertices"].copy(), cap["offsets"])
    bad.vertices[3] = body.num_vertices + 5
    with pytest.raises(ValueError, match=f"marker '{cap['labels'][3]}'.*past the model's {body.num_vertices} vertices"):
        fit_body(body, cap["markers"], cap["labels"], bad, stage1=False)
    with pytest.raises(ValueError, match="only 0 capture labels match"):
        fit_body(body, cap["markers"], [f"x{i}" for i in range(len(cap["labels"]))], bad)
    with pytest.raises(ValueError, match="not metres"):
        fit_body(body, cap["markers"] * 1e6, cap["labels"], Layout(cap["labels"], cap["vertices"], cap["offsets"]))
    with pytest.raises(ValueError, match="shape"):
        fit_body(body, cap["markers"][0], cap["labels"], bad)
    with pytest.raises(ValueError, match="unknown fit option"):
        _fit(body, cap, sigmaa=0.1)


def test_all_missing_capture_is_flagged_not_a_crash(body, body_capture):
    from hoikit import fit

    cap = body_capture
    result = _fit(body, cap, np.full_like(cap["markers"], np.nan))
    assert np.all(result.flags & fit.MISSING) and np.isfinite(result.poses).all()
    with pytest.raises(ValueError, match="no frame has 3 or more visible markers"):
        _fit(body, cap, np.full_like(cap["markers"], np.nan), stage1=True)


def test_job_reports_progress_and_cancels_cleanly(body, body_capture):
    from hoikit.fit import FitCancelled, start_fit_body

    cap = body_capture
    many = np.tile(cap["markers"], (40, 1, 1))
    layout = Layout(cap["labels"], cap["vertices"], cap["offsets"])
    job = start_fit_body(body, many, cap["labels"], layout, stage1=False, betas=cap["betas"])
    job.cancel()
    with pytest.raises(FitCancelled):
        job.result()
    assert job.done()
    job = start_fit_body(body, cap["markers"], cap["labels"], layout, stage1=False, betas=cap["betas"])
    fit_result = job.result()
    done, total = job.progress()
    assert done == total == 60 and job.done() and fit_result.poses.shape == (60, body.num_joints, 3)


# --------------------------------------------------------------------------------------------
# Joint targets and the open body


def test_joint_targets_recover_a_synthetic_skeleton(body):
    """Joints of a posed, reshaped test body (plus 2 mm noise) through a name map."""
    from hoikit.fit import fit_joints

    rng = np.random.default_rng(3)
    betas = rng.normal(0, 0.8, 10).astype(np.float32)
    poses, transl, _ = animate(body, 80, rng)
    poses[:, 22:25] = 0  # jaw and eyes: no joint below them is observed
    _, joints = body.forward(poses, betas=betas, transl=transl)
    names = [f"J_{n}" for n in body.joint_names] + ["stray"]
    noisy = joints + rng.normal(0, 0.002, joints.shape).astype(np.float32)
    noisy = np.concatenate([noisy, np.zeros((80, 1, 3), np.float32)], axis=1)
    result = fit_joints(body, noisy, names, {f"J_{n}": n for n in body.joint_names if "eye" not in n})
    print("per-joint error mm:", {k: round(v["mean_mm"], 1) for k, v in list(result.per_joint.items())[:8]})
    assert result.errors.shape == (80, body.num_joints - 2)
    assert result.unmapped == ["J_left_eye_smplhf", "J_right_eye_smplhf", "stray"]
    assert np.nanmean(result.errors) < 0.003
    assert max(v["mean_mm"] for v in result.per_joint.values()) < 6.0
    bones = np.linalg.norm(body.joints_rest(result.betas) - body.joints_rest(betas), axis=1)[:22]
    assert bones.max() < 0.01, "the shape fit reproduces the skeleton's proportions"
    _, fitted = body.forward(result.poses, betas=result.betas, transl=result.transl)
    assert np.linalg.norm(fitted - joints, axis=2)[:, :22].mean() < 0.004


def test_open_body_fits_a_reshaped_version_of_itself():
    import hoikit
    from hoikit.fit import fit_body

    model = hoikit.open_body()
    assert model.num_betas >= 12
    rng = np.random.default_rng(2)
    betas = np.zeros(model.num_betas, np.float32)
    betas[:9] = rng.normal(0, 1.0, 9)  # scale, bone lengths, widths
    labels, verts, offsets = dense_layout(model, hands=False, face=False)
    frames = 90
    poses, transl, _ = animate(model, frames, rng, hands=False, face=False)
    v, _ = model.forward(poses, betas=betas, transl=transl)
    normals = vertex_normals_at(v, model.faces, verts)
    markers = (v[:, verts] + offsets[None, :, None] * normals + rng.normal(0, 1e-3, (frames, len(verts), 3)))
    result = fit_body(model, markers.astype(np.float32), labels, Layout(labels, verts, offsets))
    # Single betas trade against each other and the markers' slides (upper arm against forearm);
    # the body they make is what must come back: its bones and its height.
    parents = np.asarray(model.parents)[1:22]
    bones = lambda b: (lambda j: j[1:22] - j[parents])(model.joints_rest(b))  # noqa: E731
    bone_err = np.linalg.norm(bones(result.betas) - bones(betas), axis=1)
    assert bone_err.max() < 0.015 and bone_err.mean() < 0.004, (bone_err.max(), bone_err.mean())
    assert abs(model.height(result.betas) - model.height(betas)) < 0.01
    assert np.nanmedian(result.residuals) < 0.003
