#!/usr/bin/env bash
# Build the course website into site/ (a static HTML book: the README, the lessons with their saved
# outputs and live 3D views, the exercises with folded solutions, docs/). Open site/index.html, or
# serve it: python -m http.server -d site
# The first build fetches the widget manager, require.js and MathJax once from the npm registry
# into .cache/site/; later builds need no network. Options: --out DIR, --cache DIR, --jobs N.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_venv.sh
install_into_venv "[site]"
exec .venv/bin/python -m site_src.build "$@"
