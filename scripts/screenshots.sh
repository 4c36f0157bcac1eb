#!/usr/bin/env bash
# The viewer's documentation screenshots, rendered offscreen from the demo's output (run
# `bash scripts/main.sh` first, or pass another demo folder): the fused arch coloured by its
# deviation from the ground truth with the colour bar and histogram, the views panel with a
# frame and its decoded maps, and the guidance screen at the planned depth (an implant guided
# onto the scan by the simulated robot). Writes docs/screenshots/*.png.
set -euo pipefail
cd "$(dirname "$0")/.."
demo="${1:-out/demo}"
out=docs/screenshots
mkdir -p "$out"
cargo build --release --locked -p arch3d-viewer
viewer=target/release/arch3d-viewer
"$viewer" "$demo" --reference "$demo/truth/arch.stl" --colour deviation --range-um 25 \
    --preset occlusal --size 1400x900 --screenshot "$out/deviation.png"
"$viewer" "$demo" --preset buccal --view 4 --frame 9 --size 1400x1150 \
    --screenshot "$out/views.png"
"$viewer" "$demo" --guide --preset buccal --size 1400x900 --screenshot "$out/guidance.png"
