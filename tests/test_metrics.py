"""hoikit.metrics against closed forms and numpy reimplementations of the thesis' definitions."""
import math

import numpy as np
import pytest

from hoikit import metrics
from hoikit.spatial import MeshIndex
from test_spatial import box, brute_distance, brute_winding, icosphere


def lens_cm3(r, s, d):
    """Volume of the intersection of two balls of radii r and s whose centres are d apart."""
    return math.pi * (r + s - d) ** 2 * (d * d + 2 * d * s - 3 * s * s + 2 * d * r + 6 * s * r - 3 * r * r) / (12 * d) * 1e6


@pytest.fixture(scope="module")
def unit_sphere():
    return icosphere(5, 1.0)


def sphere(unit, radius, centre):
    v, f = unit
    return (v * np.float32(radius) + np.asarray(centre, np.float32)).astype(np.float32), f


@pytest.mark.parametrize("r, s, d", [(0.05, 0.05, 0.06), (0.05, 0.04, 0.08), (0.03, 0.05, 0.075), (0.05, 0.05, 0.095)])
def test_penetration_volume_of_two_spheres_is_the_lens(unit_sphere, r, s, d):
    direction = np.array([0.36, 0.48, 0.8])
    a, b = sphere(unit_sphere, r, (0, 0, 0)), sphere(unit_sphere, s, direction * d)
    want = lens_cm3(r, s, d)
    got = metrics.penetration_volume(a, b, voxel=0.001)
    assert abs(got / want - 1) < 0.02, f"{got:.4f} vs {want:.4f} cm³"
    assert metrics.penetration_volume(b, a, voxel=0.001) == pytest.approx(got, rel=0.01)


def test_penetration_volume_edge_cases(unit_sphere):
    a = sphere(unit_sphere, 0.05, (0, 0, 0))
    assert metrics.penetration_volume(a, sphere(unit_sphere, 0.05, (0.2, 0, 0))) == 0.0
    assert metrics.penetration_volume(a, (np.zeros((0, 3), np.float32), np.zeros((0, 3), int))) == 0.0
    cube = box((-0.05, -0.05, -0.05), (0.05, 0.05, 0.05))
    assert metrics.penetration_volume(cube, cube, voxel=0.01) == pytest.approx(1000.0, rel=1e-5)
    small = metrics.penetration_volume(cube, sphere(unit_sphere, 0.02, (0, 0, 0)), voxel=0.0005)
    assert small == pytest.approx(4 / 3 * math.pi * 0.02 ** 3 * 1e6, rel=0.01)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="voxel size"):
            metrics.penetration_volume(a, a, voxel=bad)
    with pytest.raises(ValueError, match="larger voxel"):
        metrics.penetration_volume(a, a, voxel=1e-6)


def reference_penetration(verts, faces, body):
    """§2.5.6 in numpy: depths of the vertices inside the mesh (brute winding number > 1/2)."""
    inside = brute_winding(verts, faces, body) > 0.5
    depth = brute_distance(verts, faces, body[inside])
    if not len(depth):
        return 0, 0.0, 0.0, 0.0
    return len(depth), depth.max(), depth.mean(), np.median(depth)


def test_penetration_depth_per_frame_matches_numpy():
    verts, faces = icosphere(3, 0.05)
    rng = np.random.default_rng(3)
    frames = rng.normal(scale=0.04, size=(3, 120, 3)).astype(np.float32)
    frames[2] += 0.5  # this frame is far from the object: nothing penetrates
    got = metrics.penetration((verts, faces), frames)
    for k in range(3):
        n, mx, mean, median = reference_penetration(verts, faces, frames[k])
        assert got["vertices"][k] == n
        np.testing.assert_allclose([got["max"][k], got["mean"][k], got["median"][k]], [mx, mean, median], atol=1e-7)
    assert got["vertices"][0] > 10 and got["vertices"][2] == 0 and got["max"][2] == 0
    one = metrics.penetration((verts, faces), frames[0])
    assert one["vertices"] == got["vertices"][0] and one["median"] == pytest.approx(float(got["median"][0]))
    assert metrics.penetration((verts, faces), np.zeros((0, 3), np.float32)) == {"vertices": 0, "max": 0.0, "mean": 0.0, "median": 0.0}
    assert len(metrics.penetration((verts, faces), np.zeros((4, 0, 3), np.float32))["max"]) == 4


def test_penetration_with_a_moving_object():
    verts, faces = icosphere(3, 0.05)
    angle = 0.7
    rot = np.array([[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0], [0, 0, 1]])
    rotations = np.stack([np.eye(3), rot]).astype(np.float32)
    translations = np.array([[0, 0, 0], [1.0, 2.0, 0.5]], np.float32)
    local = np.random.default_rng(4).normal(scale=0.04, size=(2, 80, 3))
    world = (np.einsum("fij,fvj->fvi", rotations, local) + translations[:, None]).astype(np.float32)
    got = metrics.penetration((verts, faces), world, rotations, translations)
    for k in range(2):
        n, mx, _, _ = reference_penetration(verts, faces, local[k].astype(np.float32))
        assert got["vertices"][k] == n and abs(got["max"][k] - mx) < 1e-6
    with pytest.raises(ValueError, match="both"):
        metrics.penetration((verts, faces), world, rotations)


def test_contact_ratio():
    gt = np.array([1, 1, 0, 1, 0, 1], bool)
    gen = np.array([1, 0, 1, 1, 0, 1], bool)
    assert metrics.contact_ratio(gt, gen) == pytest.approx(np.sum(gt & gen) / np.sum(gt))
    assert metrics.contact_ratio(np.zeros(4, bool), np.ones(4, bool)) is None
    with pytest.raises(ValueError, match="frames"):
        metrics.contact_ratio(gt, gen[:5])


def reference_foot_sliding(frames, threshold, up=1):
    """§4.5.2 in numpy: frame t slides when its lowest vertex moves > threshold by frame t + 1."""
    t = np.arange(len(frames) - 1)
    lowest = np.argmin(frames[:-1, :, up], axis=1)
    moved = np.linalg.norm(frames[t + 1, lowest].astype(np.float64) - frames[t, lowest], axis=1)
    return int(np.sum(moved > threshold)), len(moved)


def test_foot_sliding_matches_numpy_and_chunks():
    rng = np.random.default_rng(6)
    base = rng.uniform(0, 1, (30, 3))
    steps = rng.normal(size=(40, 30, 3)) * rng.choice([0.002, 0.03], (40, 1, 1))
    frames = (base + np.cumsum(steps, axis=0)).astype(np.float32)
    sliding, judged = reference_foot_sliding(frames, 0.01)
    assert 5 < sliding < judged - 5 and judged == 39
    got = metrics.foot_sliding(frames)
    assert (got["sliding_frames"], got["frames"]) == (sliding, judged)
    assert got["share"] == pytest.approx(sliding / judged)
    fs = metrics.FootSliding()
    for chunk in np.array_split(frames, 7):
        fs.push(chunk)
    assert fs.result() == got
    assert metrics.foot_sliding(frames[:1])["share"] is None
    with pytest.raises(ValueError):
        metrics.FootSliding(threshold=float("nan"))


def reference_cc(obj, gt, gen):
    distances, grasp = [], 0
    for t, g in zip(gt, gen):
        if not t.any():
            continue
        grasp += 1
        if not g.any():
            continue
        d = np.linalg.norm(obj[g][:, None] - obj[t][None], axis=2)
        distances.append((d.min(1).mean() + d.min(0).mean()) / 2)
    return np.mean(distances), grasp, grasp - len(distances)


def test_contact_consistency_matches_numpy():
    rng = np.random.default_rng(7)
    obj = rng.uniform(-0.05, 0.05, (60, 3)).astype(np.float32)
    gt = rng.uniform(size=(12, 60)) < 0.2
    gen = rng.uniform(size=(12, 60)) < 0.2
    gt[3] = False
    gen[5] = False
    cc, grasp, without = reference_cc(obj, gt, gen)
    got = metrics.contact_consistency(obj, gt, gen)
    assert (got["grasp_frames"], got["frames_without_contact"]) == (grasp, without) == (11, 1)
    assert got["cc"] == pytest.approx(cc, rel=1e-6)
    assert metrics.contact_consistency(obj, gt, gt)["cc"] == 0.0
    with pytest.raises(ValueError, match="masks"):
        metrics.contact_consistency(obj, gt[:, :59], gen[:, :59])


def test_mpjpe_and_mpvpe():
    rng = np.random.default_rng(8)
    a, b = rng.normal(size=(2, 5, 55, 3)).astype(np.float32)
    want = np.linalg.norm(a.astype(np.float64) - b, axis=-1).mean()
    assert metrics.mpjpe(a, b) == pytest.approx(want, rel=1e-6)
    assert metrics.mpvpe(a[0], b[0]) == pytest.approx(np.linalg.norm(a[0].astype(np.float64) - b[0], axis=-1).mean(), rel=1e-6)
    with pytest.raises(ValueError, match="shape"):
        metrics.mpjpe(a, b[:, :54])
