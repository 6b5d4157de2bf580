#!/usr/bin/env python
"""Benchmark the per-frame spatial work of contact annotation against a numpy brute force.

Run by hand (not by CI):  .venv/bin/python scripts/bench_contact.py [--threads 2] [--frames 40]
A full-size synthetic body (10,475 vertices) holds the YCB mustard bottle (15,728 triangles) with
its right hand through the surface. Per frame, as contact annotation needs (thesis §2.4.5):
  1. an index of the body triangles near the object (its box grown by eps = 4.5 mm),
  2. closest object points of all body vertices, culled at eps,
  3. inside tests (winding numbers) of all body vertices,
  4. the intersecting (body, object) triangle pairs.
The numpy reference does the same work by brute force over all object triangles, with the same
bounding-box culling (without it numpy would take minutes per frame), on a few frames of the same
run. Target: <= 2 ms per frame on 2 cores. Both timings and their ratio are printed.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "tests" / "data" / "meshes" / "ycb_006_mustard_bottle.obj"
EPS = 0.0045
TARGET_MS = 2.0


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2, help="Rust (rayon) and numpy BLAS threads")
    p.add_argument("--frames", type=int, default=40, help="frames timed for hoikit")
    p.add_argument("--brute-frames", type=int, default=2, help="frames timed for the numpy reference")
    p.add_argument("--repeats", type=int, default=5, help="passes over the frames (best pass kept)")
    return p.parse_args()


def set_threads(threads):
    """Must run before numpy / hoikit start their thread pools."""
    for var in ("RAYON_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)


def scene(np, frames):
    """Posed body frames (N, V, 3), body faces, and the bottle placed through the right hand."""
    import hoikit
    from hoikit.mesh import load_mesh
    from hoikit.testbody import write_test_body

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "SMPLX_FULL.npz"
        write_test_body(path, size="full")
        body = hoikit.load_model(path)
    rng = np.random.default_rng(0)
    names = body.joint_names
    pose = np.zeros((frames, body.num_joints, 3), np.float32)
    hand = [i for i, n in enumerate(names) if n.startswith("right_") and n[6:].rstrip("123") in
            ("index", "middle", "ring", "pinky", "thumb")]
    pose[:, hand, 2] = rng.uniform(-0.4, 0.1, (frames, len(hand)))  # fingers curl a little differently
    verts, joints = body.forward(pose)
    ov, of = load_mesh(MUSTARD)
    centre = joints[0, names.index("right_middle1")] + np.array([0, -0.03, 0], np.float32)
    ov = (ov - (ov.min(0) + ov.max(0)) / 2 + centre).astype(np.float32)
    return verts, body.faces, ov, of


def hoikit_frame(obj, lo, hi, verts, faces):
    from hoikit.spatial import MeshIndex

    near = MeshIndex(verts, faces, within=(lo - EPS, hi + EPS))
    closest = obj.closest_points(verts, EPS)
    inside = obj.winding_numbers(verts) > 0.5
    pairs = near.intersecting_triangle_pairs(obj)
    return int((closest.triangles >= 0).sum()), int(inside.sum()), len(pairs)


# ------------------------------------------------------------------------- numpy brute force


class Brute:
    """The same queries over every object triangle, vectorised with numpy (f64)."""

    def __init__(self, np, ov, of):
        self.np = np
        self.tri = ov[of].astype(np.float64)
        self.lo, self.hi = ov.min(0), ov.max(0)

    def distances(self, points):
        np = self.np
        a, b, c = self.tri[:, 0], self.tri[:, 1], self.tri[:, 2]
        e0, e1 = b - a, c - a
        n = np.cross(e0, e1)
        d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
        den = d00 * d11 - d01 ** 2
        out = []
        for p in points:
            d = p - a
            d20, d21 = (d * e0).sum(1), (d * e1).sum(1)
            v, w = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
            plane = np.abs((d * n).sum(1)) / np.linalg.norm(n, axis=1)
            edge = np.full(len(a), np.inf)
            for P, Q in ((a, b), (b, c), (c, a)):
                e = Q - P
                s = np.clip(((p - P) * e).sum(1) / (e * e).sum(1), 0, 1)
                edge = np.minimum(edge, np.linalg.norm(p - P - s[:, None] * e, axis=1))
            out.append(np.where((v >= 0) & (w >= 0) & (v + w <= 1), plane, edge).min())
        return np.array(out)

    def winding(self, points):
        np = self.np
        out = []
        for p in points:
            a, b, c = (self.tri[:, k] - p for k in range(3))
            la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
            det = (a * np.cross(b, c)).sum(1)
            den = la * lb * lc + (a * b).sum(1) * lc + (a * c).sum(1) * lb + (b * c).sum(1) * la
            out.append(np.arctan2(det, den).sum() / (2 * np.pi))
        return np.array(out)

    def pairs(self, body_tri):
        """Triangle pairs with overlapping boxes whose edges pierce the other triangle."""
        np = self.np
        blo, bhi = body_tri.min(1), body_tri.max(1)
        olo, ohi = self.tri.min(1), self.tri.max(1)
        i, j = np.nonzero(np.all((blo[:, None] <= ohi[None]) & (olo[None] <= bhi[:, None]), axis=2))
        s, t = body_tri[i], self.tri[j]
        hit = np.zeros(len(i), bool)
        for k in range(3):
            hit |= self._pierce(t, s[:, k], s[:, (k + 1) % 3]) | self._pierce(s, t[:, k], t[:, (k + 1) % 3])
        return int(hit.sum())

    def _pierce(self, tri, p, q):
        np = self.np
        e1, e2, d = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], q - p
        h = np.cross(d, e2)
        det = (e1 * h).sum(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = p - tri[:, 0]
            u = (s * h).sum(1) / det
            qq = np.cross(s, e1)
            v, w = (d * qq).sum(1) / det, (e2 * qq).sum(1) / det
        return (u >= 0) & (v >= 0) & (u + v <= 1) & (w >= 0) & (w <= 1)

    def frame(self, verts, faces):
        np = self.np
        v = verts.astype(np.float64)
        near = np.all((v >= self.lo - EPS) & (v <= self.hi + EPS), axis=1)
        within = int((self.distances(v[near]) <= EPS).sum())
        boxed = np.all((v >= self.lo) & (v <= self.hi), axis=1)  # outside the box is outside
        inside = int((self.winding(v[boxed]) > 0.5).sum())
        tri = v[faces]
        close = np.all((tri.max(1) >= self.lo - EPS) & (tri.min(1) <= self.hi + EPS), axis=1)
        return within, inside, self.pairs(tri[close])


# ------------------------------------------------------------------------- main


def main():
    args = parse_args()
    set_threads(args.threads)
    import numpy as np
    from hoikit.spatial import MeshIndex

    verts, faces, ov, of = scene(np, args.frames)
    obj = MeshIndex(ov, of)
    lo, hi = obj.bounds
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"body {verts.shape[1]} vertices / {len(faces)} triangles, object {len(of)} triangles, "
          f"{args.frames} frames; threads {args.threads}; load average {load}")

    results = [hoikit_frame(obj, lo, hi, v, faces) for v in verts]  # warm-up and the answers
    walls, cpus = [], []
    for _ in range(args.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for v in verts:
            hoikit_frame(obj, lo, hi, v, faces)
        walls.append((time.perf_counter() - t0) / len(verts) * 1e3)
        cpus.append((time.process_time() - c0) / len(verts) * 1e3)
    ours_ms = min(walls)

    brute = Brute(np, ov, of)
    n = min(args.brute_frames, len(verts))
    t0 = time.perf_counter()
    reference = [brute.frame(v, faces) for v in verts[:n]]
    brute_ms = (time.perf_counter() - t0) / n * 1e3

    near, inside, pairs = np.array(results).mean(0)
    print(f"per frame: {near:.0f} body vertices within {EPS * 1e3} mm, {inside:.0f} inside, {pairs:.0f} "
          f"intersecting triangle pairs")
    for k, (r, b) in enumerate(zip(results, reference)):
        status = "same" if r == b else "DIFFERENT"
        print(f"  frame {k}: hoikit (near, inside, pairs) = {r}, numpy = {b}: {status}")
    print(f"hoikit: {ours_ms:.3f} ms per frame (best of {args.repeats} passes over {len(verts)} frames; "
          f"median {np.median(walls):.3f} ms; CPU time of all threads {min(cpus):.3f} ms)")
    print(f"numpy brute force: {brute_ms:.1f} ms per frame ({n} frames)")
    print(f"ratio: {brute_ms / ours_ms:.0f}x; target <= {TARGET_MS} ms per frame: "
          f"{'met' if ours_ms <= TARGET_MS else 'NOT met'}")
    return 0 if all(r == b for r, b in zip(results, reference)) else 1


if __name__ == "__main__":
    sys.exit(main())
