"""The ``hoikit`` command line: the same core as the Python API and the Blender add-on, for
scripts and render farms (no Blender needed). Each capability is a verb; errors are one line on
stderr and a non-zero exit status, never a traceback."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__



def _write_report(path, report: dict) -> None:
    """A JSON report at ``path`` (its folder made), when one was asked for."""
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(report, indent=1, allow_nan=False))

def _body_info(args) -> int:
    from . import load_model

    info = load_model(args.model).info()
    if args.json:
        print(json.dumps(info))
    else:
        print(f"{info['kind']} model {info['path'] or ''}".strip())
        print(f"  vertices {info['vertices']}, faces {info['faces']}, joints {info['joints']}")
        print(f"  betas {info['betas']}, expression {info['expression']}, pose correctives {info['pose_correctives']}")
        print(f"  height {info['height_m']:.3f} m")
    return 0


def _npz_kind(path: str) -> str:
    """Which kind of .npz: a body model, an AMASS sequence or a GRAB sequence (by its keys)."""
    import zipfile

    try:
        names = {n.removesuffix(".npy") for n in zipfile.ZipFile(path).namelist()}
    except (zipfile.BadZipFile, OSError) as e:
        raise ValueError(f"{path}: not a valid .npz archive ({e})") from None
    if "v_template" in names:
        return "model"
    if "poses" in names:
        return "amass"
    if {"body", "object"} <= names or "framerate" in names:
        return "grab"
    raise ValueError(f"{path}: an .npz with neither model, AMASS nor GRAB keys")


def inspect_file(path: str, frame: int | None = None) -> dict:
    """One JSON-able description of any supported file (docs/inspect.md)."""
    suffix = Path(path).suffix.lower()
    if not Path(path).is_file():
        raise ValueError(f"{path}: no such file")
    if suffix == ".c3d":
        from . import c3d

        return c3d.inspect(path, frame=frame)
    if suffix == ".bvh":
        from . import bvh

        return bvh.inspect(path, frame=frame)
    if suffix in (".obj", ".gltf", ".glb", ".ply"):
        from . import mesh

        return mesh.inspect(path)
    if suffix == ".npz":
        if _npz_kind(path) == "model":
            from . import load_model

            return load_model(path).info()
        from . import motion

        return motion.inspect(path, frame=frame)
    raise ValueError(f"{path}: unsupported file type '{suffix}' (c3d, bvh, npz, obj, gltf, glb, ply)")


def _inspect(args) -> int:
    print(json.dumps(inspect_file(args.file, args.frame)))
    return 0


def _write_outputs(args, arrays: dict, report: dict) -> None:
    import numpy as np

    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.out, **arrays)
    _write_report(args.report, report)


def _capture_m(path, start, stop):
    """(C3D, (F, P, 3) metres in the file's axes) for frames [start, stop)."""
    from .animation import c3d_points_m
    from .c3d import read_c3d

    c3d = read_c3d(path)
    return c3d, c3d_points_m(c3d, start, stop)


def _fit(args) -> int:
    """hoikit fit: a body to a capture's markers (docs/layouts.md)."""
    import time

    from . import fit, layouts, load_model

    c3d, positions = _capture_m(args.markers, args.start, args.stop)
    model = load_model(args.body)
    layout = layouts.load(args.layout)
    layout.check(model)
    picked = layouts.body_markers(c3d.labels, c3d.subjects, positions, layout, subject=args.subject,
                                  up=args.up, source=args.markers)
    started = time.perf_counter()
    result = fit.fit_body(model, picked.markers, picked.labels, layout.resolve(model, picked.marker_indices))
    seconds = time.perf_counter() - started
    report = layouts.body_fit_report(result, picked, layout, model, rate=c3d.rate, seconds=seconds,
                                     source=args.markers)
    _write_outputs(args, layouts.amass_arrays(result, model, rate=c3d.rate, up=args.up, gender=args.gender,
                                                     source_start=args.start, source_frames=c3d.num_frames), report)
    overall = report["residual_mm"]["overall"]
    print(f"fitted {report['frames']} frames ({len(picked.labels)} markers) in {seconds:.1f} s: residual median "
          f"{overall['median']:.1f} mm, p95 {overall['p95']:.1f} mm; {report['frames_flagged']['count']} frames flagged")
    if picked.match.unknown:
        print(f"ignored labels the layout does not know: {', '.join(picked.match.unknown)}", file=sys.stderr)
    return 0


def _fit_object(args) -> int:
    """hoikit fit-object: a rigid object's pose per frame from its markers."""
    import time

    import numpy as np

    from . import layouts, rigid

    if bool(args.mesh) != bool(args.correspondence):
        raise ValueError("--mesh and --correspondence go together (the correspondence names mesh vertices)")
    c3d, positions = _capture_m(args.markers, args.start, args.stop)
    names = args.names.split(",") if args.names else None
    ids, axes = rigid.select_markers(c3d.labels, c3d.subjects, subject=args.subject, names=names,
                                     art_body=args.art_body, source=args.markers)
    reference = None
    if args.mesh:
        from .mesh import load_mesh

        vertices, faces = load_mesh(args.mesh)
        correspondence = layouts.load(args.correspondence)
        match = correspondence.match([c3d.labels[i] for i in ids])
        if len(match.capture_indices) < 3:
            raise ValueError(f"{args.correspondence}: only {len(match.capture_indices)} of the object's markers "
                             f"have a place on the mesh; {match.report()}")
        ids = [ids[k] for k in match.capture_indices]
        reference = correspondence.surface_points(vertices, faces, match.marker_indices)
        axes = None
    labels = [c3d.labels[i] for i in ids]
    started = time.perf_counter()
    result = rigid.fit_rigid(positions[:, ids], reference,
                             outlier_distance=args.outlier_mm / 1000 if args.outlier_mm else None, axes=axes)
    seconds = time.perf_counter() - started
    report = rigid.fit_report(result, labels, rate=c3d.rate, seconds=seconds, source=args.markers,
                              subject=args.subject or args.art_body or "", mesh=args.mesh)
    arrays = {"rotations": result.rotations, "translations": result.translations, "rms": result.rms,
              "residuals": result.residuals, "flags": result.flags, "used": result.used,
              "reference": result.reference, "labels": np.array(labels), "mocap_framerate": np.float64(c3d.rate)}
    _write_outputs(args, arrays, report)
    rms = report["residual_mm"]["frame_rms"]
    print(f"fitted {len(labels)} markers over {report['frames']} frames in {seconds:.2f} s: per-frame RMS median "
          f"{rms['median']:.2f} mm, max {rms['max']:.2f} mm; {report['frames_flagged']['count']} frames flagged")
    return 0


def _fit_joints(args) -> int:
    """hoikit fit-joints: a body to the joint positions of a BVH skeleton."""
    import time

    import numpy as np

    from . import fit, layouts, load_model, read_bvh, skeletons

    skeleton = skeletons.load(args.skeleton)
    bvh = read_bvh(args.motion)
    known = [n for n in bvh.joint_names if n in skeleton.joints]
    if len(known) < 3:
        raise ValueError(f"{args.motion}: {len(known)} of its joints are in the '{skeleton.name}' skeleton profile "
                         f"(need 3 or more; the file has {', '.join(bvh.joint_names[:6])}, ...)")
    scale = args.scale or skeleton.scale_m
    targets = (bvh.world_positions(args.start, args.stop) * scale).astype(np.float32)
    targets = np.ascontiguousarray(layouts.world_to_model(targets, skeleton.up), dtype=np.float32)
    model = load_model(args.body)
    started = time.perf_counter()
    result = fit.fit_joints(model, targets, list(bvh.joint_names), skeleton.joints, fit_shape=not args.keep_shape)
    seconds = time.perf_counter() - started
    report = {"source": str(args.motion), "skeleton": skeleton.name, "scale_m": scale, "frames": len(targets),
              "seconds": seconds, "frames_per_s": len(targets) / seconds if seconds > 0 else None,
              "mapped": dict(zip(result.names, result.joints)), "unmapped": result.unmapped,
              "error_mm": result.error_stats(), "per_joint_mm": result.per_joint,
              "frames_flagged": int(np.count_nonzero(result.flags))}
    _write_outputs(args, layouts.amass_arrays(result, model, rate=bvh.rate, up=skeleton.up, gender=args.gender,
                                                          source_start=args.start, source_frames=bvh.num_frames),
                   report)
    e = report["error_mm"]
    print(f"fitted {len(targets)} frames ({len(result.names)} joints) in {seconds:.1f} s: joint error median "
          f"{e['median']:.1f} mm, p95 {e['p95']:.1f} mm, max {e['max']:.1f} mm")
    return 0


def _compare(args) -> int:
    """hoikit compare: a fit against a reference skeleton solve of the same take."""
    from . import compare, load_model, skeletons

    report = compare.compare(args.fit, args.reference, skeletons.load(args.skeleton), load_model(args.body),
                             axes=args.axes, scale=args.scale, offset=args.offset, markers=args.markers)
    if args.report:
        compare.write_report(report, args.report)
    print(compare.table(report))
    return 0


def _add_compare_verb(verbs) -> None:
    c = verbs.add_parser("compare", help="judge a body fit against a reference skeleton (a BVH solve of the same take)",
                         description="Orientation, local-rotation, segment-direction and hip/shoulder-line angles "
                         "between a fit (hoikit fit / fit-joints npz) and a reference BVH (docs/compare.md).")
    c.add_argument("fit", metavar="FIT.npz")
    c.add_argument("reference", metavar="REFERENCE.bvh")
    c.add_argument("--report", metavar="REPORT.json")
    c.add_argument("--markers", metavar="CAPTURE.c3d", help="the capture the fit was made from: hip and shoulder "
                   "lines against its waist/shoulder markers")
    c.add_argument("--skeleton", default="cmu", help="the reference's skeleton profile (default cmu)")
    c.add_argument("--body", default="open", help="the fit's body: 'open' or an SMPL-X .npz (default open)")
    c.add_argument("--axes", default=None, help="world x,y,z as signed reference axes, e.g. 'z,x,y' (default: the "
                   "profile's capture_axes for fits of a C3D, else x,y,z)")
    c.add_argument("--scale", type=float, default=None, help="metres per reference unit (default: the profile's)")
    c.add_argument("--offset", type=int, default=None, help="reference frame = fit source frame + OFFSET "
                   "(default: 0, or 1 when the reference has one extra leading frame)")
    c.set_defaults(run=_compare)


def _grasp(args) -> int:
    """hoikit grasp: close a hand placed in front of a mesh onto it (auto-grasp)."""
    import numpy as np

    from . import grasp, load_model, mesh

    vertices, triangles = mesh.load_mesh(args.mesh, args.node)
    approach = [float(x) for x in args.approach.split(",")]
    if len(approach) != 3:
        raise ValueError(f"--approach {args.approach!r}: give X,Y,Z")
    model = load_model(args.body)
    try:
        if args.kind == "all":
            grasps, refused = grasp.candidates(model, vertices, triangles, side=args.hand, approach=approach)
        else:
            grasps, refused = [grasp.auto_grasp(model, vertices, triangles, side=args.hand, approach=approach,
                                                kind=args.kind)], {}
    except ValueError as err:
        raise ValueError(f"{args.mesh}: {err}") from err
    reports = []
    for g in grasps:
        out = args.out if args.kind != "all" else str(Path(args.out).with_name(f"{Path(args.out).stem}_{g.info['kind']}.npz"))
        reports.append({"mesh": str(args.mesh), "body": model.kind, "approach": approach, "out": out,
                        **grasp.report(model, g, vertices, triangles)})
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        np.savez(out, **_grasp_arrays(args, model, g, vertices, triangles))
        print(f"{args.hand} hand on {Path(args.mesh).name} ({g.info['kind']}): "
              f"{', '.join(reports[-1]['fingers_in_contact']) or 'no digit'} in contact, "
              f"penetration {reports[-1]['penetration_depth_mm']:.1f} mm / {reports[-1]['penetration_volume_cm3']:.2f} cm³ "
              f"({g.seconds:.2f} s)")
    for kind, why in refused.items():
        print(f"{kind}: {why}")
    _write_report(args.report, reports[0] if args.kind != "all" else {"candidates": reports, "refused": refused})
    return 0


def _grasp_arrays(args, model, g, vertices, triangles) -> dict:
    """A grasp as a one-frame AMASS-style pose file, with the object it holds."""
    import numpy as np

    return {"poses": g.pose.reshape(1, -1), "trans": np.asarray(g.transl, np.float32)[None],
            "betas": np.asarray(g.betas, np.float32), "mocap_framerate": np.float64(30.0), "gender": "neutral",
            "surface_model_type": "smplx", "hoikit_body": model.kind, "hoikit_grasp_side": args.hand,
            "hoikit_grasp_kind": g.info["kind"],
            "hoikit_object_vertices": np.asarray(vertices, np.float32), "hoikit_object_faces": np.asarray(triangles)}


def _add_grasp_verb(verbs) -> None:
    g = verbs.add_parser("grasp", help="auto-grasp: close a hand placed in front of a mesh onto it")
    g.add_argument("mesh", metavar="MESH", help="OBJ, glTF or GLB in metres (model axes: Y up)")
    g.add_argument("--node", default=None, help="glTF node to grasp (default: the whole scene)")
    g.add_argument("--body", default="open", help="'open' or an SMPL-X .npz")
    g.add_argument("--hand", choices=("right", "left"), default="right")
    g.add_argument("--kind", choices=("auto", "power", "pinch", "lateral", "all"), default="auto",
                   help="power: the whole hand closes; pinch: thumb, index and middle finger; lateral: a thin "
                        "object pressed between the thumb and the side of the curled index finger; auto (default): "
                        "the power placements, then the pinch ones, then (a thin object) the lateral ones; all: "
                        "one grasp of each kind the object allows, to choose from (OUT_<kind>.npz, the report "
                        "lists them) (docs/grasp.md)")
    g.add_argument("--approach", default="0,0,-1", help="direction from the hand to the object, X,Y,Z (default 0,0,-1)")
    g.add_argument("--out", required=True, metavar="GRASP.npz")
    g.add_argument("--report", metavar="REPORT.json")
    g.set_defaults(run=_grasp)


def _swap(args) -> int:
    """hoikit swap: move a take's grasps from its dummy prop onto a replacement mesh."""
    from . import mesh, swap

    vertices, triangles = mesh.load_mesh(args.replacement, args.node)
    offset = [float(x) for x in args.offset.split(",")]
    if len(offset) != 3:
        raise ValueError(f"--offset {args.offset!r}: give X,Y,Z")
    assets = None
    if args.method == "grip":
        from . import grip

        if not args.checkpoints:
            raise ValueError("--method grip needs --checkpoints DIR (the GRIP files; see: hoikit checkpoints DIR)")
        assets = grip.load_assets(args.checkpoints)
    result = swap.swap(args.take, vertices, triangles, model=args.model, align_how=args.align, offset=offset,
                       physics=not args.no_physics, physics_every=args.physics_every, name=Path(args.replacement).name,
                       method=args.method, grip_assets=assets, grip_search=not args.no_grip_search,
                       wrist_range_rad=args.wrist_range, transfer=args.transfer)
    result.write(args.out, Path(args.replacement).stem)
    r = result.report
    _write_report(args.report, {"take": str(args.take), **r})
    stable = "not judged" if r.get("stable_ratio") is None else f"{r['stable_ratio']:.0%} stable"
    print(f"{r['grasp_frames']} grasp frames swapped onto {Path(args.replacement).name}: penetration "
          f"≤ {r['penetration_depth_mm']:.1f} mm / {r['penetration_volume_cm3']:.2f} cm³, contact ratio "
          f"{r['contact_ratio']:.2f}, {stable} ({r['seconds']:.1f} s)")
    return 0


def _add_swap_verb(verbs) -> None:
    from .swap import ALIGNMENTS, METHODS, TRANSFERS

    g = verbs.add_parser("swap", help="prop swap: the take's grasps moved from the dummy onto a replacement mesh")
    g.add_argument("take", metavar="TAKE", help="a hoikit take .npz or a GRAB sequence (docs/take-format.md)")
    g.add_argument("--replacement", required=True, metavar="MESH", help="closed OBJ, glTF or GLB, metres, in the dummy's frame")
    g.add_argument("--node", default=None, help="glTF node (default: the whole scene)")
    g.add_argument("--model", default=None, help="'open' or an SMPL-X .npz (default: the take's)")
    g.add_argument("--align", choices=ALIGNMENTS, default="as_is", help="how the replacement sits on the dummy (docs/swap.md)")
    g.add_argument("--offset", default="0,0,0", help="moves the aligned replacement, X,Y,Z metres in the dummy's frame")
    g.add_argument("--transfer", choices=TRANSFERS, default="patches",
                   help="patches (default): each hand segment's contacts as one rigid patch; points: each contact "
                        "to the replacement's closest point (docs/swap.md)")
    g.add_argument("--wrist-range", type=float, default=0.0, metavar="RAD",
                   help="how far the wrists may turn to reach the replacement (default 0: the arms stay as captured)")
    g.add_argument("--method", choices=METHODS, default="solve",
                   help="solve: re-solve the hands onto the transferred contacts (no checkpoint); grip: GRIP makes them")
    g.add_argument("--checkpoints", metavar="DIR", help="the GRIP files, for --method grip")
    g.add_argument("--no-physics", action="store_true", help="skip the Bullet stability check")
    g.add_argument("--physics-every", type=int, default=1, help="judge every k-th grasp frame (default 1: all)")
    g.add_argument("--no-grip-search", action="store_true",
                   help="keep the first grip instead of trying stronger ones in the physics check (docs/swap.md)")
    g.add_argument("--out", required=True, metavar="NEW_TAKE.npz")
    g.add_argument("--report", metavar="REPORT.json")
    g.set_defaults(run=_swap)


def _grip(args) -> int:
    """hoikit grip: GRIP's hands for a take's body and object motion."""
    from . import contact, grip
    from .swap import _model_ref

    take = contact.read_take(args.take)
    assets = grip.load_assets(args.checkpoints)
    poses, report = grip.generate_take(take, assets, model=args.model)
    body = _model_ref(take) if take.model == "open" or not args.model else args.model  # an open body stays open
    contact.write_take(args.out, model=body, poses=poses, trans=take.trans,
                       object_rotations=take.object_rotations, object_translations=take.object_translations,
                       framerate=take.framerate, object_vertices=take.object_vertices,
                       object_faces=take.object_faces, object_name=take.object_name, betas=take.betas,
                       up_axis=take.up_axis)
    _write_report(args.report, {"take": str(args.take), "out": str(args.out), **report})
    if "open_body" in report:
        print(f"note: {report['open_body']}")
    print(f"GRIP: {report['frames']} frames of hands ({report['grip_frames']} at 30 fps) in {report['seconds']:.2f} s"
          f" ({report['grip_frames_per_second']:.0f} frames/s) → {args.out}")
    return 0


def _add_grip_verb(verbs) -> None:
    g = verbs.add_parser("grip", help="GRIP: both hands' motion for a take's body and object motion (SMPL-X, checkpoints)")
    g.add_argument("take", metavar="TAKE", help="a hoikit take .npz or a GRAB sequence with an SMPL-X body")
    g.add_argument("--checkpoints", required=True, metavar="DIR", help="the GRIP files (see: hoikit checkpoints DIR)")
    g.add_argument("--model", default=None, help="the SMPL-X .npz (default: the take's; for an open-body take GRIP "
                                                 "runs on this SMPL-X and its fingers are applied to the open body)")
    g.add_argument("--out", required=True, metavar="NEW_TAKE.npz")
    g.add_argument("--report", metavar="REPORT.json")
    g.set_defaults(run=_grip)


def _grabnet(args) -> int:
    """hoikit grabnet: GrabNet's right-hand grasps for a mesh, written as a take (one sample a frame)."""
    import numpy as np

    from . import contact, grabnet, mesh

    vertices, triangles = mesh.load_mesh(args.mesh, args.node)
    mano = args.mano or grabnet.find_mano(args.checkpoints)
    assets = grabnet.load_assets(args.checkpoints, mano)
    g = grabnet.grasps(vertices, triangles, assets, samples=args.samples, seed=args.seed)
    n = args.samples
    local = (np.asarray(vertices, np.float64) - g["object_centre"]) / g["object_scale"]
    contact.write_take(args.out, model=str(mano), poses=g["aa"], trans=g["transl"],
                       object_rotations=np.tile(np.eye(3), (n, 1, 1)), object_translations=np.zeros((n, 3)),
                       framerate=1.0, object_vertices=local, object_faces=triangles, object_name=Path(args.mesh).stem)
    _write_report(args.report, {"mesh": str(args.mesh), "out": str(args.out), "samples": n,
                                "contact_mm": [round(float(x) * 1e3, 3) for x in g["contact_m"]],
                                "object_scale": float(g["object_scale"]), "seconds": g["seconds"]})
    print(f"GrabNet: {n} grasps of {Path(args.mesh).name} in {g['seconds']['total'] * 1e3:.0f} ms → {args.out} "
          f"(one grasp a frame; the object in GrabNet's frame, scale {g['object_scale']:g})")
    return 0


def _add_grabnet_verb(verbs) -> None:
    g = verbs.add_parser("grabnet", help="GrabNet: right-hand grasps for a mesh (MANO, checkpoints)")
    g.add_argument("mesh", metavar="MESH", help="OBJ, glTF or GLB, metres")
    g.add_argument("--node", default=None, help="glTF node (default: the whole scene)")
    g.add_argument("--checkpoints", required=True, metavar="DIR", help="coarsenet.pt, refinenet.pt, bps.npz")
    g.add_argument("--mano", default=None, metavar="MANO_RIGHT.npz",
                   help="the MANO right-hand model (default: MANO_RIGHT.npz or .pkl in the checkpoints folder or its mano/)")
    g.add_argument("--samples", type=int, default=10, help="latent draws (default 10)")
    g.add_argument("--seed", type=int, default=None, help="the draws' seed (default: random)")
    g.add_argument("--out", required=True, metavar="GRASPS.npz", help="a take: one grasp a frame")
    g.add_argument("--report", metavar="REPORT.json")
    g.set_defaults(run=_grabnet)


def _parse_pose(text: str) -> tuple:
    """"x,y,z" or "x,y,z,rx,ry,rz" (metres, axis-angle radians) → (R, t)."""
    import numpy as np

    from . import rotations

    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) not in (3, 6) or not np.isfinite(v).all():
        raise ValueError(f"--object-pose must be X,Y,Z or X,Y,Z,RX,RY,RZ (metres, radians), got {text!r}")
    r = rotations.aa_to_matrix(np.array(v[3:6] or [0, 0, 0], np.float32)).astype(np.float64)
    return r, np.array(v[:3])


def _goal(args) -> int:
    """hoikit goal: GOAL's approach and grasp of an object from a body's start, written as takes."""
    import numpy as np

    from . import contact, goal, mesh

    start = goal.read_start(args.body, args.frame, args.model)
    vertices, triangles = mesh.load_mesh(args.object, args.node)
    rotation, translation = _parse_pose(args.object_pose)
    assets = goal.load_assets(args.checkpoints)
    fps = args.fps or start.framerate
    results = goal.generate_in_frame(start.model, start.aa, start.transl, start.betas, start.up, vertices, rotation,
                                     translation, assets, samples=args.samples, seed=args.seed, framerate=fps)
    b = None if start.body == "open" or start.betas is None else np.ravel(start.betas)[:goal.BETAS]
    report = {"body": str(args.body), "object": str(args.object), "samples": []}
    for k, r in enumerate(results):
        out = Path(args.out) if len(results) == 1 else Path(args.out).with_name(f"{Path(args.out).stem}_{k + 1}.npz")
        p, tr = r["aa"], r["transl"]
        n = len(p)
        contact.write_take(out, model=start.body, poses=p, trans=tr, object_rotations=np.repeat(rotation[None], n, 0),
                           object_translations=np.repeat(translation[None], n, 0), framerate=fps,
                           object_vertices=vertices, object_faces=triangles, object_name=Path(args.object).stem,
                           betas=b, up_axis=start.up)
        report["samples"].append({"out": str(out), "frames": n, "ended": r["ended"], "reached": r["reached"],
                                  "grasp_energy": [r["grasp_energy"][0], r["grasp_energy"][-1]],
                                  "seconds": r["seconds"], "warnings": r["warnings"]})
        print(f"GOAL sample {k + 1}: {n} frames at {fps:g} fps, {r['ended']} → {out}")
    if start.body == "open":
        report["open_body"] = goal.OPEN_BODY_NOTE
        print(f"note: {goal.OPEN_BODY_NOTE}")
    for w in results[0]["warnings"]:
        print(f"warning: {w}")
    _write_report(args.report, report)
    return 0


def _add_goal_verb(verbs) -> None:
    g = verbs.add_parser("goal", help="GOAL: a body's walk to an object and its grasp (SMPL-X, checkpoints)")
    g.add_argument("--body", required=True, metavar="BODY.npz",
                   help="where the motion starts: a hoikit take or an AMASS/SMPL-X .npz (its frames up to --frame)")
    g.add_argument("--frame", type=int, default=None, help="the start frame (default: the last)")
    g.add_argument("--model", default=None, help="the SMPL-X .npz (default: the take's; needed for AMASS files and "
                                                 "open-body takes, whose motion then comes from SMPL-X)")
    g.add_argument("--object", required=True, metavar="MESH", help="OBJ, glTF or GLB, metres")
    g.add_argument("--node", default=None, help="glTF node (default: the whole scene)")
    g.add_argument("--object-pose", required=True, metavar="X,Y,Z[,RX,RY,RZ]",
                   help="where the object is, in the body's coordinates (metres; axis-angle radians); write --object-pose=-1,0,2 when it starts with a minus")
    g.add_argument("--checkpoints", required=True, metavar="DIR", help="gnet.pt, mnet.pt and the vertex lists")
    g.add_argument("--samples", type=int, default=1, help="latent draws, one motion each (default 1)")
    g.add_argument("--seed", type=int, default=None, help="the draws' seed (default: random)")
    g.add_argument("--fps", type=float, default=None, help="the output frame rate (default: the body's)")
    g.add_argument("--out", required=True, metavar="TAKE.npz", help="a take (with --samples N: TAKE_1.npz …)")
    g.add_argument("--report", metavar="REPORT.json")
    g.set_defaults(run=_goal)


def _export(args) -> int:
    """hoikit export: a take or a fit as GLB, written by the Rust core."""
    from . import export

    out = export.export(args.source, args.out, args.format, model=args.model, correctives=args.correctives)
    print(f"exported {args.source} → {out} ({out.stat().st_size / 1e6:.2f} MB)")
    return 0


def _add_export_verb(verbs) -> None:
    from .export import FORMATS

    e = verbs.add_parser("export", help="a take or a fit as GLB (Rust) or USD: skinned body, objects, animation")
    e.add_argument("source", metavar="TAKE_OR_FIT.npz", help="a hoikit take, a GRAB sequence or an AMASS-style fit")
    e.add_argument("--format", choices=FORMATS, default=None, help="default: from --out's suffix")
    e.add_argument("--model", default=None, help="'open' or the model file (default: the take's)")
    e.add_argument("--correctives", action="store_true", help="pose correctives as animated morph targets")
    e.add_argument("--out", required=True, metavar="FILE.glb|FILE.usdc")
    e.set_defaults(run=_export)


def _run(args) -> int:
    """hoikit run: a job file's steps over its takes; non-zero when any take failed."""
    from . import jobs

    summary = jobs.run(args.job, workers=args.workers, dask=args.dask, takes=args.take)
    print(f"{summary['done']} done, {summary['failed']} failed in {summary['seconds']:.1f} s → "
          f"{Path(summary['job']).parent}/… summary.json")
    return 0 if summary["failed"] == 0 else 1


def _add_run_verb(verbs) -> None:
    r = verbs.add_parser("run", help="run a job file (docs/jobs.md): steps over many takes, resumable, in parallel")
    r.add_argument("job", metavar="JOB.toml")
    r.add_argument("--workers", type=int, default=None, help="takes at once in a process pool (default: the job's, 1)")
    r.add_argument("--dask", default=None, metavar="local:N|ADDRESS",
                   help="run the takes on Dask: a local cluster of N worker processes, or a scheduler's address")
    r.add_argument("--take", action="append", default=None, metavar="NAME",
                   help="only this take (repeatable): what one farm task runs (docs/jobs.md, Flamenco)")
    r.set_defaults(run=_run)


def _take(args) -> int:
    """hoikit take: a body fit and an object fit of one capture, with the object's mesh, as a take."""
    import numpy as np

    from . import contact, mesh, motion

    body = motion.read_amass(args.body)
    model = args.model or (body.body_kind if body.body_kind == "open" else None)
    if model is None:
        raise ValueError(f"{args.body}: the fit names no model file; pass --model (open or the SMPL-X .npz)")
    try:
        with np.load(args.object, allow_pickle=False) as f:
            rotations, translations = np.asarray(f["rotations"]), np.asarray(f["translations"])
    except (KeyError, ValueError, OSError) as e:
        raise ValueError(f"{args.object}: not an object fit of hoikit fit-object ({e})") from None
    if len(rotations) != body.num_frames:
        raise ValueError(f"{args.object} has {len(rotations)} frames and {args.body} {body.num_frames}: "
                         "fit both from the same capture and frame range")
    vertices, faces = mesh.load_mesh(args.mesh, args.node)
    out = contact.write_take(args.out, model=model, poses=body.full_pose, trans=body.trans, object_rotations=rotations,
                             object_translations=translations, framerate=body.rate, object_vertices=vertices,
                             object_faces=faces, object_name=Path(args.mesh).stem, betas=body.betas, up_axis=args.up)
    print(f"take of {body.num_frames} frames at {body.rate:g} fps ({Path(args.mesh).name}) → {out}")
    return 0


def _add_take_verb(verbs) -> None:
    t = verbs.add_parser("take", help="a take from a body fit and an object fit of one capture, and the object's mesh")
    t.add_argument("--body", required=True, metavar="FIT.npz", help="hoikit fit's result (AMASS-style)")
    t.add_argument("--object", required=True, metavar="OBJECT_FIT.npz", help="hoikit fit-object's result (with --mesh)")
    t.add_argument("--mesh", required=True, metavar="MESH", help="the object's mesh, the one fit-object placed")
    t.add_argument("--node", default=None, help="glTF node (default: the whole scene)")
    t.add_argument("--model", default=None, help="'open' or the SMPL-X .npz (default: the fit's body when open)")
    t.add_argument("--up", choices=("z", "y"), default="z", help="the capture's up axis (default z)")
    t.add_argument("--out", required=True, metavar="TAKE.npz")
    t.set_defaults(run=_take)


def _bake(args) -> int:
    """hoikit bake: a take as a .blend (and previews), made by Blender headless."""
    from . import bake

    frames = [int(f) for f in args.frames.split(",")] if args.frames else ()
    pngs = bake.bake(args.take, args.out, args.render, frames, blender=args.blender)
    print(f"baked {args.take} → {args.out}" + (f" and {len(pngs)} previews in {args.render}" if pngs else ""))
    return 0


def _add_bake_verb(verbs) -> None:
    b = verbs.add_parser("bake", help="a take as a .blend with ordinary keys, and Workbench previews (Blender headless)")
    b.add_argument("take", metavar="TAKE.npz")
    b.add_argument("--out", required=True, metavar="SCENE.blend")
    b.add_argument("--render", default=None, metavar="DIR", help="also render previews (front and side) into DIR")
    b.add_argument("--frames", default=None, help="the frames to render, e.g. 1,40,80 (default: first, middle, last)")
    b.add_argument("--blender", default=None, metavar="EXECUTABLE",
                   help="run this Blender (-b --factory-startup) instead of the bpy module of this Python")
    b.set_defaults(run=_bake)


def _checkpoints(args) -> int:
    """hoikit checkpoints: what a checkpoints folder holds for the neural features."""
    from . import checkpoints

    items = checkpoints.survey(args.folder)
    if args.json:
        print(json.dumps([i.to_dict() for i in items], indent=1))
    else:
        for i in items:
            where = f"  {i.path}" if i.path else ""
            print(f"{i.status:9} {i.name:22} {i.needed_by:9} {i.what}{where}")
            if i.status != "verified":
                print(f"{'':9} {i.detail}")
        for feature in checkpoints.SITES:
            print(checkpoints.missing_message(items, feature))
    ready = any(checkpoints.ready(items, f) for f in checkpoints.SITES)
    return 0 if ready and not any(i.status == "wrong" for i in items) else 3


def _add_checkpoints_verb(verbs) -> None:
    c = verbs.add_parser("checkpoints", help="list the licensed network files a folder holds: verified, missing or "
                                             "wrong (exit 0 when one feature's files are all verified and none is wrong)")
    c.add_argument("folder", metavar="DIR")
    c.add_argument("--json", action="store_true", help="print the list as JSON")
    c.set_defaults(run=_checkpoints)


def _output_args(parser) -> None:
    parser.add_argument("--out", required=True, metavar="RESULT.npz")
    parser.add_argument("--report", metavar="REPORT.json", help="frames, frames/s, errors in mm, flagged frames")
    parser.add_argument("--start", type=int, default=0, help="first frame (0-based)")
    parser.add_argument("--stop", type=int, default=None, help="frame to stop before")


def _add_fit_verbs(verbs) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("markers", metavar="MARKERS.c3d")
    _output_args(common)
    body = verbs.add_parser("fit", parents=[common], help="fit a body to mocap markers (AMASS-style npz out)")
    body.add_argument("--body", default="open", help="'open' or an SMPL-X .npz")
    body.add_argument("--layout", required=True, help="a shipped layout name (cmu41, plugin_gait39, ...) or a .json")
    body.add_argument("--subject", default=None, help="the C3D subject to fit (default: the one the layout fits best)")
    body.add_argument("--up", choices=("z", "y"), default="z", help="the capture's up axis (default z)")
    body.add_argument("--gender", default="neutral", help="stored in the result (default neutral)")
    body.set_defaults(run=_fit)
    joints = verbs.add_parser("fit-joints", help="fit a body to a BVH skeleton's joint positions (AMASS-style npz out)")
    joints.add_argument("motion", metavar="MOTION.bvh")
    _output_args(joints)
    joints.add_argument("--skeleton", default="cmu", help="a shipped skeleton profile (cmu) or a .json (default cmu)")
    joints.add_argument("--scale", type=float, default=None, help="metres per BVH unit (default: the profile's)")
    joints.add_argument("--body", default="open", help="'open' or an SMPL-X .npz")
    joints.add_argument("--keep-shape", action="store_true", help="keep the body's shape (no Stage I bone lengths)")
    joints.add_argument("--gender", default="neutral", help="stored in the result (default neutral)")
    joints.set_defaults(run=_fit_joints)
    obj = verbs.add_parser("fit-object", parents=[common], help="fit a rigid object to its markers")
    pick = obj.add_mutually_exclusive_group(required=True)
    pick.add_argument("--subject", help="the object's C3D subject (label prefix)")
    pick.add_argument("--names", help="comma-separated marker labels")
    pick.add_argument("--art-body", help="an ART 6-DOF body NAME (markers NAME, NAMEY, NAMEZ)")
    obj.add_argument("--mesh", help="the object's mesh (OBJ, glTF, PLY), metres")
    obj.add_argument("--correspondence", help="layout file placing each marker on the mesh (docs/layouts.md)")
    obj.add_argument("--outlier-mm", type=float, default=20.0,
                     help="leave out markers this far from their fitted place (default 20; 0 keeps all)")
    obj.set_defaults(run=_fit_object)


def _contacts(args) -> int:
    """hoikit contacts: GRAB contact annotation and interaction metrics of a take."""
    import time

    from . import contact

    options = {"epsilon": args.epsilon_mm / 1000, "voxel": args.voxel_mm / 1000, "correctives": not args.no_correctives}
    started = time.perf_counter()
    result = contact.annotate(args.take, model=args.model, **options)
    seconds = time.perf_counter() - started
    reference, source = None, None
    if args.reference:
        other = contact.annotate(args.reference, model=args.reference_model or args.model, **options)
        reference, source = result.compare(other), args.reference
    report = result.report(reference, source)
    report["seconds"] = round(seconds, 3)
    Path(args.report).write_text(json.dumps(report, indent=1))
    if args.csv:
        result.write_csv(args.csv)
    for warning in result.warnings:
        print(f"hoikit: warning: {warning}", file=sys.stderr)
    m = report["metrics"]
    print(f"annotated {result.num_frames} frames in {seconds:.1f} s: {report['contact_frame_count']} contact frames, "
          f"grasp start {report['grasp_start']}, release {report['release']}; penetration max "
          f"{m['penetration_depth_max_m'] * 1000:.1f} mm, volume max {m['penetration_volume_max_cm3']:.2f} cm³")
    return 0


def _add_contacts_verb(verbs) -> None:
    c = verbs.add_parser("contacts", help="GRAB contact annotation and interaction metrics of a take (JSON/CSV)")
    c.add_argument("take", metavar="TAKE", help="a hoikit take .npz or a GRAB sequence .npz (docs/take-format.md)")
    c.add_argument("--report", required=True, metavar="REPORT.json")
    c.add_argument("--csv", metavar="CSV", help="per-frame counts and metrics, one row per frame")
    c.add_argument("--model", default=None, help="'open' or an SMPL-X .npz (default: the take's; GRAB needs one)")
    c.add_argument("--reference", metavar="TAKE", help="a take to compare with (contact ratio and consistency; "
                   "default: a GRAB sequence's own labels)")
    c.add_argument("--reference-model", default=None, help="the reference take's model (default: --model)")
    c.add_argument("--epsilon-mm", type=float, default=4.5, help="proximity contact distance (default 4.5)")
    c.add_argument("--voxel-mm", type=float, default=2.0, help="penetration volume column spacing (default 2)")
    c.add_argument("--no-correctives", action="store_true", help="pose the body without pose correctives")
    c.set_defaults(run=_contacts)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hoikit", description="hoikit: mocap of people handling objects, on a Rust core.")
    p.add_argument("--version", action="version", version=f"hoikit {__version__}")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    body = verbs.add_parser("body", help="body models").add_subparsers(dest="body_verb", metavar="ACTION")
    info = body.add_parser("info", help="vertex/joint counts, joint names, height")
    info.add_argument("model", help="an SMPL-X/MANO .npz, or 'open' for the open body")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(run=_body_info)
    _add_contacts_verb(verbs)
    insp = verbs.add_parser("inspect", help="describe a mocap, model or mesh file as JSON")
    insp.add_argument("file")
    insp.add_argument("--json", action="store_true", help="print one JSON object (the only output form)")
    insp.add_argument("--frame", type=int, default=None, help="0-based frame to include (motion files)")
    insp.set_defaults(run=_inspect)
    _add_fit_verbs(verbs)
    _add_compare_verb(verbs)
    _add_grasp_verb(verbs)
    _add_swap_verb(verbs)
    _add_checkpoints_verb(verbs)
    _add_grip_verb(verbs)
    _add_grabnet_verb(verbs)
    _add_goal_verb(verbs)
    _add_export_verb(verbs)
    _add_take_verb(verbs)
    _add_bake_verb(verbs)
    _add_run_verb(verbs)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help(sys.stderr)
        return 2
    try:
        return args.run(args)
    except (ValueError, OSError) as e:
        print(f"hoikit: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
