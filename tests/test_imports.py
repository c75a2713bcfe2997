"""The layers of docs/design.md (the import-linter contracts in pyproject.toml), and no module of
the library or the generator taking a private name from another module."""
import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_import_contracts_hold():
    lint = Path(sys.executable).with_name("lint-imports")
    r = subprocess.run([str(lint), "--no-cache"], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "3 kept, 0 broken" in r.stdout


def _private_uses(path: Path, package: str):
    """``from .x import _y`` and ``x._y`` with ``x`` another module of the packages."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    own = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level > 0 or (node.module or "").split(".")[0] in
                                                  ("pandas_nb", "data_synth")):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    yield f"{path.relative_to(REPO)}:{node.lineno} imports {alias.name}"
                own[alias.asname or alias.name] = True
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in ("pandas_nb", "data_synth"):
                    own[(alias.asname or alias.name).split(".")[0]] = True
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name) and node.value.id in own):
            yield f"{path.relative_to(REPO)}:{node.lineno} uses {node.value.id}.{node.attr}"


def test_no_module_takes_a_private_name_from_another():
    found = [use for package in ("pandas_nb", "data_synth") for path in sorted((REPO / package).rglob("*.py"))
             for use in _private_uses(path, package)]
    assert found == []



def test_the_private_name_check_finds_both_forms(monkeypatch, tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from .sampler import _draw\nimport pandas_nb.mesh as m\nfrom pandas_nb import train\n"
                     "x = m._hidden\ny = train._loss\nz = train.__doc__\n")
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    assert [u.split(" ", 1)[1] for u in _private_uses(probe, "pandas_nb")] == [
        "imports _draw", "uses m._hidden", "uses train._loss"]
