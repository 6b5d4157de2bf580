#!/usr/bin/env python3
"""The prop-swap table of docs/swap.md (issue 11), measured: the synthetic pick-and-carry take
(open body, right hand; and the SMPL-X test body's left hand) swapped with principal alignment
onto the dummy itself, the tests' 8 cm cylinder and 9 cm sphere, the YCB mustard bottle and
banana, and the two-handed take (a handle box in each hand) onto 8 cm cylinder handles; the
physics check on every grasp frame, the grip search on. Prints per replacement the penetration,
contact ratio, targets reached (and the most a rigid motion of each hand segment reaches), finger
acceleration against the source, the stable share, the unstable frames and the grip taken.

    .venv/bin/python scripts/swap_table.py [--every 1] [--no-smplx] [--wrist-range 0.15] [--transfer points]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))
sys.path.insert(0, str(REPO / "tests"))  # the tests' own cylinder and sphere

import hoikit  # noqa: E402
from hoikit import contact, mesh, swap, synthetic  # noqa: E402
from hoikit.testbody import write_test_body  # noqa: E402
from test_spatial import icosphere  # noqa: E402
from test_swap import cylinder, handles_as  # noqa: E402

MESHES = REPO / "tests" / "data" / "meshes"


def row(name, take, v, f, every, options):
    r = swap.swap(take, v, f, align_how="principal", physics_every=every, **options).report
    bad = [fr for fr, ok in zip(r["stable_frames"], r["stable"]) if not ok]
    grips = ", ".join(f"{g['press_mm']:g}/{g['clean_mm']:g}" for g in r["grips"])
    print(f"{name:32s} depth {r['penetration_depth_mm']:.2f} mm  vol {r['penetration_volume_cm3']:.3f} cm³  "
          f"contact {r['contact_ratio']:.2f}  targets {r['targets_within_3mm']:.2f} (segment bound {r['targets_segment_bound']:.2f})  "
          f"accel {r['finger_acceleration'] / r['finger_acceleration_source']:.2f}×  stable {r['stable_ratio']:.3f} "
          f"(unstable {bad})  grip {grips} mm  ({r['seconds']:.0f} s)", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--every", type=int, default=1, help="judge every k-th grasp frame")
    parser.add_argument("--no-smplx", action="store_true", help="leave out the SMPL-X test body's row")
    parser.add_argument("--wrist-range", type=float, default=0.0, help="how far the wrists may turn (rad)")
    parser.add_argument("--transfer", choices=swap.TRANSFERS, default="patches")
    args = parser.parse_args(argv)
    options = {"wrist_range_rad": args.wrist_range, "transfer": args.transfer}
    with tempfile.TemporaryDirectory() as d:
        take = contact.write_take(Path(d) / "carry.npz", **synthetic.pick_and_carry(hoikit.open_body()))
        dummy = contact.read_take(take)
        row("the dummy itself", take, dummy.object_vertices, dummy.object_faces, args.every, options)
        row("cylinder 8 cm", take, *cylinder(0.04, 0.14), args.every, options)
        row("sphere 9 cm", take, *icosphere(3, 0.045), args.every, options)
        for name in ("ycb_006_mustard_bottle.obj", "ycb_011_banana.obj"):
            row(name, take, *mesh.load_mesh(MESHES / name), args.every, options)
        both = synthetic.carry_with_both_hands(hoikit.open_body())
        row("both hands, 8 cm cylinder handles", contact.write_take(Path(d) / "both.npz", **both),
            *handles_as(both, *cylinder(0.04, 0.14)), args.every, options)
        if not args.no_smplx:
            path = write_test_body(Path(d) / "SMPLX_FULL.npz", size="full")
            t = synthetic.pick_and_carry(hoikit.load_model(path), side="left")
            t["model"] = str(path)
            row("cylinder, SMPL-X test body, left", contact.write_take(Path(d) / "left.npz", **t),
                *cylinder(0.04, 0.14), args.every, options)


if __name__ == "__main__":
    main()
