#!/usr/bin/env bash
# The test command of the README: builds the workspace and runs every test (unit, end-to-end on
# ../shared/data, GPU against CPU mirror). Optimised test profile: the end-to-end tests decode
# megapixel captures.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release --locked -- --test-threads 2
