"""The install logic of scripts/_venv.sh: install when the environment is missing or out of date,
and only then (so that the scripts work offline once installed)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def project(tmp_path):
    """A copy of the files the stamp depends on, and a fake environment whose python logs every
    pip call and otherwise runs this interpreter."""
    for name in ("pyproject.toml", "constraints.txt"):
        shutil.copy(REPO / name, tmp_path / name)
    shutil.copytree(REPO / "scripts", tmp_path / "scripts")
    bin_dir = tmp_path / ".venv" / "bin"
    bin_dir.mkdir(parents=True)
    log = tmp_path / "pip.log"
    fake = bin_dir / "python"
    fake.write_text(f'#!/usr/bin/env bash\nif [ "$1" = "-m" ] && [ "$2" = "pip" ]; then echo "$@" >> {log}; exit 0; fi\n'
                    f'exec {sys.executable} "$@"\n')
    fake.chmod(0o755)
    return tmp_path, log


def _ensure(root, extras="", **env):
    run_env = {k: v for k, v in os.environ.items() if not k.startswith("PANDAS_NB_")}
    run_env.update(env)
    # the same shell options as the scripts that source it (scripts/test.sh, lab.sh, demo.sh)
    subprocess.run(["bash", "-c", f'set -euo pipefail; source scripts/_venv.sh; ensure_venv "{extras}"'], cwd=root, env=run_env,
                   check=True, capture_output=True, text=True)


def _installs(log):
    return [line for line in log.read_text().splitlines() if " install " in f" {line} " and "--upgrade pip" not in line] \
        if log.exists() else []


def test_installs_once_then_only_when_something_changed(project):
    root, log = project
    _ensure(root, "[test]")
    first = _installs(log)
    assert len(first) == 1 and "-c constraints.txt" in first[0] and "torch==2.13.0" in first[0] and "-e .[test]" in first[0]
    _ensure(root, "[test]")
    _ensure(root, "")                       # the course needs no more than the test extra brought
    assert len(_installs(log)) == 1
    (root / "pyproject.toml").write_text((root / "pyproject.toml").read_text() + "\n# changed\n")
    _ensure(root, "")
    assert len(_installs(log)) == 2
    _ensure(root, "[test]")                 # the stamp of a course install lacks the test extra
    assert len(_installs(log)) == 3
    _ensure(root, "[test]", TORCH_SPEC="torch==2.14.1")
    assert len(_installs(log)) == 4 and "torch==2.14.1" in _installs(log)[-1]
    _ensure(root, "[test]", TORCH_SPEC="torch==2.14.1", PANDAS_NB_REINSTALL="1")
    assert len(_installs(log)) == 5


def test_unpinned_installs_without_the_constraints(project):
    root, log = project
    _ensure(root, "", PANDAS_NB_UNPINNED="1")
    assert len(_installs(log)) == 1 and "constraints.txt" not in _installs(log)[0]
    _ensure(root, "", PANDAS_NB_UNPINNED="1")   # its stamp holds: no second install
    assert len(_installs(log)) == 1
    _ensure(root, "")                       # back to the pinned versions: install again
    assert len(_installs(log)) == 2 and "-c constraints.txt" in _installs(log)[1]


def test_constraints_pin_every_requirement_but_torch():
    pins = {line.split("==")[0].lower().replace("_", "-") for line in (REPO / "constraints.txt").read_text().splitlines()
            if line and not line.startswith("#")}
    assert "torch" not in pins and "pandas-nb" not in pins
    for name in ("libigl", "numpy", "scipy", "pythreejs", "ipywidgets", "jupyterlab", "voila", "pytest", "nbval"):
        assert name in pins, name


@pytest.mark.slow
def test_the_wheel_stays_under_8_mb(tmp_path):
    """The wheel carries the shipped models, their galleries and the ICT face, and nothing of the
    experiments: at most 8 MB (issue 18)."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path)], check=True, capture_output=True, text=True)
    (wheel,) = tmp_path.glob("pandas_nb-*.whl")
    import zipfile
    names = zipfile.ZipFile(wheel).namelist()
    assert "pandas_nb/checkpoints/hand.pt" in names and "pandas_nb/data/ict_face/ict_face_expressions.npz" in names
    assert not any(n.startswith(("experiments/", "tools/", "tests/")) for n in names)
    assert not any(n.endswith(("njf_hand.pt", "hand_meanpool.pt")) for n in names)
    assert wheel.stat().st_size <= 8_000_000, f"the wheel is {wheel.stat().st_size / 1e6:.2f} MB, over 8 MB"
