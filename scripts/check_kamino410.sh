#!/usr/bin/env bash
# kamino410's chessboard capture made metric (issue 18): reconstruct it with arch3d (the
# manifest declares the Gray-code step 2 of its calibration), then compare, inside the corner
# hull, the plane and quadric residuals and the squares with an OpenCV-rule integer decode of
# the same frames triangulated by OpenCV with the same calibration (scripts/kamino410_metric.py,
# in a private virtual environment; never run by the Rust tests). Exits non-zero when a goal
# (plane <= 0.7x, quadric <= 0.4x the integer decode's; squares 75 within 1 %) is missed.
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${ARCH3D_SHARED:-$(cd .. && pwd)/shared}"
data="$shared/data/structured-light/kamino410-procam-capture0"
venv=target/bench-venv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import cv2, numpy" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet opencv-python-headless numpy
fi
cargo build --release --locked -p arch3d-cli
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
ARCH3D_SHARED="$shared" ./target/release/arch3d reconstruct tests/data/kamino410_capture0.capture.json \
    --rig "$data/calibration_result.xml" --compute cpu -o "$out/cloud.ply"
"$venv/bin/python" scripts/kamino410_metric.py "$data/capture_0" "$data/calibration_result.xml" "$out/cloud.ply"
