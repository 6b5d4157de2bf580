"""The ``hoikit`` command line: the same core as the Python API and the Blender add-on, for
scripts and render farms (no Blender needed). Each capability is a verb; errors are one line on
stderr and a non-zero exit status, never a traceback."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hoikit", description="hoikit: mocap of people handling objects, on a Rust core.")
    p.add_argument("--version", action="version", version=f"hoikit {__version__}")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    body = verbs.add_parser("body", help="body models").add_subparsers(dest="body_verb", metavar="ACTION")
    info = body.add_parser("info", help="vertex/joint counts, joint names, height")
    info.add_argument("model", help="an SMPL-X/MANO .npz, or 'open' for the open body")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(run=_body_info)
    insp = verbs.add_parser("inspect", help="describe a mocap, model or mesh file as JSON")
    insp.add_argument("file")
    insp.add_argument("--json", action="store_true", help="print one JSON object (the only output form)")
    insp.add_argument("--frame", type=int, default=None, help="0-based frame to include (motion files)")
    insp.set_defaults(run=_inspect)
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
