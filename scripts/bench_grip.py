#!/usr/bin/env python3
"""GRIP benchmark (run by hand; issue 12): end-to-end frames per second of the pipeline
(sensors + CNet + posed hands + proximity + RNet) on the CPU, against the thesis' 0.022 s per
frame (45 frames/s) on a V100 GPU; target ≥ 150 frames/s on 2 cores. The networks carry random
weights in the official checkpoint format (the licensed ones cannot be shipped; the cost of a
forward pass does not depend on the values). The take is the SMPL-X-format test body's synthetic
pick-and-carry at 30 fps. The machine is shared and noisy, so a plain numpy matrix product of
CNet's size is timed in the same run as the baseline.

    .venv/bin/python scripts/bench_grip.py [--repeat 3] [--frames 300]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "tests"))

import grip_reference as ref  # noqa: E402
import hoikit  # noqa: E402
import torch_format as tf  # noqa: E402
from grip_fixtures import write_assets_folder  # noqa: E402
from hoikit import contact, grip, synthetic  # noqa: E402
from hoikit.testbody import write_test_body  # noqa: E402

TARGET_FPS = 150.0
THESIS_V100_S = 0.022


def matmul_seconds(rows: int, repeat: int) -> float:
    """numpy (OpenBLAS) time of CNet's and RNet's Linear layers for ``rows`` frames, weights as
    the official state dicts shape them: the same-run baseline."""
    rng = np.random.default_rng(0)
    layers = []
    for kind in ("grip_cnet", "grip_rnet"):
        for key, shape in ref.spec(kind):
            if key.endswith(".weight") and len(shape) == 2:
                after = kind == "grip_cnet" and key.split(".")[0] in ("dec", "dec_rb3", "dec_rb4", "dec_pose", "dec_dist")
                layers.append((rng.standard_normal(shape[::-1]).astype(np.float32), rows * (2 if after else 1)))
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        for w, n in layers:
            np.ones((n, w.shape[0]), np.float32) @ w
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs (the best is kept)")
    parser.add_argument("--frames", type=int, default=300, help="take length at 30 fps")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = hoikit.load_model(write_test_body(tmp / "SMPLX_FULL.npz", size="full"))
        assets = grip.load_assets(write_assets_folder(tmp / "ck", model, tf.write_safetensors), verify_md5=False)
        t = synthetic.pick_and_carry(model, fps=30.0, carry_s=max(0.5, args.frames / 30.0 - 3.0))
        t["model"] = str(tmp / "SMPLX_FULL.npz")
        take = contact.read_take(contact.write_take(tmp / "take.npz", **t))
        best = None
        for _ in range(args.repeat):
            _, report = grip.generate_take(take, assets)
            if best is None or report["seconds"] < best["seconds"]:
                best = report
    frames = best["grip_frames"]
    base = matmul_seconds(frames, args.repeat)
    fps = frames / best["seconds"]
    print(f"GRIP on the CPU: {frames} frames at 30 fps in {best['seconds']:.3f} s = {fps:.0f} frames/s "
          f"({1e3 * best['seconds'] / frames:.2f} ms per frame)")
    for name, s in best["stages_seconds"].items():
        print(f"  {name:10} {s:7.3f} s  {1e3 * s / frames:6.2f} ms/frame")
    print(f"thesis, V100 GPU: {THESIS_V100_S * 1e3:.0f} ms per frame = {1 / THESIS_V100_S:.0f} frames/s; "
          f"here {fps * THESIS_V100_S:.1f}× that")
    print(f"baseline (same run): numpy (OpenBLAS) doing CNet's and RNet's Linear layers {base:.3f} s; "
          f"the networks here {(best['stages_seconds']['cnet'] + best['stages_seconds']['rnet']) / base:.2f}× that, "
          f"the whole pipeline {best['seconds'] / base:.2f}×")
    print(f"target >= {TARGET_FPS:.0f} frames/s: {'met' if fps >= TARGET_FPS else 'NOT met'}")


if __name__ == "__main__":
    main()
