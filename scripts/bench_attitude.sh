#!/usr/bin/env bash
# Benchmark: the attitude filter beside imufusion (x-io's Fusion from PyPI, installed here into
# a private virtual environment, never by the tests) on the same logs in one run: the three
# BROAD trials and x-io's own log. Prints samples per second of each and, on BROAD, both errors.
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${ARCH3D_SHARED:-$(cd .. && pwd)/shared}"
venv=target/imuenv
if ! "$venv/bin/python" -c "import imufusion, scipy" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check "imufusion==1.3.3" numpy scipy
fi
cargo build --release --locked -p arch3d-cli
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for log in "$shared"/data/imu/broad-laidig/*.mat "$shared/data/imu/xio-fusion-sensor-data/sensor_data.csv"; do
    ./target/release/arch3d bench attitude "$log" --json "$work/ours.json" >/dev/null
    "$venv/bin/python" scripts/bench_attitude.py "$log" "$work/ours.json"
done
