#!/usr/bin/env bash
# Install pandas-nb into ./.venv (CPU torch) and open the course in JupyterLab.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "${TORCH_SPEC:-torch==2.13.0}" -e .
exec .venv/bin/jupyter lab notebooks/ "$@"
