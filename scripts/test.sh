#!/usr/bin/env bash
# Runs every test: Rust unit tests, then pytest against the real bpy wheel (including the
# extension build + headless install test). Sets up what it needs first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
cargo test -p hoikit-core -p hoikit-fit -p hoikit-contact
# candle is already built in this profile by setup (scripts/dev_build.sh): no second build of it
cargo test --profile dev-fast -p hoikit-nets
.venv/bin/python -m pytest -q "$@"
# Older Blender releases (4.2 LTS, 4.5 LTS) for the add-on's version-specific paths.
scripts/test_blender_versions.sh
