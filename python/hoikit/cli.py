"""The ``hoikit`` command line: the same core as the Python API and the Blender add-on, for
scripts and render farms (no Blender needed). Each capability is a verb; errors are one line on
stderr and a non-zero exit status, never a traceback."""
from __future__ import annotations

import argparse
import json
import sys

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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hoikit", description="hoikit: mocap of people handling objects, on a Rust core.")
    p.add_argument("--version", action="version", version=f"hoikit {__version__}")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    body = verbs.add_parser("body", help="body models").add_subparsers(dest="body_verb", metavar="ACTION")
    info = body.add_parser("info", help="vertex/joint counts, joint names, height")
    info.add_argument("model", help="an SMPL-X/MANO .npz, or 'open' for the open body")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(run=_body_info)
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
