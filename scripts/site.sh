#!/usr/bin/env bash
# Build the course website into site/ (a static HTML book: the README, the lessons with their saved
# outputs and live 3D views, the exercises with folded solutions, docs/). Open site/index.html, or
# serve it: python -m http.server -d site
#
#   bash scripts/site.sh [--out DIR] [--cache DIR] [--jobs N] [--reinstall]
#
# The first build fetches the widget manager, require.js and MathJax once from the npm registry
# (node and npm needed) into .cache/site/; later builds need no network.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_venv.sh
pandas_nb_parse_flags "$@"
# the test extra holds the site's packages too: an environment made for the tests is kept as it is
if grep -qxF "extras [test]" "$(pandas_nb_venv)/.pandas-nb-install" 2>/dev/null; then
    ensure_venv "[test]"
else
    ensure_venv "[site]"
fi
exec "$(pandas_nb_venv)/bin/python" -m site_src.build "${PANDAS_NB_ARGS[@]+"${PANDAS_NB_ARGS[@]}"}"
