#!/usr/bin/env bash
# The Pythons the Python suites run on, as venvs under target/ (prints the interpreter's path):
#   bash scripts/pyenv.sh        target/pyenv: jsonschema, for the protocol suite (every message
#                                checked against docs/protocol.schema.json)
#   bash scripts/pyenv.sh bpy    target/bpyenv: Blender 4.2 LTS as a Python module (PyPI's bpy),
#                                for the add-on's test on a current Blender beside Debian's 3.4
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p target
case "${1:-}" in
    "")
        env=target/pyenv
        if ! "$env/bin/python" -c "import jsonschema" 2>/dev/null; then
            python3 -m venv "$env" >&2
            "$env/bin/pip" install --quiet --disable-pip-version-check "jsonschema==4.26.0" >&2
        fi
        ;;
    bpy)
        env=target/bpyenv
        if ! "$env/bin/python" -c "import bpy" 2>/dev/null; then
            python3 -m venv "$env" >&2
            "$env/bin/pip" install --quiet --disable-pip-version-check "bpy>=4.2,<4.3" >&2
        fi
        ;;
    *)
        echo "usage: scripts/pyenv.sh [bpy]" >&2
        exit 2
        ;;
esac
echo "$(pwd)/$env/bin/python"
