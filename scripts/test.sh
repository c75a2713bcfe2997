#!/usr/bin/env bash
# Install pandas-nb with its test extra into ./.venv (CPU torch) and run the whole test suite:
# unit tests, doctests, the notebooks (nbval) and the real-browser widget test.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "${TORCH_SPEC:-torch==2.13.0}" -e ".[test]"
export PANDAS_NB_FAST=1
exec .venv/bin/python -m pytest "$@"
