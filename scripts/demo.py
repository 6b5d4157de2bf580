#!/usr/bin/env python3
"""The demo: hoikit's whole pipeline on the open body, as one job file.

    .venv/bin/python scripts/demo.py --out out/demo

1. A synthetic capture arrives as a real one would: the open body walks up to a box (the dummy
   prop), picks it up, carries it and puts it down, seen as 55 markers (CMU's 41 and seven on each
   hand) and six on the box, written to ``inputs/capture.c3d``, with the box's mesh and its markers'
   places (``hoikit.synthetic.write_capture``).
2. ``job.toml`` runs, through ``hoikit run``: fit the body (``fit``), fit the box (``fit-object``),
   make the take (``take``), GRAB's contacts (``contacts``), swap the box for the YCB mustard
   bottle (``swap``), export GLB and USD (``export``), bake a ``.blend`` with previews (``bake``).
3. Everything lands in ``OUT/carry/``; the demo prints where, and the job's numbers.
"""
import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
try:
    import hoikit  # noqa: F401
except ImportError:
    sys.path.insert(0, str(REPO / "python"))

JOB = """\
# The demo's job (docs/jobs.md): the capture in, every step of hoikit out.
[job]
output = "."

[[take]]
name = "carry"
input = "inputs/capture.c3d"

[[step]]
run = "fit"
layout = "inputs/layout.json"

[[step]]
run = "fit-object"
subject = "box"
mesh = "inputs/box.obj"
correspondence = "inputs/box_markers.json"

[[step]]
run = "take"
body = "@1"
object = "@2"
mesh = "inputs/box.obj"

[[step]]
run = "contacts"

[[step]]
run = "swap"
replacement = "{replacement}"
align = "principal"
physics-every = 10

[[step]]
run = "export"

[[step]]
run = "export"
format = "usd"

[[step]]
run = "bake"
render = "previews"
"""


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=REPO / "out" / "demo")
    parser.add_argument("--carry-s", type=float, default=1.5, help="how long the box is carried (seconds)")
    args = parser.parse_args(argv)
    from hoikit import jobs, synthetic

    out = args.out.resolve()
    started = time.perf_counter()
    synthetic.write_capture(out / "inputs", carry_s=args.carry_s, hands=True)
    replacement = REPO / "tests" / "data" / "meshes" / "ycb_006_mustard_bottle.obj"
    job = out / "job.toml"
    job.write_text(JOB.format(replacement=replacement))
    summary = jobs.run(job, progress=lambda line: print(f"demo: {line}"))
    take = out / "carry"
    if summary["failed"]:
        sys.exit(f"demo: the job failed; see {take}.partial/log.txt")
    result = json.loads((take / "result.json").read_text())
    swap = json.loads((take / "05_swap.report.json").read_text())
    contacts = json.loads((take / "04_contacts.json").read_text())
    pngs = sorted((take / "previews").glob("*.png"))
    print(f"demo: {len(result['steps'])} steps in {time.perf_counter() - started:.1f} s → {take}")
    print(f"demo: contacts: grasp from frame {contacts['grasp_start']} to {contacts['release']}; swap onto "
          f"{replacement.name}: penetration ≤ {swap['penetration_depth_mm']:.1f} mm, contact ratio "
          f"{swap['contact_ratio']:.2f}")
    print(f"demo: wrote {take / '08_bake.blend'}, {take / '06_export.glb'}, {take / '07_export.usdc'} and "
          f"{len(pngs)} previews ({', '.join(p.name for p in pngs[:3])}, …)")


if __name__ == "__main__":
    main()
