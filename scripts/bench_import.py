#!/usr/bin/env python3
"""Benchmark: AMASS import of a long SMPL-X sequence vs per-frame `keyframe_insert` (run by hand).

    .venv/bin/python scripts/bench_import.py [--frames 10000] [--baseline-frames 500]

Writes an AMASS-format .npz (poses N×165, 55 joints, 120 Hz), imports it headless with
`hoikit.import_amass` onto the open body (the body build is part of the time), then keys the first
`--baseline-frames` frames of the same poses the way the SMPL-X add-ons do (a `keyframe_insert`
per bone per frame, blender-notes §1.1) on a second body, in the same run. The baseline is
extrapolated linearly to the full length, which flatters it: `keyframe_insert` is super-linear.
"""
import argparse
import tempfile
import time
from pathlib import Path

import bpy
import numpy as np

from source_addon import enable_source_addon

REPO = Path(__file__).resolve().parents[1]
ADDON = "hoikit_bench_addon"  # the add-on from the source tree, under a name of its own
RATE = 120.0
TARGET_SECONDS = 2.0


def write_sequence(path, frames):
    """Smooth random motion: a sinusoid per joint axis, walking forward."""
    rng = np.random.default_rng(0)
    t = np.arange(frames)[:, None] / RATE
    poses = 0.4 * np.sin(rng.uniform(1, 8, 165) * t + rng.uniform(0, 6, 165))
    trans = np.concatenate([0.5 * t, 0.05 * np.sin(3 * t), 0.9 + 0.02 * np.cos(5 * t)], axis=1)
    np.savez(path, poses=poses, trans=trans, betas=np.zeros(16), gender="neutral",
             mocap_framerate=RATE, surface_model_type="smplx")
    return poses.reshape(frames, 55, 3).astype(np.float32), trans.astype(np.float32)


def time_import(path):
    bpy.ops.wm.read_homefile(use_empty=True)
    start = time.perf_counter()
    bpy.ops.hoikit.import_amass(filepath=str(path))
    return time.perf_counter() - start


def time_keyframe_insert(poses, trans):
    """The add-ons' way: set each bone, `keyframe_insert` it, frame by frame."""
    import hoikit.rotations

    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.hoikit.add_body()
    armature = bpy.context.active_object
    names = [bone.name for bone in armature.pose.bones]
    bones = [armature.pose.bones[name] for name in names]
    quaternions = hoikit.rotations.aa_to_quat(poses).tolist()
    start = time.perf_counter()
    for f, (frame_quaternions, location) in enumerate(zip(quaternions, trans.tolist())):
        for bone, quaternion in zip(bones, frame_quaternions):
            bone.rotation_quaternion = quaternion
            bone.keyframe_insert("rotation_quaternion", frame=f + 1)
        bones[0].location = location
        bones[0].keyframe_insert("location", frame=f + 1)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10_000)
    parser.add_argument("--baseline-frames", type=int, default=500)
    args = parser.parse_args()
    enable_source_addon(ADDON, "bench")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long_smplx.npz"
        poses, trans = write_sequence(path, args.frames)
        ours = time_import(path)
        baseline = time_keyframe_insert(poses[:args.baseline_frames], trans[:args.baseline_frames])
    extrapolated = baseline * args.frames / args.baseline_frames
    print(f"hoikit.import_amass, {args.frames} frames × 55 bones (open body built too): {ours:.2f} s"
          f" ({'within' if ours <= TARGET_SECONDS else 'OVER'} the {TARGET_SECONDS:g} s target)")
    print(f"keyframe_insert per bone per frame, first {args.baseline_frames} frames: {baseline:.2f} s")
    print(f"  linearly extrapolated to {args.frames} frames: {extrapolated:.1f} s "
          "(a lower bound: keyframe_insert is super-linear in the key count)")
    print(f"ratio (extrapolated baseline / hoikit): {extrapolated / ours:.0f}×")


if __name__ == "__main__":
    main()
