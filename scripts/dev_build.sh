#!/usr/bin/env bash
# Builds the native module into the repo's .venv (editable install of the `hoikit` package; the
# CC0 open-body assets are committed in python/hoikit/data). Safe to run repeatedly and
# concurrently with cargo.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
# A lock so helpers and scripts running this at once don't race on the installed module.
mkdir -p target
exec 9>target/.dev_build.lock
flock 9
# maturin's progress lines are dropped, not its errors; with pipefail its failure ends the script
maturin develop --profile dev-fast --quiet 2>&1 | { grep -v -E '^(📦|🔗|🐍|⚠️|💻|✏️|🛠|📖|Installing)' || true; }
python -c "import hoikit, hoikit._native as n; print('hoikit', hoikit.__version__, 'native', n.__version__)"
