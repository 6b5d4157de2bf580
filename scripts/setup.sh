#!/usr/bin/env bash
# One-time setup on a fresh machine: a Python 3.11 venv with Blender-as-a-module (bpy 5.0.1),
# the native module built into it, and the `hoikit` command. Idempotent.
# Usage: scripts/setup.sh [--demo OUT_DIR]   (with --demo, also runs the demo job)
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || { echo "setup: $PY not found (bpy 5.0.1 needs CPython 3.11)" >&2; exit 1; }
command -v cargo >/dev/null || { echo "setup: cargo not found (install Rust from rustup)" >&2; exit 1; }
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements-dev.txt
scripts/dev_build.sh
if [ "${1:-}" = "--demo" ]; then
  .venv/bin/python scripts/demo.py --out "${2:-out/demo}"
fi
