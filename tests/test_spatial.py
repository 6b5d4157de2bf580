"""hoikit.spatial: closest points, winding numbers, signed distances and triangle intersection,
against numpy brute force (f64, over every triangle) and analytic geometry."""
import math

import numpy as np
import pytest

from hoikit.mesh import load_mesh
from hoikit.spatial import MeshIndex

YCB = ["ycb_006_mustard_bottle.obj", "ycb_011_banana.obj", "ycb_035_power_drill.obj", "ycb_037_scissors.obj"]
TOL = 1e-7  # metres, the acceptance tolerance against brute force


# ----------------------------------------------------------------------------- reference geometry


def icosphere(level=3, radius=1.0, centre=(0.0, 0.0, 0.0)):
    """Outward, counter-clockwise icosphere: (V, 3) float32 vertices, (F, 3) int faces."""
    t = (1 + 5 ** 0.5) / 2
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    v = [np.array(p, float) / np.linalg.norm(p) for p in v]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
         (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(level):
        mid = {}

        def m(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = v[a] + v[b]
                v.append(p / np.linalg.norm(p))
                mid[key] = len(v) - 1
            return mid[key]

        f = [g for a, b, c in f for g in ((a, m(a, b), m(c, a)), (b, m(b, c), m(a, b)), (c, m(c, a), m(b, c)),
                                          (m(a, b), m(b, c), m(c, a)))]
    verts = np.array(v) * radius + np.asarray(centre, float)
    return verts.astype(np.float32), np.array(f, np.int64)


def box(lo, hi):
    """Closed outward axis-aligned box, 12 triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[(hi if (k >> a) & 1 else lo)[a] for a in range(3)] for k in range(8)], np.float32)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return corners, np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])


def thin_shell(radius=0.05, thickness=0.002, level=3):
    """A closed shell: an outward sphere and, facing inward, a smaller one inside it."""
    vo, fo = icosphere(level, radius)
    vi, fi = icosphere(level, radius - thickness)
    return np.concatenate([vo, vi]), np.concatenate([fo, fi[:, ::-1] + len(vo)])


def brute_distance(verts, faces, points):
    """Exact point-triangle distances (N,), min over all triangles, by plane projection and
    segment distances (not the Voronoi-region walk the library uses)."""
    a, b, c = (verts[faces[:, k]].astype(np.float64) for k in range(3))
    e0, e1 = b - a, c - a
    n = np.cross(e0, e1)
    nn = np.einsum("ij,ij->i", n, n)
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
    den = d00 * d11 - d01 ** 2
    out = np.empty(len(points))
    for i, p in enumerate(np.asarray(points, np.float64)):
        d = p - a
        d20, d21 = np.einsum("ij,ij->i", d, e0), np.einsum("ij,ij->i", d, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (d11 * d20 - d01 * d21) / den
            w = (d00 * d21 - d01 * d20) / den
            plane = np.abs(np.einsum("ij,ij->i", d, n)) / np.sqrt(nn)
        inside = (den > 0) & (v >= 0) & (w >= 0) & (v + w <= 1)
        best = np.full(len(a), np.inf)
        for P, Q in ((a, b), (b, c), (c, a)):
            e = Q - P
            ee = np.einsum("ij,ij->i", e, e)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.clip(np.where(ee > 0, np.einsum("ij,ij->i", p - P, e) / ee, 0), 0, 1)
            best = np.minimum(best, np.linalg.norm(p - (P + s[:, None] * e), axis=1))
        out[i] = np.min(np.where(inside, plane, best))
    return out


def brute_winding(verts, faces, points):
    """Generalized winding numbers (N,): solid angles (Van Oosterom-Strackee) summed over all
    triangles, in f64."""
    tri = verts[faces].astype(np.float64)
    out = np.empty(len(points))
    for i, p in enumerate(np.asarray(points, np.float64)):
        a, b, c = (tri[:, k] - p for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
        den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
        out[i] = np.sum(2 * np.arctan2(det, den)) / (4 * math.pi)
    return out


def near_surface_points(verts, faces, count, spread, rng):
    """Points around random surface points: within ``spread`` of the surface, both sides."""
    tri = verts[faces[rng.integers(0, len(faces), count)]].astype(np.float64)
    w = rng.dirichlet([1, 1, 1], count)
    on = np.einsum("nk,nkj->nj", w, tri)
    return (on + rng.normal(scale=spread, size=on.shape)).astype(np.float32)


def meshes(data_dir):
    """(name, vertices, faces, closed) for every acceptance mesh."""
    out = [("sphere", *icosphere(3, 0.05, (0.3, 1.1, -0.2)), True),
           ("box", *box((-0.02, 0.9, -0.03), (0.05, 1.0, 0.04)), True),
           ("thin shell", *thin_shell(), True)]
    for name in YCB:
        v, f = load_mesh(data_dir / "meshes" / name)
        out.append((name, v, f, True))
    return out


# ----------------------------------------------------------------------------- closest points


@pytest.fixture(scope="module")
def all_meshes(data_dir):
    return meshes(data_dir)


@pytest.mark.parametrize("k", range(7), ids=["sphere", "box", "shell"] + [y[4:-4] for y in YCB])
def test_closest_points_and_signed_distance_match_brute_force(all_meshes, k):
    name, verts, faces, _ = all_meshes[k]
    rng = np.random.default_rng(k)
    lo, hi = verts.min(0), verts.max(0)
    queries = np.concatenate([
        near_surface_points(verts, faces, 150, 0.003, rng),
        rng.uniform(lo - 0.02, hi + 0.02, (50, 3)).astype(np.float32),
        verts[rng.integers(0, len(verts), 10)],  # exactly on corners
    ])
    index = MeshIndex(verts, faces)
    got = index.closest_points(queries)
    want = brute_distance(verts, faces, queries)
    err = np.abs(got.distances - want)
    assert err.max() <= TOL, f"{name}: max error {err.max():.2e} m"
    # The reported point is on the reported triangle, at the reported distance.
    tri = verts[faces[got.triangles]].astype(np.float64)
    rebuilt = np.einsum("nk,nkj->nj", got.barycentrics.astype(np.float64), tri)
    assert np.abs(rebuilt - got.points).max() < 1e-6
    assert np.abs(np.linalg.norm(got.points - queries.astype(np.float64), axis=1) - got.distances).max() < 1e-6
    assert np.all(got.barycentrics >= -1e-6) and np.allclose(got.barycentrics.sum(1), 1, atol=1e-6)
    # Signed distance: the same magnitude, negative exactly where the brute winding number > 1/2.
    sd = index.signed_distances(queries)
    assert np.abs(np.abs(sd) - want).max() <= TOL
    inside = brute_winding(verts, faces, queries) > 0.5
    clear = want > 1e-6
    assert np.array_equal((sd < 0)[clear], inside[clear]), name


def test_max_distance_culls_far_points():
    verts, faces = icosphere(2, 1.0)
    index = MeshIndex(verts, faces)
    got = index.closest_points(np.array([[0, 0, 1.5], [0, 0, 1.0001], [0, 0, 0]], np.float32), max_distance=0.01)
    assert list(got.triangles[[0, 2]]) == [-1, -1] and got.triangles[1] >= 0
    assert np.isinf(got.distances[[0, 2]]).all() and np.isnan(got.points[0]).all()
    sd = index.signed_distances(np.array([[0, 0, 0], [0, 0, 2]], np.float32), max_distance=0.1)
    assert sd[0] == -np.inf and sd[1] == np.inf


# ----------------------------------------------------------------------------- winding numbers


def test_winding_number_is_one_inside_and_zero_outside_closed_meshes(all_meshes):
    rng = np.random.default_rng(1)
    for name, verts, faces, _ in all_meshes:
        index = MeshIndex(verts, faces)
        assert index.is_closed, name
        q = near_surface_points(verts, faces, 200, 0.004, rng)
        w = index.winding_numbers(q)
        ref = brute_winding(verts, faces, q)
        # Brute force is fractional only within rounding of the surface; the library is exact.
        assert np.abs(ref - np.round(ref)).max() < 1e-4, name
        assert np.array_equal(w, np.round(ref).astype(np.float32)), name
        assert set(np.unique(w)) <= {0.0, 1.0}, name


def test_winding_number_of_open_meshes_is_the_generalized_one(data_dir):
    verts, faces = icosphere(3, 1.0)
    upper = faces[(verts[faces][:, :, 2] >= -1e-6).all(1)]
    v2, f2 = load_mesh(data_dir / "meshes" / "ycb_006_mustard_bottle.obj")
    holed = f2[np.arange(len(f2)) % 7 != 0]  # every seventh triangle removed
    rng = np.random.default_rng(2)
    for v, f, scale in ((verts, upper, 1.0), (v2, holed, 0.1)):
        index = MeshIndex(v, f)
        assert not index.is_closed
        q = rng.uniform(v.min(0) - 0.3 * scale, v.max(0) + 0.3 * scale, (150, 3)).astype(np.float32)
        w = index.winding_numbers(q)
        assert np.isfinite(w).all()
        assert np.abs(w - brute_winding(v, f, q)).max() < 1e-5
    # Half a sphere seen from its centre covers half the view.
    assert abs(MeshIndex(verts, upper).winding_numbers(np.zeros((1, 3), np.float32))[0] - 0.5) < 0.02


# ----------------------------------------------------------------------------- triangle intersection


def pair_set(a_verts, a_faces, b_verts, b_faces):
    return {tuple(p) for p in MeshIndex(a_verts, a_faces).intersecting_triangle_pairs(MeshIndex(b_verts, b_faces))}


UNIT = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
ONE = np.array([[0, 1, 2]])


@pytest.mark.parametrize("other, meets", [
    ([[0.2, 0.2, -1], [0.2, 0.2, 1], [0.3, -1, 0]], True),        # crossing
    ([[0.2, 0.2, 0.1], [0.2, 0.2, 1], [0.3, -1, 0.5]], False),    # above
    ([[0.8, 0.8, -1], [0.8, 0.8, 1], [2, 2, 0]], False),          # through the plane, beside it
    ([[0.5, 0, 0], [0.5, -1, 1], [0.5, -1, -1]], True),           # touching an edge with a corner
    ([[0, 0, 0], [1, 0, 0], [0, 0, 1]], True),                    # sharing an edge
    ([[0.4, 0.4, 0], [1.4, 0.4, 0], [0.4, 1.4, 0]], True),        # coplanar, overlapping
    ([[0.6, 0.6, 0], [1.6, 0.6, 0], [0.6, 1.6, 0]], False),       # coplanar, apart
    ([[1, 0, 0], [2, 0, 0], [1, 1, 0]], True),                    # coplanar, touching corners
    ([[0.1, 0.1, 0], [0.2, 0.1, 0], [0.1, 0.2, 0]], True),        # coplanar, inside
    ([[0, 0, 0], [0.5, 0.5, 0.5], [1, 1, 1]], False),             # degenerate: intersects nothing
])
def test_triangle_pairs_analytic(other, meets):
    other = np.array(other, np.float32)
    assert pair_set(UNIT, ONE, other, ONE) == ({(0, 0)} if meets else set())
    assert pair_set(other, ONE, UNIT, ONE) == ({(0, 0)} if meets else set())


def pierces(tri, p, q):
    """Closed segment pq meets triangle tri (Moller-Trumbore; general position only)."""
    e1, e2, d = tri[1] - tri[0], tri[2] - tri[0], q - p
    h = np.cross(d, e2)
    det = e1 @ h
    if det == 0:
        return False
    s = p - tri[0]
    u, qq = s @ h / det, np.cross(s, e1)
    v, t = d @ qq / det, e2 @ qq / det
    return u >= 0 and v >= 0 and u + v <= 1 and 0 <= t <= 1


def brute_pairs(va, fa, vb, fb):
    """All pairs: two triangles in general position meet iff an edge of one pierces the other."""
    out = set()
    A, B = va[fa].astype(np.float64), vb[fb].astype(np.float64)
    for i, s in enumerate(A):
        for j, t in enumerate(B):
            if (s.min(0) > t.max(0)).any() or (t.min(0) > s.max(0)).any():
                continue
            if any(pierces(t, s[k], s[(k + 1) % 3]) or pierces(s, t[k], t[(k + 1) % 3]) for k in range(3)):
                out.add((i, j))
    return out


def test_triangle_pairs_match_brute_force_on_small_meshes():
    rng = np.random.default_rng(5)
    va, fa = icosphere(2, 0.05, (0, 0, 0))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # a random rotation keeps positions general
    vb, fb = icosphere(1, 0.03, (0.06, 0.01, 0.005))
    vb = ((vb - vb.mean(0)) @ q.T + vb.mean(0)).astype(np.float32)
    want = brute_pairs(va, fa, vb, fb)
    assert len(want) > 20
    assert pair_set(va, fa, vb, fb) == want
    far = vb + np.float32(1.0)
    assert pair_set(va, fa, far, fb) == set()


# ----------------------------------------------------------------------------- bad input


def test_bad_input_has_defined_results():
    empty = MeshIndex(np.zeros((0, 3), np.float32), np.zeros((0, 3), int))
    q = np.array([[0, 0, 0], [np.nan, 0, 0]], np.float32)
    got = empty.closest_points(q)
    assert (got.triangles == -1).all() and np.isinf(got.distances).all()
    assert (empty.winding_numbers(q) == 0).all() and np.isinf(empty.signed_distances(q)).all()
    assert empty.bounds is None and empty.intersecting_triangle_pairs(empty).shape == (0, 2)

    verts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [np.nan, 0, 0]], np.float32)
    index = MeshIndex(verts, [[0, 1, 2], [0, 1, 3], [0, 1, 9]])  # degenerate, NaN corner, bad index
    assert (index.num_triangles, index.dropped_triangles) == (1, 2)
    got = index.closest_points(np.array([[1.5, 1, 0], [np.nan, 0, 0]], np.float32))
    assert abs(got.distances[0] - 1) < 1e-7 and got.triangles[1] == -1
    assert index.winding_numbers(np.array([[1.5, 1, 0]], np.float32))[0] == 0
    for w in (index.winding_numbers(q), index.signed_distances(q), got.distances):
        assert not np.isnan(w).any()

    with pytest.raises(ValueError, match="non-negative"):
        MeshIndex(verts, [[0, 1, -1]])
    with pytest.raises(ValueError, match=r"shape \(F, 3\)"):
        MeshIndex(verts, [0, 1, 2])
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        index.closest_points(np.zeros((4, 2), np.float32))


def test_within_box_indexes_only_the_part_near_the_box():
    verts, faces = icosphere(3, 1.0)
    part = MeshIndex(verts, faces, within=((0.5, -2, -2), (2, 2, 2)))
    full = MeshIndex(verts, faces)
    tri_lo = verts[faces].min(1)[:, 0]
    tri_hi = verts[faces].max(1)[:, 0]
    assert part.num_triangles == int(np.sum(tri_hi >= 0.5)) and tri_lo.max() >= 0.5
    q = np.array([[1.2, 0.1, 0.05], [0.9, -0.2, 0.3]], np.float32)
    assert np.array_equal(part.closest_points(q).triangles, full.closest_points(q).triangles)
