#!/usr/bin/env bash
# The main job of the README: build arch3d and reconstruct SLStudio's skull (Gray code) from the
# shared data, writing out/skull.ply and out/skull-report.json. Until the simulator lands this
# is the end-to-end job; it needs ../shared beside the repository (or ARCH3D_SHARED).
set -euo pipefail
cd "$(dirname "$0")/.."
export ARCH3D_SHARED="${ARCH3D_SHARED:-$(cd .. && pwd)/shared}"
cargo build --release --locked -p arch3d-cli
mkdir -p out
./target/release/arch3d reconstruct tests/data/skull_gray.capture.json \
    --rig "$ARCH3D_SHARED/data/structured-light/slstudio-skull/calibration.xml" \
    -o out/skull.ply --report out/skull-report.json
