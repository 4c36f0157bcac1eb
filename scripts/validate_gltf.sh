#!/usr/bin/env bash
# Validates GLB files with the Khronos glTF validator (`gltf-validator` from npm, installed here
# into target/gltf-validator, never by the Rust tests): prints each file's counts of errors,
# warnings, infos and hints, with every error's code and message, and exits non-zero if any
# file has an error. Usage: scripts/validate_gltf.sh FILE.glb...
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
prefix="$root/target/gltf-validator"
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
    apt-get update >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y nodejs npm >/dev/null
fi
if [ ! -d "$prefix/node_modules/gltf-validator" ]; then
    mkdir -p "$prefix"
    npm install --silent --no-audit --no-fund --prefix "$prefix" gltf-validator@2.0.0-dev.3.10 >/dev/null
fi
NODE_PATH="$prefix/node_modules" node "$root/scripts/validate_gltf.js" "$@"
