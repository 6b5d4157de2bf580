#!/usr/bin/env python3
"""GOAL benchmark (run by hand; issue 13): one full motion (GNet, the grasp optimisation, MNet's
roll-out with the approach optimisation near the goal) on the CPU, against the issue's 3 s.

The networks are the official layout with scripted heads (tests/grip_fixtures.py: GNet decodes
the rest pose 0.9 m ahead, MNet walks 2 cm a frame towards it), so the roll-out reaches the goal
as a real one does, with the approach optimisation running; the cost of a network does not
depend on its values. The SMPL-X-format test body. Baseline in the same run: one numpy matrix
product of MNet's first layer size.

    .venv/bin/python scripts/bench_goal.py [--repeat 3]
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

import hoikit  # noqa: E402
import torch_format as tf  # noqa: E402
from grip_fixtures import rest_right_hand, scripted_goal_states, write_goal_folder  # noqa: E402
from hoikit import goal  # noqa: E402
from hoikit.testbody import write_test_body  # noqa: E402

TARGET_S = 3.0
BOX = np.array([[x, y, z] for x in (-0.04, 0.04) for y in (-0.06, 0.06) for z in (-0.04, 0.04)])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs (the best is kept)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = hoikit.load_model(write_test_body(tmp / "SMPLX.npz", size="full"))
        obj = rest_right_hand(model) + [0.0, 0.0, 0.9]  # the rest pose's right hand, 0.9 m ahead
        states = scripted_goal_states(np.array([0.0, 0.0, 0.9]) - [obj[0], 0.0, obj[2]])
        assets = goal.load_assets(write_goal_folder(tmp / "goal", model, tf.write_safetensors, states), verify_md5=False)
        runs = []
        for k in range(args.repeat):
            t = time.perf_counter()
            r = goal.generate(model, np.zeros((1, 55, 3)), np.zeros((1, 3)), None, BOX, np.eye(3), obj, assets, seed=k)[0]
            runs.append((time.perf_counter() - t, r))
    total, r = min(runs, key=lambda x: x[0])
    w = np.random.default_rng(0).standard_normal((7543, 256)).astype(np.float32)
    t = time.perf_counter()
    for _ in range(10):
        np.ones((1, 7543), np.float32) @ w
    base = (time.perf_counter() - t) / 10
    s = r["seconds"]
    print(f"GOAL, one motion of {len(r['aa'])} frames at 30 fps ({r['ended']}): {total:.2f} s; target <= "
          f"{TARGET_S:.0f} s: {'met' if total <= TARGET_S else 'NOT met'}")
    print("  " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in s.items()))
    print(f"baseline (same run): numpy 1×7543 @ 7543×256 {base * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
