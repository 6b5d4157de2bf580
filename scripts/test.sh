#!/usr/bin/env bash
# Runs every test: Rust unit tests, then pytest against the real bpy wheel (including the
# extension build + headless install test). Sets up what it needs first.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
# In the profile setup built (scripts/dev_build.sh), so no dependency is built a second time
# (the test profile's own build of them took 4 minutes of CI); a plain `cargo test` adds overflow
# checks and debug assertions.
cargo test --profile dev-fast -p hoikit-core -p hoikit-fit -p hoikit-contact -p hoikit-nets
# Two workers, a test file each at a time (module fixtures are built once); the 15 slowest tests
# are named, as CI runs close to its 30 minutes on a 2-core machine.
.venv/bin/python -m pytest -q -n 2 --dist loadfile --durations=15 "$@"
# Older Blender releases (4.2 LTS, 4.5 LTS) for the add-on's version-specific paths.
scripts/test_blender_versions.sh
