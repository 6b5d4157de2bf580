#!/usr/bin/env python
"""Benchmark the batched Rust forward pass against a float32 numpy smplx-style implementation.

Run by hand (not by CI):  .venv/bin/python scripts/bench_lbs.py [--threads 2] [--model FILE]
Without --model it writes the full-size synthetic SMPL-X body (10,475 vertices, 486 correctives).
Targets: >= 3,000 frames/s batched on 2 cores and >= 8x the numpy implementation.
HOIKIT_LBS_KERNEL=f32 measures the plain f32 corrective kernel instead of AMX bf16x3 (=sgemm the
portable one).
Run after scripts/setup.sh (its build is optimised; the release wheel adds thin LTO).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

TARGET_FPS = 3000.0
TARGET_RATIO = 8.0


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, help="an SMPL-X .npz (default: the synthetic full body)")
    p.add_argument("--layout", default="v1.0", choices=["v1.0", "v1.1"], help="synthetic layout")
    p.add_argument("--threads", type=int, help="threads for Rust (rayon) and numpy's BLAS")
    p.add_argument("--batches", default="1,16,64,256", help="comma-separated batch sizes")
    p.add_argument("--seconds", type=float, default=2.0, help="time per measurement (best run kept)")
    return p.parse_args()


def set_threads(threads):
    """Must run before numpy / hoikit start their thread pools."""
    if threads:
        for var in ("RAYON_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                    "MKL_NUM_THREADS"):
            os.environ[var] = str(threads)


def thread_report():
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    rayon = os.environ.get("RAYON_NUM_THREADS", f"default = {cores} cores")
    blas = os.environ.get("OPENBLAS_NUM_THREADS", "default")
    load = " ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return (f"usable cores {cores}; Rust (rayon) threads: {rayon}; numpy BLAS threads: {blas}; "
            f"load average {load} (other work on the machine skews timings)")


# ------------------------------------------------------------------------- numpy implementation


class NumpySmplx:
    """What smplx's lbs() does in torch, written with numpy float32 arrays."""

    def __init__(self, path, np):
        self.np = np
        with np.load(path, allow_pickle=False) as d:
            f32 = lambda k: np.ascontiguousarray(d[k], dtype=np.float32)  # noqa: E731
            self.v_template = f32("v_template")
            dirs = f32("shapedirs")
            self.num_betas = 300 if dirs.shape[2] == 400 else dirs.shape[2] // 2
            v3 = self.v_template.size
            self.shapedirs = np.ascontiguousarray(dirs[:, :, : self.num_betas].reshape(v3, -1).T)
            self.posedirs = np.ascontiguousarray(f32("posedirs").reshape(v3, -1).T)  # (P, V*3)
            self.j_regressor = f32("J_regressor")
            self.weights = f32("weights")
            self.parents = d["kintree_table"][0].astype(np.int64)
        self.parents[0] = -1

    def rodrigues(self, aa):
        np = self.np
        angle = np.linalg.norm(aa + np.float32(1e-8), axis=-1, keepdims=True)
        k = aa / angle
        x, y, z = k[..., 0], k[..., 1], k[..., 2]
        zero = np.zeros_like(x)
        K = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(aa.shape[:-1] + (3, 3))
        s, c = np.sin(angle)[..., None], np.cos(angle)[..., None]
        return np.eye(3, dtype=np.float32) + s * K + (1 - c) * (K @ K)

    def forward(self, aa, betas):
        """aa (N,J,3); betas (S,) shared or (N,S) per frame -> vertices (N,V,3)."""
        np = self.np
        n, nj = aa.shape[:2]
        v_shaped = self.v_template + (np.atleast_2d(betas) @ self.shapedirs[: betas.shape[-1]]
                                      ).reshape(-1, *self.v_template.shape)
        joints = np.matmul(self.j_regressor, v_shaped)  # (N or 1, J, 3)
        R = self.rodrigues(aa)
        pose_feature = (R[:, 1:] - np.eye(3, dtype=np.float32)).reshape(n, -1)
        v_posed = v_shaped + (pose_feature @ self.posedirs).reshape(n, -1, 3)
        A = self._transforms(R, np.broadcast_to(joints, (n, nj, 3)))
        T = (self.weights @ A.reshape(n, nj, 16)).reshape(n, -1, 4, 4)
        return (T[..., :3, :3] @ v_posed[..., None])[..., 0] + T[..., :3, 3]

    def _transforms(self, R, joints):
        np = self.np
        n, nj = R.shape[:2]
        rel = joints.copy()
        rel[:, 1:] -= joints[:, self.parents[1:]]
        local = np.zeros((n, nj, 4, 4), np.float32)
        local[..., :3, :3], local[..., :3, 3], local[..., 3, 3] = R, rel, 1.0
        world = [local[:, 0]]
        for j in range(1, nj):  # the kinematic chain is a Python loop in smplx too
            world.append(world[self.parents[j]] @ local[:, j])
        G = np.stack(world, 1)
        A = G.copy()
        A[..., :3, 3] -= (G[..., :3, :3] @ joints[..., None])[..., 0]
        return A


# ------------------------------------------------------------------------- timing


def frames_per_second(fn, frames, seconds):
    fn()  # warm-up (first-touch allocations, thread pools)
    runs, start = 0, time.perf_counter()
    best = float("inf")
    while runs < 3 or time.perf_counter() - start < seconds:
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
        runs += 1
    return frames / best


def bench_case(model, ref, np, n, per_frame_betas, seconds):
    rng = np.random.default_rng(n)
    aa = rng.normal(0, 0.3, (n, model.num_joints, 3)).astype(np.float32)
    shape = (n, 10) if per_frame_betas else (10,)
    betas = rng.normal(0, 1, shape).astype(np.float32)
    rust, _ = model.forward(aa, betas=betas)
    err = float(np.abs(rust - ref.forward(aa, betas)).max())
    rust_fps = frames_per_second(lambda: model.forward(aa, betas=betas), n, seconds)
    numpy_fps = frames_per_second(lambda: ref.forward(aa, betas), n, seconds)
    return rust_fps, numpy_fps, err


def model_path(args, tmp):
    if args.model:
        return args.model
    from hoikit.testbody import write_test_body

    t0 = time.perf_counter()
    path = write_test_body(Path(tmp) / "SMPLX_BENCH.npz", size="full", layout=args.layout)
    print(f"wrote the full-size synthetic body ({args.layout}) in {time.perf_counter() - t0:.1f} s")
    return path


def main():
    args = parse_args()
    set_threads(args.threads)
    import numpy as np

    import hoikit

    with tempfile.TemporaryDirectory() as tmp:
        path = model_path(args, tmp)
        model = hoikit.load_model(path)
        ref = NumpySmplx(path, np)
    print(f"model: V={model.num_vertices} J={model.num_joints} "
          f"correctives={model.num_pose_correctives} shape dirs={model.num_betas}; "
          f"Rust corrective kernel: {model.lbs_kernel}")
    print(thread_report())
    print(f"{'case':<22}{'batch':>6}{'rust f/s':>12}{'numpy f/s':>12}{'ratio':>8}{'max err m':>11}")
    best_fps, worst_ratio = 0.0, float("inf")
    for per_frame in (False, True):
        for n in [int(b) for b in args.batches.split(",")]:
            rust, numpy_fps, err = bench_case(model, ref, np, n, per_frame, args.seconds)
            case = "per-frame betas" if per_frame else "pose only, fixed betas"
            print(f"{case:<22}{n:>6}{rust:>12.0f}{numpy_fps:>12.0f}{rust / numpy_fps:>8.1f}{err:>11.1e}")
            if n >= 64:
                best_fps, worst_ratio = max(best_fps, rust), min(worst_ratio, rust / numpy_fps)
    ok = best_fps >= TARGET_FPS and worst_ratio >= TARGET_RATIO
    print(f"batched (>= 64 frames): best {best_fps:.0f} frames/s (target {TARGET_FPS:.0f}), "
          f"lowest ratio {worst_ratio:.1f}x (target {TARGET_RATIO:.0f}x) -> "
          f"{'meets targets' if ok else 'BELOW TARGET'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
