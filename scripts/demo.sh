#!/usr/bin/env bash
# Start the classroom demo: a web page with the widgets and no code, on http://127.0.0.1:8866/.
# Uses the repository's ./.venv (installed here first when missing or out of date, see
# scripts/_venv.sh) or the Python in $PANDAS_NB_PYTHON. Options go to `pandas-nb demo` (`--help`
# lists them), e.g.
#   bash scripts/demo.sh --models hand body --out my_masks
#   bash scripts/demo.sh --network            # the classroom's network, with a printed token
#   bash scripts/demo.sh --reinstall          # install ./.venv again first
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
source scripts/_venv.sh
pandas_nb_parse_flags "$@"
if [ -n "${PANDAS_NB_PYTHON:-}" ]; then
    py=$PANDAS_NB_PYTHON
    has_demo='import importlib.util as u, sys; sys.exit(not (u.find_spec("pandas_nb") and u.find_spec("voila")))'
    if ! "$py" -c "$has_demo" >/dev/null 2>&1; then
        echo "demo.sh: $PANDAS_NB_PYTHON has no pandas_nb or no voila installed" >&2
        exit 2
    fi
else
    ensure_venv ""
    py="$root/$(pandas_nb_venv)/bin/python"
fi
exec "$py" -m pandas_nb demo "${PANDAS_NB_ARGS[@]+"${PANDAS_NB_ARGS[@]}"}"
