#!/usr/bin/env bash
# Install pandas-nb into ./.venv (CPU torch) and open the course in JupyterLab.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_venv.sh
install_into_venv ""
exec .venv/bin/jupyter lab notebooks/ "$@"
