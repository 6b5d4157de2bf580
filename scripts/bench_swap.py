#!/usr/bin/env python3
"""Prop-swap benchmark (run by hand): frames per second of the re-solve of both hands on the
synthetic pick-and-carry take swapped onto the YCB mustard bottle (15 728 triangles), against
issue 11's target of ≥ 60 frames/s on 2 cores. The synthetic take carries the box in one hand, so
the same take is built once per hand (right, then left) and both hands' solve times are added
per frame. The machine is shared and noisy, so the
open body's forward pass is timed in the same run and the re-solve is also given in forward
passes per frame.

    .venv/bin/python scripts/bench_swap.py [--repeat 2] [--grip-search]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

sys.path.insert(0, str(REPO / "scripts"))

import hoikit  # noqa: E402
from bench_grasp import forward_seconds  # noqa: E402
from hoikit import contact, mesh, swap, synthetic  # noqa: E402

TARGET_FPS = 60.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2, help="runs (the best is kept)")
    parser.add_argument("--grip-search", action="store_true", help="also time one swap with the grip search (physics)")
    args = parser.parse_args(argv)
    model = hoikit.open_body()
    base = forward_seconds(model, args.repeat)
    v, f = mesh.load_mesh(REPO / "tests" / "data" / "meshes" / "ycb_006_mustard_bottle.obj")
    seconds, frames, whole = 0.0, 0, 0.0
    with tempfile.TemporaryDirectory() as d:
        for side in ("right", "left"):
            take = contact.write_take(os.path.join(d, f"carry_{side}.npz"), **synthetic.pick_and_carry(model, side=side))
            runs = [swap.swap(take, v, f, align_how="principal", physics=False).report for _ in range(args.repeat)]
            best = max(runs, key=lambda r: r["solve_frames_per_second"])
            seconds += best["solve_seconds"]
            frames = best["solve_frames"]
            whole += best["seconds"]
            print(f"{side} hand: {best['solve_frames']} frames re-solved at {best['solve_frames_per_second']:.1f} frames/s")
            if args.grip_search:  # the physics check judges one frame: the search's own cost shows
                r = swap.swap(take, v, f, align_how="principal", physics_every=10_000).report
                grips = ", ".join(f"{g['press_mm']:g}/{g['clean_mm']:g} mm" for g in r["grips"])
                print(f"  with the grip search: grip {grips}, re-solves {r['solve_seconds']:.2f} s, "
                      f"physics {r['grip_search_physics_seconds']:.2f} s")
    fps = frames / seconds
    print(f"prop: mustard bottle, {len(f)} triangles; {os.cpu_count()} cores")
    print(f"open body forward pass (same run): {base * 1e3:.2f} ms")
    print(f"re-solve, both hands: {fps:.1f} frames/s = {1.0 / fps / base:.1f} forward passes per frame "
          f"(target ≥ {TARGET_FPS:.0f} frames/s: {'met' if fps >= TARGET_FPS else 'NOT met'}, ratio {fps / TARGET_FPS:.2f})")
    print(f"whole swaps incl. transfer and report: {whole:.2f} s for both takes")


if __name__ == "__main__":
    main()
