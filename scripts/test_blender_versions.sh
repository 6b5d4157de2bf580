#!/usr/bin/env bash
# Runs the Blender-side tests against older Blender releases too (bpy wheels from PyPI), so the
# 4.2/4.3 `action.fcurves` path and the 4.4/4.5 slotted-action path stay tested, not only 5.0.
# Usage: scripts/test_blender_versions.sh [VERSION ...]   (default: 4.2.0 and the latest 4.5)
set -euo pipefail
cd "$(dirname "$0")/.."
versions=("$@")
[ ${#versions[@]} -gt 0 ] || versions=("4.2.0" "4.5.*")
for v in "${versions[@]}"; do
  venv=".venv-bpy-${v//[^0-9]/}"
  [ -x "$venv/bin/python" ] || python3.11 -m venv "$venv"
  "$venv/bin/python" -m pip install -q "bpy==$v" numpy==1.26.4 pytest
  echo "== Blender $("$venv/bin/python" -c 'import bpy; print(bpy.app.version_string)')"
  # The native module built into python/hoikit by dev_build.sh is abi3: it loads in any 3.11.
  # The generators' panels (GrabNet/GOAL, GRIP) run on 5.0 only: they key through the same
  # keyframes code that the import, grasp and swap tests cover here, and they are the slowest
  # Blender tests (about 55 s a version; CI must stay under 30 minutes).
  PYTHONPATH=python "$venv/bin/python" -m pytest -q -p no:cacheprovider \
    $(ls tests/test_blender_*.py | grep -v -e test_blender_generate.py -e test_blender_grip.py)
done
