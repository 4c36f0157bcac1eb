#!/usr/bin/env bash
# The demo's fused mesh files read by an independent reader: trimesh (installed here into
# target/trimesh-venv, never by the tests) loads out/demo/arch.ply and arch.stl with the counts
# and bounds arch3d wrote; the GLB goes through the Khronos validator. Run after
# scripts/main.sh; exits non-zero on any difference or validator error.
set -euo pipefail
cd "$(dirname "$0")/.."
dir="${1:-out/demo}"
VENV=target/trimesh-venv
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -c "import trimesh" 2>/dev/null || "$VENV/bin/pip" install -q numpy trimesh
"$VENV/bin/python" tests/independent/mesh_files_trimesh.py "$dir"
bash scripts/validate_gltf.sh "$dir/arch.glb"
