#!/usr/bin/env bash
# The trueness report against an independent implementation (trimesh's closest point): one
# simulated view of a lower arch, reconstructed, compared by both. Installs numpy, trimesh and
# rtree into target/trimesh-venv. Exits non-zero if RMS or mean |d| differ by 1 µm or more.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p arch3d-cli
VENV=target/trimesh-venv
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/pip" install -q numpy trimesh rtree scipy
W=target/trimesh-check
rm -rf "$W" && mkdir -p "$W"
A=./target/release/arch3d
$A sim scan --views 1 --preset arch3d-paper --seed 2 -o "$W/sim"
$A reconstruct "$W/sim/view_000/capture.json" --rig "$W/sim/rig.json" -o "$W/view0.ply"
PY="$VENV/bin/python tests/independent/trueness_trimesh.py $W/sim $W/view0.ply $W/report.json $W/subset.ply"
$PY
$A report trueness "$W/subset.ply" --reference "$W/sim/truth/arch.stl" -o "$W/report.json"
$PY
