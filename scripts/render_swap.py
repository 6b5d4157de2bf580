#!/usr/bin/env python3
"""Prop-swap renders (issue 11, to look at): the synthetic pick-and-carry take's right hand on the
dummy box (before) and on a replacement after `hoikit.swap` (after), at a carry frame, hand and
prop seen from three sides.

    .venv/bin/python scripts/render_swap.py [--out out/swap] [--replacement ycb_006_mustard_bottle.obj]

Writes <replacement>_before.png and <replacement>_after.png and prints the swap's report line.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "scripts"))

import hoikit  # noqa: E402
from hoikit import contact, mesh, swap, synthetic  # noqa: E402
from make_layouts import Panel, render  # noqa: E402
from render_grasp import hand_with  # noqa: E402


def hand_and_prop(model, pose, trans, rot, tr, prop_v, prop_f, side="right"):
    """The posed hand and the prop in the prop's own frame (one mesh)."""
    verts, _ = model.forward(np.asarray(pose, np.float32)[None], transl=np.asarray(trans, np.float32)[None])
    return hand_with(model, (verts[0].astype(np.float64) - tr) @ rot, prop_v, prop_f, side)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "swap")
    parser.add_argument("--replacement", default="ycb_006_mustard_bottle.obj", help="a mesh in tests/data/meshes")
    parser.add_argument("--frame", type=int, default=80, help="the frame to show (a carry frame)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    model = hoikit.open_body()
    v, f = mesh.load_mesh(REPO / "tests" / "data" / "meshes" / args.replacement)
    with tempfile.TemporaryDirectory() as d:
        path = contact.write_take(Path(d) / "carry.npz", **synthetic.pick_and_carry(model))
        take = contact.read_take(path)
        result = swap.swap(take, v, f, align_how="principal", physics=False)
    k = args.frame
    rot, tr = np.asarray(take.object_rotations[k], np.float64), np.asarray(take.object_translations[k], np.float64)
    stem = Path(args.replacement).stem
    for what, pose, pv, pf in (("before", take.poses[k], take.object_vertices, take.object_faces),
                               ("after", result.poses[k], result.replacement_vertices, result.replacement_faces)):
        both = hand_and_prop(model, pose, take.trans[k], rot, tr, np.asarray(pv, np.float64), pf)
        png = args.out.resolve() / f"{stem}_{what}.png"
        render(png, [Panel(*both, np.zeros((0, 3)), view=a) for a in (0.0, np.pi / 2, np.pi)], resolution=(1500, 500))
        print(png)
    r = result.report
    print(f"{stem}: penetration ≤ {r['penetration_depth_mm']:.2f} mm / {r['penetration_volume_cm3']:.3f} cm³, contact ratio "
          f"{r['contact_ratio']:.2f}, targets ≤ 3 mm {r['targets_within_3mm']:.2f}, largest finger change "
          f"{r['largest_finger_change_deg']:.1f}°")


if __name__ == "__main__":
    main()
