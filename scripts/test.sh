#!/usr/bin/env bash
# The test command of the README: builds the workspace and runs every test (unit, end-to-end on
# ../shared/data, GPU against CPU mirror), then prints one total line. Optimised test profile:
# the end-to-end tests decode megapixel captures.
set -euo pipefail
cd "$(dirname "$0")/.."
log=$(mktemp)
trap 'rm -f "$log"' EXIT
status=0
# The interpreter of the Python suites run by the Rust tests (the server's protocol suite).
ARCH3D_PYTHON=$(bash scripts/pyenv.sh)
export ARCH3D_PYTHON
# With ARCH3D_BPY=1 (CI), the Blender add-on is also tested on Blender 4.2 (PyPI's bpy module).
if [ "${ARCH3D_BPY:-}" = 1 ]; then
    ARCH3D_BPY_PYTHON=$(bash scripts/pyenv.sh bpy)
    export ARCH3D_BPY_PYTHON
fi
cargo test --workspace --release --locked --no-fail-fast --lib --bins --tests -- --test-threads 2 2>&1 | tee "$log" || status=$?
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i) ~ /^passed/) p += $(i-1); if ($(i) ~ /^failed/) f += $(i-1) } }
     END { printf "%d passed, %d failed\n", p, f }' "$log"
exit "$status"
