# Sourced by lab.sh, test.sh and demo.sh: make the virtual environment ready, installing only when
# it is missing or out of date, so that once installed the scripts work offline.
#
#   ensure_venv EXTRAS        EXTRAS is "" (the course) or "[test]" (the test suite as well)
#
# The environment is up to date when its stamp (.venv/.pandas-nb-install) records the same
# pyproject.toml, constraints.txt, torch requirement, Python version and install mode as now, and
# at least the extras asked for. Otherwise it installs torch and the package (`pip install -e`)
# with the versions of constraints.txt (the versions the suite last passed with).
#
# Environment:
#   TORCH_SPEC=...          the torch requirement (default torch==2.13.0, the CPU build; GPU users:
#                           see the README)
#   PANDAS_NB_UNPINNED=1    the newest releases that pyproject.toml's ranges allow, no constraints
#   PANDAS_NB_REINSTALL=1   install even when the stamp matches (the scripts' --reinstall)
#   PANDAS_NB_VENV=DIR      the environment's folder (default .venv)
#   PYTHON=...              the interpreter that creates it (default python3.11, else python3)

pandas_nb_venv() { printf '%s' "${PANDAS_NB_VENV:-.venv}"; }

_pandas_nb_install_key() {  # the stamp's first line: what the install depends on, extras aside
    local venv_py=$1 mode=pinned
    [ "${PANDAS_NB_UNPINNED:-0}" = "1" ] && mode=unpinned
    {
        "$venv_py" -c 'import sys; print(sys.version)'
        printf '%s\n' "${TORCH_SPEC:-torch==2.13.0}" "$mode"
        cat pyproject.toml
        if [ "$mode" = pinned ]; then cat constraints.txt; fi   # (an `a && b` here fails under pipefail)
    } | sha256sum | cut -d' ' -f1
}

ensure_venv() {
    local extras=$1 venv py stamp key
    venv=$(pandas_nb_venv)
    stamp="$venv/.pandas-nb-install"
    if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "${PANDAS_NB_REINSTALL:-0}" != "1" ] \
        && key=$(_pandas_nb_install_key "$venv/bin/python" 2>/dev/null) \
        && [ "$(sed -n 1p "$stamp")" = "$key" ] \
        && { [ -z "$extras" ] || grep -qxF "extras $extras" "$stamp"; }; then
        return 0
    fi
    py=${PYTHON:-python3.11}
    command -v "$py" >/dev/null 2>&1 || py=python3
    if ! [ -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import sys' >/dev/null 2>&1; then
        echo "pandas-nb: creating $venv with $py" >&2
        rm -rf "$venv"
        "$py" -m venv "$venv"
    fi
    local constraints=(-c constraints.txt)
    [ "${PANDAS_NB_UNPINNED:-0}" = "1" ] && constraints=()
    echo "pandas-nb: installing into $venv (${extras:-no extras}${constraints:+, versions of constraints.txt})" >&2
    rm -f "$stamp"
    "$venv/bin/python" -m pip install -q --upgrade pip
    "$venv/bin/python" -m pip install -q "${constraints[@]}" "${TORCH_SPEC:-torch==2.13.0}" -e ".$extras"
    key=$(_pandas_nb_install_key "$venv/bin/python")
    printf '%s\nextras %s\n' "$key" "$extras" > "$stamp"
}

# the scripts' own flags: --reinstall (consumed here); the rest stays in PANDAS_NB_ARGS
pandas_nb_parse_flags() {
    PANDAS_NB_ARGS=()
    for arg in "$@"; do
        case "$arg" in
            --reinstall) export PANDAS_NB_REINSTALL=1 ;;
            *) PANDAS_NB_ARGS+=("$arg") ;;
        esac
    done
}
