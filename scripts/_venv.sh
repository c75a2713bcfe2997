# Sourced by lab.sh and test.sh: create ./.venv if needed and install torch plus the package.
# Usage: install_into_venv EXTRAS   (EXTRAS is "" or "[test]")
# TORCH_SPEC overrides the torch requirement (default torch==2.13.0, the CPU build here).
install_into_venv() {
    local py=${PYTHON:-python3.11}
    command -v "$py" >/dev/null 2>&1 || py=python3
    [ -x .venv/bin/python ] || "$py" -m venv .venv
    .venv/bin/python -m pip install -q --upgrade pip
    .venv/bin/python -m pip install -q "${TORCH_SPEC:-torch==2.13.0}" -e ".$1"
}
