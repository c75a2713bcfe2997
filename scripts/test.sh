#!/usr/bin/env bash
# Install pandas-nb with its test extra into ./.venv (CPU torch) and run the whole test suite:
# unit tests, doctests, the notebooks (nbval) and the real-browser widget test.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_venv.sh
install_into_venv "[test]"
export PANDAS_NB_FAST=1
exec .venv/bin/python -m pytest "$@"
