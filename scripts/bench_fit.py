#!/usr/bin/env python3
"""Body-fit benchmark (run by hand): speed, Stage I time and the thesis' Table 2.1 numbers.

    .venv/bin/python scripts/bench_fit.py                 # speed + Table 2.1 (3 seeds)
    .venv/bin/python scripts/bench_fit.py --quick         # one seed, shorter captures
    .venv/bin/python scripts/bench_fit.py --memory        # 72,000 frames, peak RSS (time -v)

Speed (issue 4): Stage II >= 500 frames/s on 2 cores for a 53-marker body layout; Stage I <= 30 s
per subject. The machine is shared and noisy, so every timing is printed with a baseline timed in
the same run (the LBS forward pass of the same frames) and as frames per CPU-second x cores (what
an idle machine would do).

Table 2.1 (thesis): the synthetic protocol of tests/test_fit_body.py on the full-size test body
(SMPL-X's 10,475 vertices) with the dense body + hands + face layout: Stage-I latent marker
placement error and Stage-II vertex-to-vertex error, mean +/- std and median in mm, with the shape
known (the thesis' adapted MoSh++: 3.09 +/- 0.55, 4.86 +/- 1.83) and fitted (vanilla MoSh++,
which fits the shape: 4.76 +/- 1.03, 5.59 +/- 1.86).
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import hoikit  # noqa: E402
from hoikit.fit import fit_body  # noqa: E402
from hoikit.testbody import write_test_body  # noqa: E402
import test_fit_body as protocol  # noqa: E402  (the synthetic capture lives with its test)


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


class Clock:
    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), cpu_seconds()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.wall, cpu_seconds() - self.cpu


def load_body(size: str):
    path = Path(tempfile.gettempdir()) / f"hoikit_bench_SMPLX_TEST_{size}.npz"
    if not path.exists():
        write_test_body(path, seed=0, size=size)
    return hoikit.load_model(str(path))


def placement_specs(fit):
    """The fitted placements as marker specs (to rerun Stage II alone)."""
    p = fit.placement
    return [type("Spec", (), dict(label=l, vertex=int(v), offset_m=float(o),
                                  face=(int(f), tuple(map(float, b))) if f >= 0 else None))()
            for l, v, o, f, b in zip(p.labels, p.vertex, p.offset, p.face, p.bary)]


def speed(body, frames: int, cores: int):
    """Stage II frames/s on the 53-marker body layout (after a Stage I on the same capture)."""
    cap = protocol.capture(body, frames, 4, hands=False, face=False)
    layout = protocol.Layout(cap["labels"], cap["guesses"], cap["offsets"])
    with Clock() as s1:
        first = fit_body(body, cap["markers"], cap["labels"], layout)
    specs = placement_specs(first)
    with Clock() as s2:
        fit = fit_body(body, cap["markers"], cap["labels"], specs, stage1=False, betas=first.betas)
    with Clock() as base:
        body.forward(fit.poses, betas=fit.betas, transl=fit.transl)
    print(f"Stage II, {len(cap['labels'])} body markers, {frames} frames ({body.num_vertices} vertices, "
          f"{body.num_pose_correctives} correctives):")
    print(f"  {frames / s2.wall:7.0f} frames/s wall, {frames / s2.cpu * cores:7.0f} frames/s per {cores} "
          f"CPU-s (target >= 500)")
    print(f"  {s2.wall / base.wall:7.2f} x the LBS forward pass of the same frames ({base.wall:.3f} s)")
    print(f"Stage I, same capture: {s1.wall - s2.wall:.1f} s wall, {first.timings['stage1_s']:.1f} s in "
          f"Stage I (target <= 30 s)")
    return fit


def table(body, seeds, frames: int):
    """Table 2.1 rows: placement and v2v errors over the seeds, shape known and fitted."""
    rows = {"known shape (adapted MoSh++: 3.09 / 4.86)": [], "fitted shape (vanilla MoSh++: 4.76 / 5.59)": []}
    stage1_s = []
    for seed in seeds:
        cap = protocol.capture(body, frames, seed)
        layout = protocol.Layout(cap["labels"], cap["guesses"], cap["offsets"])
        for name, kw in zip(rows, (dict(betas=cap["betas"], fit_shape=False), {})):
            fit = fit_body(body, cap["markers"], cap["labels"], layout, **kw)
            rows[name].append((protocol.placement_errors(body, fit, cap) * 1e3, protocol.v2v_errors(body, fit, cap) * 1e3))
            stage1_s.append(fit.timings["stage1_s"])
    print(f"Table 2.1 protocol: full test body, dense layout ({len(cap['labels'])} markers), {frames} frames, "
          f"seeds {list(seeds)}, Stage I {np.mean(stage1_s):.1f} s per subject")
    print(f"  {'':44s} {'Stage I (mm) mean ± std':>24s} {'median':>7s}   {'Stage II (mm) mean ± std':>24s} {'median':>7s}")
    for name, runs in rows.items():
        place = np.concatenate([r[0] for r in runs])
        v2v = np.concatenate([r[1] for r in runs])
        print(f"  {name:44s} {place.mean():13.2f} ± {place.std():5.2f}   {np.median(place):7.2f}   "
              f"{v2v.mean():13.2f} ± {v2v.std():5.2f}   {np.median(v2v):7.2f}")


def memory(body, total: int, cores: int):
    """A 72,000-frame capture (a 500-frame synthetic clip tiled, each repeat shifted) written to a
    file, then fitted end to end in a fresh process under `/usr/bin/time -v`, so the peak memory
    is the fit's alone (numpy's capture synthesis does not count)."""
    clip = protocol.capture(body, 500, 4, hands=False, face=False)
    reps = -(-total // 500)
    shift = np.array([0.5, 0.0, 0.0], np.float32)
    markers = np.concatenate([clip["markers"] + np.float32(k) * shift for k in range(reps)])[:total]
    path = Path(tempfile.gettempdir()) / f"hoikit_bench_capture_{total}.npz"
    np.savez(path, markers=markers, labels=np.array(clip["labels"]), guesses=clip["guesses"], offsets=clip["offsets"])
    timer = ["/usr/bin/time", "-v"] if Path("/usr/bin/time").exists() else []
    run = subprocess.run([*timer, sys.executable, __file__, "--memory-fit", str(path)], capture_output=True, text=True)
    print(run.stdout.rstrip())
    rss = [line.strip() for line in run.stderr.splitlines() if "Maximum resident" in line or "Elapsed" in line]
    print("  /usr/bin/time -v: " + "; ".join(rss) + " (target <= 1 GB)" if rss else run.stderr[-2000:])


def memory_fit(path: str, cores: int):
    body = load_body("small")
    data = np.load(path)
    labels = [str(x) for x in data["labels"]]
    layout = protocol.Layout(labels, data["guesses"], data["offsets"])
    markers = data["markers"]
    with Clock() as c:
        fit = fit_body(body, markers, labels, layout)
    print(f"Memory: {len(markers)} frames x {markers.shape[1]} markers ({markers.nbytes / 2**20:.0f} MiB of markers): "
          f"fit in {c.wall:.0f} s ({len(markers) / c.cpu * cores:.0f} frames/s per {cores} CPU-s), "
          f"{np.count_nonzero(fit.flags & 16)} frames re-initialised, peak RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one seed, shorter captures")
    ap.add_argument("--memory", action="store_true", help="only the 72,000-frame memory check")
    ap.add_argument("--frames", type=int, default=72000, help="frames for --memory")
    ap.add_argument("--memory-fit", metavar="FILE", help=argparse.SUPPRESS)
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0))
    if args.memory_fit:
        memory_fit(args.memory_fit, cores)
        return
    small = load_body("small")
    if args.memory:
        memory(small, args.frames, cores)
        return
    speed(small, 600 if args.quick else 2000, cores)
    table(load_body("full"), [4] if args.quick else [4, 5, 6], 240)


if __name__ == "__main__":
    main()
