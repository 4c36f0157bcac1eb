#!/usr/bin/env bash
# Benchmark: pairwise ICP of the Stanford Bunny's bun045 onto bun000, by arch3d (CPU mirror and
# GPU path) and by Open3D's point-to-plane ICP (`open3d` from PyPI, installed here into a
# private virtual environment, never by the tests), with the same 10 -> 3 -> 1 mm schedule, from
# the identity and from the reference pose disturbed by 10 deg / 10 mm, in one run on one
# machine. Prints each time and its point RMS error against bun.conf, and the time ratios.
set -euo pipefail
cd "$(dirname "$0")/.."
shared="${ARCH3D_SHARED:-$(cd .. && pwd)/shared}"
data="$shared/data/registration/stanford-bunny"
venv=target/bench-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
if ! "$venv/bin/python" -c "import open3d" 2>/dev/null; then
    "$venv/bin/pip" install --quiet open3d numpy
    # Open3D's wheel links libusb (for its RealSense support) even when only ICP is used.
    if ! "$venv/bin/python" -c "import open3d" 2>/dev/null; then
        apt-get install -y libusb-1.0-0 >/dev/null || { apt-get update >/dev/null && apt-get install -y libusb-1.0-0 >/dev/null; }
    fi
fi
cargo build --release --locked -p arch3d-cli
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$venv/bin/python" scripts/bench_registration.py disturb "$data" "$work/disturbed.json"
./target/release/arch3d bench register "$data/bun045.ply" "$data/bun000.ply" --units m \
    --init "$work/disturbed.json" --repeats 5 --json "$work/ours.json"
"$venv/bin/python" scripts/bench_registration.py compare "$data" "$work/disturbed.json" "$work/ours.json"
