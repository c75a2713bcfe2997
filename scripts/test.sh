#!/usr/bin/env bash
# The test suite, from ./.venv with the test extra (installed first when missing or out of date).
#
#   bash scripts/test.sh                 quick lane: unit tests and doctests not marked slow, and a
#                                        smoke run of one notebook (a few minutes on 2 cores)
#   bash scripts/test.sh --full          full lane: every test, every notebook (nbval), the browser
#                                        tests; lists the 15 slowest tests at the end (what .ci/run runs)
#   bash scripts/test.sh PATHS... [-x]   only these tests (any pytest arguments), as given
#   --reinstall                          install again first
#
# Every lane runs with the short-run switch PANDAS_NB_FAST=1.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/_venv.sh
full=0
args=()
for arg in "$@"; do
    case "$arg" in
        --full) full=1 ;;
        *) args+=("$arg") ;;
    esac
done
pandas_nb_parse_flags "${args[@]+"${args[@]}"}"
ensure_venv "[test]"
export PANDAS_NB_FAST=1
py="$(pandas_nb_venv)/bin/python"
paths=0
for arg in "${PANDAS_NB_ARGS[@]+"${PANDAS_NB_ARGS[@]}"}"; do
    case "$arg" in -*) ;; *) paths=1 ;; esac
done
if [ "$paths" = 1 ]; then
    exec "$py" -m pytest "${PANDAS_NB_ARGS[@]}"
elif [ "$full" = 1 ]; then
    exec "$py" -m pytest --durations=15 "${PANDAS_NB_ARGS[@]+"${PANDAS_NB_ARGS[@]}"}"
else
    exec "$py" -m pytest -m "not slow and not browser" tests pandas_nb data_synth notebooks/00_overview.ipynb \
        "${PANDAS_NB_ARGS[@]+"${PANDAS_NB_ARGS[@]}"}"
fi
