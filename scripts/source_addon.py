"""Enables the add-on from the source tree (``addon/``) in a bpy process, for the scripts that
drive Blender headless (demo, renders, benchmarks)."""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def enable_source_addon(package: str, tool: str):
    """Link addon/ as `package` (its own name: `hoikit` is the Python package) and enable it;
    `hoikit` comes from the installed wheel or else from python/. Returns the add-on module;
    exits with `tool: error` if it cannot be enabled."""
    import addon_utils

    root = Path(tempfile.mkdtemp(prefix=f"{package}_"))
    (root / package).symlink_to(REPO / "addon", target_is_directory=True)
    sys.path.insert(0, str(root))
    try:
        import hoikit  # noqa: F401
    except ImportError:
        sys.path.insert(0, str(REPO / "python"))
    return addon_utils.enable(package, default_set=True, handle_error=lambda err: sys.exit(f"{tool}: {err}"))
