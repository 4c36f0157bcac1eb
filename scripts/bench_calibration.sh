#!/usr/bin/env bash
# Benchmark: chessboard detection + camera calibration of OpenCV's 13 left sample images, by
# arch3d and by OpenCV (findChessboardCorners + cornerSubPix + calibrateCamera through
# opencv-python-headless, installed here into a private virtual environment, never by the
# tests), in the same run on the same machine. Prints both times and their ratio.
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${ARCH3D_SHARED:-$(cd .. && pwd)/shared}"
data="$shared/data/calibration/opencv-samples-stereo"
venv=target/bench-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet opencv-python-headless numpy
fi
cargo build --release --locked -p arch3d-cli
images=$(ls "$data"/left*.jpg)
ours=$(./target/release/arch3d bench calibrate --images $images --board 9x6 --repeats 5 | tee /dev/stderr | awk '/^arch3d_seconds/ {print $2}')
theirs=$("$venv/bin/python" scripts/bench_opencv_calibration.py $images | tee /dev/stderr | awk '/^opencv_seconds/ {print $2}')
python3 -c "print(f'OpenCV / arch3d time ratio: {float(\"$theirs\") / float(\"$ours\"):.2f}')"
