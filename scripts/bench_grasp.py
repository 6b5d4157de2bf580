#!/usr/bin/env python3
"""Auto-grasp benchmark (run by hand): seconds per grasp on the shipped YCB meshes and the tea cup,
5 approaches each (the acceptance set of tests/test_grasp.py), against the issue 11 target of
≤ 0.2 s per grasp, with the candidates judged in the physics check (the default) and without
(the first that grips is taken), and how many of each are stable; and a hand the user placed
closed once (the Blender operator's path, no placement search). The machine is shared and
noisy, so the open body's forward pass (a full posed mesh, the unit of work a grasp repeats on
its hand) is timed in the same run and each grasp is also given in forward passes.

    .venv/bin/python scripts/bench_grasp.py [--repeat 3]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

import hoikit  # noqa: E402
from hoikit import grasp, mesh  # noqa: E402

MESHES = REPO / "tests" / "data" / "meshes"
OBJECTS = [("ycb_006_mustard_bottle.obj", None), ("ycb_011_banana.obj", None), ("ycb_035_power_drill.obj", None),
           ("ycb_037_scissors.obj", None), ("tea_set_polyhaven/tea_set_01_1k.gltf", "cup_small_01")]
APPROACHES = [(0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, -1, 0), (0.7, 0, -0.7)]
TARGET_S = 0.2


def forward_seconds(model, repeat: int) -> float:
    pose = np.zeros((1, model.num_joints, 3), np.float32)
    model.forward(pose)
    started = time.perf_counter()
    for _ in range(repeat * 20):
        model.forward(pose)
    return (time.perf_counter() - started) / (repeat * 20)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs of the whole set (the best is kept per grasp)")
    parser.add_argument("--kind", choices=("auto", "power", "pinch"), default="auto", help="grasp kind (hoikit.grasp.auto_grasp)")
    args = parser.parse_args(argv)
    model = hoikit.open_body()
    base = forward_seconds(model, args.repeat)
    meshes = []
    for name, node in OBJECTS:
        v, f = mesh.load_mesh(MESHES / name, node)
        meshes.append((name + (':' + node if node else ''), v - (v.min(axis=0) + v.max(axis=0)) / 2, f))
    print(f"open body forward pass (same run): {base * 1e3:.2f} ms")
    for physics in (True, False):
        times, held, stable = [], 0, 0
        for name, v, f in meshes:
            row = []
            for approach in APPROACHES:
                runs = [grasp.auto_grasp(model, v, f, approach=approach, physics=physics, kind=args.kind)
                        for _ in range(args.repeat)]
                g = runs[-1]
                r = grasp.report(model, g, v, f)
                held, stable = held + g.holds(), stable + bool(r["stable"])
                times.append(min(x.seconds for x in runs))
                row.append(f"{times[-1]:.3f}{'S' if r['stable'] else ' '}")
            print(f"{name:45s} s per grasp (S: stable): {'  '.join(row)}")
        t = np.array(times)
        print(f"auto-grasp, candidates {'judged in the physics check' if physics else 'taken once they grip'}: "
              f"{times_line(t, base)}; {held} of {len(t)} hold, {stable} stable")
    placed_hand(model, meshes, args.repeat, base)


def placed_hand(model, meshes, repeat, base):
    """A hand the user placed (the Blender operator's path: a given pose, one closing, no search):
    the first placement of each approach, closed."""
    times, held = [], 0
    for _, v, f in meshes:
        for approach in APPROACHES:
            pose, transl = grasp.place_hand(model, v, f, approach)
            best = np.inf
            for _ in range(repeat):  # the whole call: the object's index is built each time, as in Blender
                started = time.perf_counter()
                g = grasp.auto_grasp(model, v, f, pose=pose, transl=transl)
                best = min(best, time.perf_counter() - started)
            times.append(best)
            held += g.holds()
    print(f"auto-grasp of a placed hand (one closing): {times_line(np.array(times), base)}; {held} of {len(times)} hold")


def times_line(t: np.ndarray, base: float) -> str:
    return (f"median {np.median(t):.3f} s ({np.median(t) / base:.0f} forward passes), p90 {np.percentile(t, 90):.3f} s, "
            f"max {t.max():.3f} s; target <= {TARGET_S} s: {np.mean(t <= TARGET_S) * 100:.0f} % of grasps")


if __name__ == "__main__":
    main()
