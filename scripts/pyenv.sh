#!/usr/bin/env bash
# The Python the protocol suite and the external reference driver run on: a venv in
# target/pyenv with jsonschema (the suite checks every message against docs/protocol.schema.json).
# Prints the interpreter's path.
set -euo pipefail
cd "$(dirname "$0")/.."
env=target/pyenv
if ! "$env/bin/python" -c "import jsonschema" 2>/dev/null; then
    mkdir -p target
    python3 -m venv "$env" >&2
    "$env/bin/pip" install --quiet --disable-pip-version-check "jsonschema==4.26.0" >&2
fi
echo "$(pwd)/$env/bin/python"
