#!/usr/bin/env python3
"""GrabNet benchmark (run by hand; issue 13): the time of one grasp (object preparation, BPS,
CoarseNet, three RefineNet steps with the MANO hand posed in between) on the CPU, against the
issue's 20 ms. The networks are the official layout with scripted heads (tests/grip_fixtures.py):
the hand sits on the object as a real grasp does. With random heads it lands metres away and each
of its distance queries costs ~10× more (a kd-tree search far from the points), which no real
grasp pays; the networks' own cost does not depend on the values. The test MANO hand, a stand-in
basis, the YCB mustard bottle. A numpy matrix product of CoarseNet's decoder size is timed in the
same run as the baseline.

    .venv/bin/python scripts/bench_grabnet.py [--repeat 5]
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
from grip_fixtures import scripted_grabnet_states  # noqa: E402
from hoikit import grabnet, mesh, nets  # noqa: E402
from hoikit.testbody import write_test_mano  # noqa: E402

TARGET_S = 0.020


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs (the best is kept)")
    args = parser.parse_args(argv)
    v, f = mesh.load_mesh(REPO / "tests" / "data" / "meshes" / "ycb_006_mustard_bottle.obj")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mano = hoikit.load_model(write_test_mano(tmp / "MANO_RIGHT.npz"))
        rest, _ = mano.forward(np.zeros((16, 3), np.float32))
        coarse, refine = scripted_grabnet_states(-rest.mean(axis=0) + [0.0, 0.0, 0.04])  # the palm on the bottle
        tf.write_safetensors(tmp / "coarsenet.pt", coarse)
        tf.write_safetensors(tmp / "refinenet.pt", refine)
        np.savez(tmp / "bps.npz", basis=nets.bps_sphere(4096, 0.15, seed=7))
        assets = grabnet.load_assets(tmp, mano, verify_md5=False)
        grasps = [grabnet.grasps(v, f, assets, samples=1, seed=k) for k in range(args.repeat)]
        runs, contact = [g["seconds"] for g in grasps], float(grasps[0]["contact_m"][0])
        ten = min(grabnet.grasps(v, f, assets, samples=10, seed=k)["seconds"]["total"] for k in range(args.repeat))
    best = min(runs, key=lambda s: s["total"])
    print(f"the hand's nearest vertex to the object: {contact * 1e3:.1f} mm")
    w = np.random.default_rng(0).standard_normal((4112, 512)).astype(np.float32)
    t = time.perf_counter()
    for _ in range(10):
        np.ones((1, 4112), np.float32) @ w
    base = (time.perf_counter() - t) / 10
    print(f"GrabNet, one grasp: {best['total'] * 1e3:.1f} ms (prepare {best['prepare'] * 1e3:.1f}, CoarseNet "
          f"{best['coarsenet'] * 1e3:.1f}, RefineNet ×3 with MANO {best['refinenet'] * 1e3:.1f}); "
          f"target <= {TARGET_S * 1e3:.0f} ms: {'met' if best['total'] <= TARGET_S else 'NOT met'}")
    print(f"ten samples in one call: {ten * 1e3:.1f} ms, {ten * 1e2:.1f} ms a grasp")
    print(f"baseline (same run): numpy 1×4112 @ 4112×512 {base * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
