#!/usr/bin/env python3
"""Auto-grasp renders (issue 11, to look at): the open body's right hand closed on each shipped
YCB mesh and the tea cup from an approach, the hand and the object seen from three sides.

    .venv/bin/python scripts/render_grasp.py [--out out/grasp] [--approach 1,0,0] [--kind power|pinch|lateral]

Writes one PNG per object (hand and object only, Workbench) and prints each grasp's report line.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "scripts"))

import hoikit  # noqa: E402
from hoikit import grasp, mesh  # noqa: E402
from make_layouts import Panel, render  # noqa: E402

MESHES = REPO / "tests" / "data" / "meshes"
OBJECTS = [("ycb_006_mustard_bottle.obj", None), ("ycb_011_banana.obj", None), ("ycb_035_power_drill.obj", None),
           ("ycb_037_scissors.obj", None), ("tea_set_polyhaven/tea_set_01_1k.gltf", "cup_small_01")]


def hand_and_object(model, g, vertices, triangles, side):
    """One mesh of the posed hand (the vertices skinned to it) and the object."""
    verts, _ = model.forward(g.pose[None], transl=np.asarray(g.transl, np.float32)[None])
    return hand_with(model, verts[0], vertices, triangles, side)


def hand_with(model, body_vertices, vertices, triangles, side):
    """The hand's part of posed body vertices and a mesh, joined into one mesh."""
    keep = np.zeros(model.num_vertices, bool)
    keep[grasp.hand_vertices(model, side)] = True
    faces = model.faces[keep[model.faces].all(axis=1)]
    used = np.unique(faces)
    remap = np.full(model.num_vertices, -1)
    remap[used] = np.arange(len(used))
    return (np.concatenate([body_vertices[used], vertices]),
            np.concatenate([remap[faces], np.asarray(triangles) + len(used)]))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "grasp")
    parser.add_argument("--approach", default="1,0,0", help="X,Y,Z from the hand to the object")
    parser.add_argument("--kind", choices=tuple(grasp.KINDS), default="power", help="grasp kind (hoikit.grasp.KINDS)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    approach = [float(x) for x in args.approach.split(",")]
    model = hoikit.open_body()
    for name, node in OBJECTS:
        v, f = mesh.load_mesh(MESHES / name, node)
        v = v - (v.min(axis=0) + v.max(axis=0)) / 2
        try:
            g = grasp.auto_grasp(model, v, f, approach=approach, kind=args.kind)
        except ValueError as err:  # e.g. a lateral grasp of a thick object
            print(f"{name}: {err}")
            continue
        r = grasp.report(model, g, v, f)
        both = hand_and_object(model, g, v, f, "right")
        png = args.out.resolve() / f"{Path(name).stem}{'_' + node if node else ''}{'' if args.kind == 'power' else '_' + args.kind}.png"
        render(png, [Panel(*both, np.zeros((0, 3)), view=a) for a in (0.0, np.pi / 2, np.pi)], resolution=(1500, 500))
        print(f"{png.name}: {', '.join(r['fingers_in_contact']) or 'no digit'} touch; holds {r['holds']}; "
              f"penetration {r['penetration_depth_mm']:.1f} mm / {r['penetration_volume_cm3']:.2f} cm³; stable {r['stable']}")


if __name__ == "__main__":
    main()
