"""``hoikit bake``: a take as a ``.blend`` (and Workbench previews), made by Blender headless.

Blender runs in a child process: the bpy module of this Python (``bpy`` from PyPI) by default,
or a Blender executable (``blender=``) as ``blender -b --factory-startup --python-expr … -- ARGS``:
no user preferences or startup file, so a farm node's own settings cannot change the result.
Inside it the hoikit add-on is enabled explicitly — from the source tree beside this package in
a checkout, else the installed extension (user or system repository; a read-only system folder,
``BLENDER_SYSTEM_EXTENSIONS``, works: nothing is written there) — and ``addon.headless.bake``
imports the take (File > Import > hoikit take), saves the file under a temporary name and
renames it, and renders.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = r"""
import json, sys, tempfile
from pathlib import Path
import bpy  # noqa: F401  (first: addon_utils comes with it)
import addon_utils
args = json.loads(sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else sys.argv[1])
source = Path(args["source_addon"]) if args["source_addon"] else None
if source is not None:
    root = Path(tempfile.mkdtemp(prefix="hoikit_bake_"))
    (root / "hoikit_bake_addon").symlink_to(source, target_is_directory=True)
    sys.path.insert(0, str(root))
    module = addon_utils.enable("hoikit_bake_addon", default_set=True, handle_error=lambda e: sys.exit(f"bake: {e}"))
else:
    names = [m.__name__ for m in addon_utils.modules() if m.__name__.endswith(".hoikit")]
    if not names:
        sys.exit("bake: the hoikit extension is not installed in this Blender")
    module = addon_utils.enable(names[0], default_set=True, handle_error=lambda e: sys.exit(f"bake: {e}"))
pngs = module.headless.bake(args["take"], args["blend"], args["render"], args["frames"], tuple(args["resolution"]))
print("BAKED " + json.dumps([str(p) for p in pngs]))
"""


class BakeError(ValueError):
    """Blender could not make the file: the message holds its last words."""


def _source_addon() -> str | None:
    repo = Path(__file__).resolve().parents[2]
    return str(repo / "addon") if (repo / "addon" / "headless.py").exists() else None


def command(args: dict, python: str | None = None, blender: str | None = None) -> list[str]:
    """The child process: a Blender executable in the background with factory settings, or a
    Python with the bpy module."""
    if blender:
        return [blender, "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", SCRIPT, "--",
                json.dumps(args)]
    return [python or sys.executable, "-c", SCRIPT, json.dumps(args)]


def bake(take, blend, render_dir=None, frames=(), resolution=(960, 720), python: str | None = None,
         blender: str | None = None, source_addon: bool = True) -> list[Path]:
    """Bake ``take`` into ``blend``; with ``render_dir``, previews of ``frames`` from the front and
    the side. ``blender``: a Blender executable to run instead of this Python's bpy module;
    ``source_addon=False`` uses the installed extension even in a checkout. Returns the PNGs."""
    args = {"take": str(Path(take).resolve()), "blend": str(Path(blend).resolve()),
            "render": str(Path(render_dir).resolve()) if render_dir else None, "frames": [int(f) for f in frames],
            "resolution": [int(r) for r in resolution], "source_addon": _source_addon() if source_addon else None}
    if blender and not Path(blender).is_file():
        raise BakeError(f"{blender}: no such Blender executable")
    run = subprocess.run(command(args, python, blender), capture_output=True, text=True)
    done = [line for line in run.stdout.splitlines() if line.startswith("BAKED ")]
    if run.returncode != 0 or not done:
        words = [line for line in (run.stderr + run.stdout).splitlines() if line.strip()][-3:]
        raise BakeError(f"{take}: Blender could not bake it: {' | '.join(words) or 'no output'}")
    return [Path(p) for p in json.loads(done[-1][len("BAKED "):])]
