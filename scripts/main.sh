#!/usr/bin/env bash
# The main job of the README: build arch3d and run `arch3d demo` — simulate a full lower arch
# under the virtual scanner, reconstruct every view, place each by its recorded stage position,
# and write the merged cloud and the trueness report to out/demo/. Needs nothing but the repo.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p arch3d-cli
./target/release/arch3d demo -o out/demo --force "$@"
