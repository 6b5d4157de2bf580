"""hoikit.physics: the GRIP/GOAL grasp-stability protocol on Bullet (docs/physics.md).

Analytic scenes built from numpy meshes (metres, Y up): a free fall, a box in a fixed open box,
a box pinched between two fixed plates, a concave object decomposed by vhacd, sequences.
"""
import importlib
import json
import math
import sys

import numpy as np
import pytest

from hoikit import physics, spatial
from test_spatial import icosphere

DT = 1.0 / 240.0
G = 9.81
# Bullet integrates semi-implicit Euler: v_n = n g dt, x_n = Σ v_k dt = g dt² n(n+1)/2
FALL_5 = G * DT * DT * 5 * 6 / 2  # 2.5547 mm after 5 steps (the analytic ½ g t² is 2.1289 mm)


# --- meshes -------------------------------------------------------------------------------------

def box(lo, hi):
    """Closed box, triangles counter-clockwise seen from outside."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def quad(c, u, w):
    """Rectangle around centre c with half-edge vectors u and w (two triangles)."""
    c, u, w = (np.asarray(a, float) for a in (c, u, w))
    return np.array([c - u - w, c + u - w, c + u + w, c - u + w]), np.array([[0, 1, 2], [0, 2, 3]])


def merge(*meshes):
    vs, fs, n = [], [], 0
    for v, f in meshes:
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


def prism(poly, y0, y1, star):
    """Closed prism over a polygon (x, z) counter-clockwise seen from +Y, star-shaped from `star`."""
    poly = np.asarray(poly, float)
    n = len(poly)
    v = np.vstack([np.c_[poly[:, 0], np.full(n, y0), poly[:, 1]], np.c_[poly[:, 0], np.full(n, y1), poly[:, 1]]])
    ring = [(star + k) % n for k in range(n)]
    f = []
    for a, b in zip(ring[1:-1], ring[2:]):
        f += [[star + n, b + n, a + n], [star, a, b]]
    for i in range(n):
        j = (i + 1) % n
        f += [[i, i + n, j + n], [i, j + n, j]]
    return v, np.array(f)


def _grid_on_mesh(v, f, g):
    """Points on every triangle: barycentric grid of spacing g."""
    for a, b, c in v[f]:
        for s in g:
            for t in g:
                if s + t <= 1:
                    yield a + s * (b - a) + t * (c - a)


def _in_hull(points, queries, tol):
    """Queries inside the convex hull of a few points (planes through every triple that has all
    points on one side)."""
    n = len(points)
    inside = np.ones(len(queries), bool)
    for i in range(n):
        for j in range(i + 1, n):
            for k in range(j + 1, n):
                nrm = np.cross(points[j] - points[i], points[k] - points[i])
                if np.linalg.norm(nrm) < 1e-12:
                    continue
                side = (points - points[i]) @ nrm
                if (side <= 1e-12).all():
                    inside &= (queries - points[i]) @ nrm <= tol * np.linalg.norm(nrm)
                elif (side >= -1e-12).all():
                    inside &= (queries - points[i]) @ nrm >= -tol * np.linalg.norm(nrm)
    return inside


CUBE = box([-0.02, 0.0, -0.02], [0.02, 0.04, 0.02])  # 4 cm, resting on y = 0
FLOOR = quad([0, 0, 0], [0.1, 0, 0], [0, 0, 0.1])
FAR_FLOOR = quad([0, -1, 0], [0.1, 0, 0], [0, 0, 0.1])
# open box 6 × 6 cm, 5 cm walls, floor at y = 0: a fixed concave "cup" made of triangles
CUP = merge(quad([0, 0, 0], [0.03, 0, 0], [0, 0, 0.03]),
            quad([-0.03, 0.025, 0], [0, 0.025, 0], [0, 0, 0.03]),
            quad([0.03, 0.025, 0], [0, 0.025, 0], [0, 0, 0.03]),
            quad([0, 0.025, -0.03], [0.03, 0, 0], [0, 0.025, 0]),
            quad([0, 0.025, 0.03], [0.03, 0, 0], [0, 0.025, 0]))


def plates(half_gap):
    """Two fixed vertical plates at x = ±half_gap, 10 cm square, around the cube."""
    return merge(quad([-half_gap, 0.02, 0], [0, 0.05, 0], [0, 0, 0.05]),
                 quad([half_gap, 0.02, 0], [0, 0.05, 0], [0, 0, 0.05]))


SQUEEZE = plates(0.02 - 0.0002)  # 0.2 mm into each side of the cube
SPREAD = plates(0.02 + 0.0008)  # the same plates 2 mm further apart: 0.8 mm gaps

BLENDER = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # model (x, y, z) → Blender (x, -z, y)


def moved(mesh, R, t=(0, 0, 0)):
    v, f = mesh
    return v @ np.asarray(R).T + np.asarray(t, float), f


# --- the protocol -------------------------------------------------------------------------------

def test_free_fall_is_semi_implicit_euler_and_unstable():
    r = physics.stability(*FAR_FLOOR, *CUBE)
    assert not r.stable
    assert r.displacement_m == pytest.approx(FALL_5, rel=1e-9)  # 2.5547 mm
    assert r.translation_m == pytest.approx(FALL_5, rel=1e-9)
    assert 0.5 * G * (5 * DT) ** 2 == pytest.approx(0.0021289, rel=1e-4)  # ½gt², Euler says 6/5 of it
    assert r.rotation_deg < 1e-4
    assert r.penetration_m == 0.0
    assert (r.steps, r.threshold_m) == (5, 0.001)
    one = physics.stability(*FAR_FLOOR, *CUBE, steps=1)
    assert one.displacement_m == pytest.approx(G * DT * DT, rel=1e-9)  # 0.17 mm: stable after 1 step
    assert one.stable
    fine = physics.stability(*FAR_FLOOR, *CUBE, steps=10, timestep=1 / 480)
    assert fine.displacement_m == pytest.approx(G * (1 / 480) ** 2 * 55, rel=1e-9)


def test_box_rests_on_a_floor_and_in_an_open_box():
    on_floor = physics.stability(*FLOOR, *CUBE)
    # measured 27 µm: Bullet keeps 4 of the face's contacts and the cube rocks 0.07° (7-45 µm over
    # its 24 equivalent body frames; the frame is the canonical one, the identity)
    assert on_floor.stable and on_floor.displacement_m < 5e-5
    in_cup = physics.stability(*CUP, *CUBE)
    assert in_cup.stable and in_cup.displacement_m < 5e-5  # measured 35 µm
    # turned 20° about Y
    c, s = math.cos(math.radians(20)), math.sin(math.radians(20))
    turned = moved(CUBE, [[c, 0, s], [0, 1, 0], [-s, 0, c]], (0.0, 0.0, 0.0))
    r = physics.stability(*CUP, *turned)
    assert r.stable and r.displacement_m < 1e-4  # measured 36 µm
    # the contact is measured, never deep
    assert 0 < in_cup.penetration_m < 1e-4  # the two 10 µm collision margins
    # the floor removed: the cup's walls alone do not hold it (they are 1 cm away)
    walls = (CUP[0], CUP[1][2:])
    assert physics.stability(*walls, *CUBE).displacement_m == pytest.approx(FALL_5, rel=1e-9)


def test_pinch_between_plates_holds_by_friction():
    held = physics.stability(*SQUEEZE, *CUBE)
    assert held.stable
    assert held.displacement_m < 4e-4  # measured 0.16 mm (Bullet tilts it 0.16°, see docs)
    assert held.penetration_m == pytest.approx(0.0002 + 2e-5, abs=2e-6)
    spread = physics.stability(*SPREAD, *CUBE)
    assert not spread.stable
    assert spread.displacement_m == pytest.approx(FALL_5, rel=1e-9)
    frictionless = physics.stability(*SQUEEZE, *CUBE, friction=0.0)
    assert not frictionless.stable and frictionless.displacement_m > 0.0025  # 2.58 mm


def test_gravity_along_other_axes():
    # the whole pinch and cup scenes in Blender's Z-up axes, gravity −Z
    for hand, stable in ((SQUEEZE, True), (SPREAD, False), (CUP, True)):
        r = physics.stability(*moved(hand, BLENDER), *moved(CUBE, BLENDER), gravity=(0, 0, -G))
        assert r.stable is stable
        if not stable:
            assert r.displacement_m == pytest.approx(FALL_5, rel=1e-9)
    # gravity along +X, parallel to the floor: nothing presses the cube on it, so it is not held
    # (with the prior methods' friction of 9 the floor's 10 µm margin contact tips it as it goes:
    # its centre moves 1.72 mm, its far corner 2.51 mm, nearly the free fall)
    r = physics.stability(*FLOOR, *CUBE, gravity=(G, 0, 0))
    assert not r.stable and r.max_vertex_displacement_m == pytest.approx(FALL_5, rel=0.02)
    assert physics.stability(*FLOOR, *CUBE, gravity=(G, 0, 0), friction=0.8).displacement_m == \
        pytest.approx(FALL_5, rel=0.01)  # skin-like friction: it slides freely
    # gravity up: the floor holds nothing
    up = physics.stability(*FLOOR, *CUBE, gravity=(0, G, 0))
    assert not up.stable and up.displacement_m == pytest.approx(FALL_5, rel=1e-6)
    # twice the gravity, twice the fall
    assert physics.stability(*FAR_FLOOR, *CUBE, gravity=(0, -2 * G, 0)).displacement_m == \
        pytest.approx(2 * FALL_5, rel=1e-9)


def test_concave_object_is_a_shell_of_pieces_on_its_surface(capfd):
    """A closed concave object collides as small convex pieces of its surface near the hand, each
    reaching inwards but never out of the object (V-HACD's hulls bridged concavities by up to 9 mm)."""
    physics.clear_cache()
    ell = prism([(0, 0), (0.04, 0), (0.04, 0.02), (0.02, 0.02), (0.02, 0.04), (0, 0.04)], 0.0, 0.04, star=3)
    d = physics.decompose(*ell)
    assert d.method == "shell" and d.num_hulls == 0 and d.closed
    assert d.volume_m3 == pytest.approx(3 * 0.02 * 0.02 * 0.04, rel=1e-12)  # 48 cm³, from the mesh
    assert physics.decompose(*ell) is d  # cached
    turned = moved(ell, BLENDER.T, (0.3, 0.1, -0.2))
    # the same mesh moved is decomposed anew: the simulation runs in the frame the object is given
    # in, so a verdict never depends on where the same mesh was met before
    assert physics.decompose(*turned) is not d and physics.decompose(*turned).volume_m3 == pytest.approx(d.volume_m3)
    # a "hand" plate in the L's inner corner: the pieces there lie within the L (its notch, x and
    # z above 2 cm, stays empty), reach at most 4 mm in, and cover the surface near the plate
    plate = quad([0.03, 0.02, 0.03], [0.02, 0, 0], [0, 0, 0.02])
    pieces = physics._shell(ell[0].astype(float), ell[1], *plate, 0.006, physics._inward(ell[0].astype(float), ell[1], 0.004), 0.02)
    pts = np.vstack(pieces)
    assert (pts >= -1e-9).all() and (pts <= 0.04 + 1e-9).all()
    assert not ((pts[:, 0] > 0.02 + 1e-9) & (pts[:, 2] > 0.02 + 1e-9)).any()
    g = np.linspace(0, 1, 9)
    surface = np.array([p for p in _grid_on_mesh(*ell, g)])
    near = np.linalg.norm(np.maximum(np.abs(surface - [0.03, 0.02, 0.03]) - [0.01, 0, 0.01], 0), axis=1) < 0.01
    inside = np.zeros(len(surface), bool)
    for h in pieces:
        inside |= _in_hull(h, surface, 1e-6)
    assert inside[near].all()
    # on the floor: stable; lifted 1 cm: falls
    floor = quad([0.02, 0, 0.02], [0.1, 0, 0], [0, 0, 0.1])
    assert physics.stability(*floor, *ell).stable
    assert physics.stability(*floor, ell[0] + [0, 0.01, 0], ell[1]).displacement_m == pytest.approx(FALL_5, rel=1e-6)
    out, _ = capfd.readouterr()
    assert out == ""  # Bullet's prints stay off stdout


def test_convex_object_is_its_own_hull_with_exact_mass():
    physics.clear_cache()
    d = physics.decompose(*box([0, 0, 0], [0.02, 0.04, 0.06]))
    assert d.method == "convex" and d.num_hulls == 1 and len(d.hulls[0]) == 8
    assert d.volume_m3 == pytest.approx(4.8e-5, rel=1e-12)
    np.testing.assert_allclose(d.centre, [0.01, 0.02, 0.03], atol=1e-15)
    # principal moments per unit density of a 2 × 4 × 6 cm box: V (b² + c²) / 12
    want = sorted(4.8e-5 * (a * a + b * b) / 12 for a, b in ((0.04, 0.06), (0.02, 0.06), (0.02, 0.04)))
    np.testing.assert_allclose(sorted(d.inertia_m5), want, rtol=1e-9)


def test_equal_moments_get_the_world_axes_whatever_basis_eigh_returns():
    """A cube's, sphere's or cylinder's axes are not eigh's (its last bits differ between CPUs)."""
    rng = np.random.default_rng(3)
    for moments, free in (([1.0, 1.0, 1.0], slice(0, 3)), ([0.4, 1.0, 1.0 + 1e-12], slice(1, 3))):
        want = None
        for _ in range(5):
            q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
            axes = np.eye(3)[:, [1, 0, 2]] if free.start else q  # a cylinder along y: its axis first
            if free.start:  # any basis of the plane across it
                a = rng.uniform(0, 2 * np.pi)
                axes[:, 1:] = axes[:, 1:] @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            got = spatial.canonical_axes(np.array(moments), axes)
            np.testing.assert_allclose(got.T @ got, np.eye(3), atol=1e-12)
            if want is None:
                want = got
            np.testing.assert_allclose(got, want, atol=1e-12)
        np.testing.assert_allclose(np.abs(want[:, free]), np.eye(3)[:, [0, 2]] if free.start else np.eye(3), atol=1e-12)
    # distinct moments keep eigh's axes
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    np.testing.assert_array_equal(spatial.canonical_axes(np.array([0.2, 0.5, 1.0]), q), q)
    # the same cube turned a quarter about Y: eigh gave it a frame turned 27° (CPU-dependent)
    turned = moved(CUBE, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    np.testing.assert_allclose(physics.decompose(*turned).axes, np.eye(3), atol=1e-12)
    # a sphere's vertices, as a swap aligns it (eigh turned it 4° on an AMD EPYC)
    v = icosphere(3, 0.045)[0]
    np.testing.assert_allclose(spatial.principal_axes(np.cov((v - v.mean(axis=0)).T))[1], np.eye(3), atol=1e-12)


def test_density_scales_out_with_a_static_hand():
    light = physics.stability(*SQUEEZE, *CUBE, density=200)
    heavy = physics.stability(*SQUEEZE, *CUBE, density=5000)
    assert light.stable and heavy.stable
    assert light.displacement_m == pytest.approx(heavy.displacement_m, rel=1e-6)


def test_faces_grouped_by_cell_as_unique_per_cell():
    """The one-pass grouping of the hand's patches and the shell's pieces gives per cell exactly
    what np.unique of that cell's faces (in their order) gives."""
    rng = np.random.default_rng(2)
    faces = rng.integers(0, 500, (3000, 3))
    centres = rng.uniform(0, 0.1, (3000, 3))
    groups = physics._by_cell(faces, centres, 0.015)
    _, label = np.unique(np.floor(centres / 0.015).astype(np.int64), axis=0, return_inverse=True)
    assert len(groups) == label.max() + 1
    for k, (used, local) in enumerate(groups):
        want_used, want_local = np.unique(faces[label.reshape(-1) == k], return_inverse=True)
        np.testing.assert_array_equal(used, want_used)
        np.testing.assert_array_equal(local, want_local.reshape(-1, 3))


# --- sequences ----------------------------------------------------------------------------------

def _sequence():
    """Five frames of two plates (the same 8-vertex topology) around a moving cube."""
    floor = merge(quad([-0.05, 0, 0], [0.05, 0, 0], [0, 0, 0.1]), quad([0.05, 0, 0], [0.05, 0, 0], [0, 0, 0.1]))
    far = (floor[0] + [0, -0.5, 0], floor[1])
    deep = plates(0.005)
    hands = np.stack([SQUEEZE[0], SPREAD[0], floor[0], far[0], deep[0]])
    c, s = math.cos(0.5), math.sin(0.5)
    rots = np.stack([np.eye(3), np.eye(3), [[c, 0, s], [0, 1, 0], [-s, 0, c]], np.eye(3), np.eye(3)])
    trans = np.array([[0, 0, 0], [0, 0, 0], [0.01, 0, -0.02], [0, 0, 0], [0, 0, 0]], float)
    return hands, SQUEEZE[1], rots, trans


def test_sequence_mixed_verdicts_and_ratio():
    physics.clear_cache()
    hands, hand_f, rots, trans = _sequence()
    rest, faces = CUBE
    verts = np.einsum("fij,vj->fvi", rots, rest) + trans[:, None, :]
    seq = physics.stability_over_frames(hands, hand_f, verts, faces)
    assert seq.stable.tolist() == [True, False, True, False, False]
    assert seq.stable_ratio == pytest.approx(0.4)
    assert seq.displacement_m[1] == pytest.approx(FALL_5, rel=1e-9)
    assert seq.displacement_m[3] == pytest.approx(FALL_5, rel=1e-9)
    assert np.isnan(seq.displacement_m[4]) and "inside the hand" in seq.results[4].problem
    assert seq.results[4].penetration_m == pytest.approx(0.015, abs=1e-4)
    report = json.loads(json.dumps(seq.to_dict()))
    assert report["stable"] == [True, False, True, False, False] and report["stable_ratio"] == pytest.approx(0.4)
    assert report["problems"].keys() == {"4"} and report["displacement_mm"][4] is None
    # rest mesh + poses give the same verdicts; a subset of frames
    posed = physics.stability_over_frames(hands, hand_f, rest, faces, frames=[0, 2], rotations=rots,
                                          translations=trans)
    assert posed.frames.tolist() == [0, 2] and posed.stable_ratio == 1.0
    np.testing.assert_allclose(posed.displacement_m, seq.displacement_m[[0, 2]], atol=2e-5)
    # each frame alone gives exactly the batch's numbers (same reference mesh and pose, fresh world
    # per frame)
    assert physics.stability(hands[0], hand_f, verts[0], faces).displacement_m == seq.results[0].displacement_m
    for k, i in enumerate((0, 2)):
        alone = physics.stability(hands[i], hand_f, rest, faces, rotation=rots[i], translation=trans[i])
        assert alone.displacement_m == posed.results[k].displacement_m
    # deterministic
    again = physics.stability_over_frames(hands, hand_f, verts, faces)
    assert [r.displacement_m for r in again.results[:4]] == [r.displacement_m for r in seq.results[:4]]
    # a still hand (V, 3) and a boolean mask of frames
    still = physics.stability_over_frames(SQUEEZE[0], SQUEEZE[1], verts, faces, frames=[True, True, False, False, False])
    assert still.stable.tolist() == [True, True]
    assert math.isnan(physics.stability_over_frames(hands, hand_f, verts, faces, frames=[]).stable_ratio)


def test_sequence_decomposes_once(monkeypatch):
    physics.clear_cache()
    calls = []
    real = physics._build_decomposition
    monkeypatch.setattr(physics, "_build_decomposition", lambda *a: calls.append(1) or real(*a))
    hands, hand_f, rots, trans = _sequence()
    verts = np.einsum("fij,vj->fvi", rots, CUBE[0]) + trans[:, None, :]
    physics.stability_over_frames(hands, hand_f, verts, CUBE[1])
    physics.stability_over_frames(hands, hand_f, verts, CUBE[1], frames=[2])  # frame 0 is the reference
    physics.stability(hands[2], hand_f, CUBE[0], CUBE[1], rotation=rots[2], translation=trans[2])
    assert len(calls) == 1
    physics.stability(hands[2], hand_f, verts[2], CUBE[1])  # the cube given where it is: its own frame
    assert len(calls) == 2


# --- bad input ----------------------------------------------------------------------------------

def _bad(hand=SQUEEZE, obj=CUBE, **kw):
    return physics.stability(hand[0], hand[1], obj[0], obj[1], **kw)


def test_bad_vertices_and_faces():
    nan_obj = CUBE[0].copy()
    nan_obj[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"object_vertices holds NaN or inf .*index 3"):
        _bad(obj=(nan_obj, CUBE[1]))
    inf_hand = SQUEEZE[0].copy()
    inf_hand[0, 0] = np.inf
    with pytest.raises(ValueError, match="hand_vertices holds NaN or inf"):
        _bad(hand=(inf_hand, SQUEEZE[1]))
    with pytest.raises(ValueError, match="object_faces is empty"):
        _bad(obj=(CUBE[0], np.zeros((0, 3), int)))
    with pytest.raises(ValueError, match=r"hand_faces must be triangles of shape \(F, 3\), got \(2, 4\)"):
        _bad(hand=(SQUEEZE[0], np.array([[0, 1, 2, 3], [4, 5, 6, 7]])))
    with pytest.raises(ValueError, match="object_faces refers to vertex 8 but object_vertices has 8 vertices"):
        _bad(obj=(CUBE[0], np.vstack([CUBE[1], [[0, 1, 8]]])))
    with pytest.raises(ValueError, match=r"hand_faces holds a negative vertex index \(-7\)"):
        _bad(hand=(SQUEEZE[0], -SQUEEZE[1]))
    with pytest.raises(ValueError, match="integer vertex indices"):
        _bad(obj=(CUBE[0], CUBE[1] + 0.5))
    with pytest.raises(ValueError, match=r"object_vertices must have shape \(N, 3\)"):
        _bad(obj=(CUBE[0][:, :2], CUBE[1]))
    with pytest.raises(ValueError, match="hand_vertices is empty"):
        _bad(hand=(np.zeros((0, 3)), SQUEEZE[1]))


def test_degenerate_object_and_deep_start():
    flat = quad([0, 0.01, 0], [0.02, 0, 0], [0, 0, 0.02])
    with pytest.raises(ValueError, match="degenerate.*no volume"):
        _bad(hand=FLOOR, obj=flat)
    with pytest.raises(ValueError, match="degenerate"):
        _bad(hand=FLOOR, obj=box([-0.02, 0.01, -0.02], [0.02, 0.01, 0.02]))  # zero height
    with pytest.raises(ValueError, match=r"starts 15\.0 mm inside the hand \(more than max_penetration_m = 10 mm\)"):
        _bad(hand=plates(0.005))
    assert not _bad(hand=plates(0.005), max_penetration_m=0.02).problem  # allowed: simulated
    # wholly inside a closed hand mesh, where Bullet sees no triangle
    with pytest.raises(ValueError, match="inside the hand"):
        _bad(hand=box([-0.1, -0.1, -0.1], [0.1, 0.1, 0.1]))


def test_bad_parameters_and_sequences():
    for kw, msg in ((dict(steps=0), "steps"), (dict(threshold_m=-1), "threshold_m"),
                    (dict(gravity=(0, np.nan, 0)), "gravity"), (dict(density=0), "density"),
                    (dict(friction=-0.1), "friction"), (dict(timestep=0), "timestep"),
                    (dict(restitution=2), "restitution")):
        with pytest.raises(ValueError, match=msg):
            _bad(**kw)
    hands, hand_f, rots, trans = _sequence()
    verts = np.einsum("fij,vj->fvi", rots, CUBE[0]) + trans[:, None, :]
    with pytest.raises(ValueError, match="frame counts differ: hand_vertices 5, object_vertices 4"):
        physics.stability_over_frames(hands, hand_f, verts[:4], CUBE[1])
    with pytest.raises(ValueError, match=r"frames must lie in \[0, 5\)"):
        physics.stability_over_frames(hands, hand_f, verts, CUBE[1], frames=[7])
    bent = verts.copy()
    bent[2, 0] += [0.003, 0, 0]
    with pytest.raises(ValueError, match=r"object_vertices\[2\] are not a rigid motion .*deviate by 2\.42 mm, more than rigid_tolerance_m = 0\.1 mm"):
        physics.stability_over_frames(hands, hand_f, bent, CUBE[1])
    with pytest.raises(ValueError, match="proper rotation"):
        physics.stability_over_frames(hands, hand_f, CUBE[0], CUBE[1], rotations=-rots, translations=trans)
    bad_hand = hands.copy()
    bad_hand[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"hand_vertices\[1\] holds NaN"):
        physics.stability_over_frames(bad_hand, hand_f, verts, CUBE[1])


def test_pybullet_failure_is_wrapped_and_connections_closed(monkeypatch):
    pb = physics._pybullet()
    opened = []
    connect = pb.connect

    def spy(*a, **k):
        cid = connect(*a, **k)
        opened.append(cid)
        return cid

    def fail(*a, **k):
        raise pb.error("boom")

    monkeypatch.setattr(pb, "connect", spy)
    monkeypatch.setattr(pb, "stepSimulation", fail)
    with pytest.raises(physics.PhysicsError, match="pybullet failed while stepping the simulation: boom"):
        _bad()
    assert opened and not any(pb.isConnected(physicsClientId=c) for c in opened)
    with pytest.raises(physics.PhysicsError):
        physics.stability_over_frames(*_sequence()[:2], np.stack([CUBE[0]] * 5), CUBE[1])
    assert not any(pb.isConnected(physicsClientId=c) for c in opened)


def test_without_pybullet_import_works_and_calls_say_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pybullet", None)  # import pybullet now raises ImportError
    fresh = importlib.reload(physics)
    try:
        assert fresh.available() is False
        with pytest.raises(ImportError, match=r"pip install pybullet==3\.2\.7"):
            fresh.stability(*SQUEEZE, *CUBE)
        with pytest.raises(ImportError, match=r"pip install pybullet==3\.2\.7"):
            fresh.stability_over_frames(*SQUEEZE, *CUBE)
    finally:
        monkeypatch.undo()
        importlib.reload(physics)
    assert physics.available()


def test_a_grasp_moved_rigidly_gets_the_same_verdict():
    """One carried grasp of the open body (a box in its closed hand) judged at eight places and
    turns of the whole scene, gravity turned with it, the box given as the swap and the take paths
    give it (its rest mesh and pose): judged in its own frame, the same motion every time. (Judged
    in world axes, the hand's patches were cut on a world grid and the same grasp moved 0.3-4.2 mm.
    An object given already placed is judged in that placement's frame: docs/physics.md, Limits.)"""
    from hoikit import open_body, rotations, synthetic

    body = open_body()
    take = synthetic.pick_and_carry(body, carry_s=1.0)
    f = 50
    verts, _ = body.forward(take["poses"][f:f + 1], transl=take["trans"][f:f + 1])
    hand = verts[0].astype(np.float64)
    R, T = take["object_rotations"][f], take["object_translations"][f]
    rng = np.random.default_rng(5)
    moves = [(np.eye(3), rng.uniform(0, 0.03, 3)) for _ in range(5)]
    moves += [(rotations.aa_to_matrix(rng.normal(0, 1, (1, 3)).astype(np.float32))[0].astype(np.float64), np.zeros(3))
              for _ in range(3)]
    shown = [physics.stability(hand @ q.T + t, body.faces, take["object_vertices"], take["object_faces"],
                               rotation=q @ R, translation=q @ T + t, gravity=q @ np.array([0.0, -G, 0.0]))
             for q, t in moves]
    d = np.array([r.displacement_m for r in shown])
    assert np.ptp(d) < 1e-4, d  # float noise in the turned scene: measured 48 µm (world axes: 0.3-4.2 mm)
    assert len({r.stable for r in shown}) == 1
