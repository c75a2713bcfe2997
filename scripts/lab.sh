#!/usr/bin/env bash
# Open the course in JupyterLab, from ./.venv. The first call installs it (CPU torch and the
# package); later calls start at once, offline, unless pyproject.toml or constraints.txt changed.
#   bash scripts/lab.sh [--reinstall] [JUPYTER LAB ARGS...]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_venv.sh
pandas_nb_parse_flags "$@"
ensure_venv ""
exec "$(pandas_nb_venv)/bin/jupyter" lab notebooks/ "${PANDAS_NB_ARGS[@]}"
