"""Saved notebooks are clean, as scripts/make_notebooks.py writes them: no errors, no stderr, no
widget views or widget state, no object reprs, no run metadata, every code cell run in order."""
import importlib.util
import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))


def _make_notebooks():
    spec = importlib.util.spec_from_file_location("make_notebooks", REPO / "scripts" / "make_notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_saved_notebook_is_clean(path):
    import nbformat

    nb = nbformat.read(path, as_version=4)
    assert _make_notebooks().problems(nb) == []


def test_clean_keeps_widget_pictures_only():
    import nbformat
    from nbformat.v4 import new_code_cell, new_notebook, new_output

    mk = _make_notebooks()
    view = {"model_id": "abc", "version_major": 2, "version_minor": 0}
    cell = new_code_cell("viz.plot(V, F)", execution_count=1, metadata={"collapsed": False, "scrolled": True, "tags": ["keep"]})
    cell.outputs = [
        new_output("execute_result", data={mk.WIDGET_VIEW: view, "image/png": "iVBO", "text/plain": "VBox(...)"},
                   execution_count=1),
        new_output("display_data", data={mk.WIDGET_VIEW: view, "text/plain": "train: 0%| | 0/400"}),
        new_output("display_data", data={"image/png": "iVBO", "text/plain": "<IPython.core.display.Image object>"}),
    ]
    nb = new_notebook(cells=[cell], metadata={"kernelspec": {"name": "python3", "display_name": "Python 3"}, "widgets": {"state": {}}})
    assert len(mk.problems(nb)) >= 3
    mk.clean(nb)
    assert mk.problems(nb) == []
    outs = nb.cells[0].outputs
    assert [sorted(o["data"]) for o in outs] == [["image/png", "text/plain"], ["image/png"]]
    assert outs[0]["data"]["text/plain"] == mk.WIDGET_TEXT
    assert nb.metadata == {"kernelspec": {"name": "python3", "display_name": "Python 3"}} and nb.cells[0].metadata == {"tags": ["keep"]}
    nbformat.validate(nb)
    json.dumps(nb)
    # a returned object's repr is the notebook's to fix (a trailing assignment), so it is flagged, not hidden
    cell.outputs.append(new_output("execute_result", data={"text/plain": "<torch._C.Generator at 0x7f64b5929470>"},
                                   execution_count=1))
    assert mk.problems(nb) == ["cell 0: an object repr '<torch._C.Generator at 0x7f64b5929470>'"]


def _code(path):
    nb = json.loads(path.read_text(encoding="utf-8"))
    return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_lessons_read_the_short_run_switch_through_the_library(path):
    """No ``if FAST:`` in a lesson: sizes come from ``pandas_nb.course.course_sizes()``."""
    code = _code(path)
    assert "PANDAS_NB_FAST" not in code and not re.search(r"\bFAST\b", code) and "os.environ" not in code


def test_overview_links_every_notebook():
    """The map of notebook 00 links every other notebook of the course, and only notebooks that exist."""
    nb = json.loads((REPO / "notebooks" / "00_overview.ipynb").read_text(encoding="utf-8"))
    text = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown")
    linked = set(re.findall(r"\]\(([\w.-]+\.ipynb)\)", text))
    names = {p.name for p in NOTEBOOKS} - {"00_overview.ipynb"}
    assert linked <= {p.name for p in NOTEBOOKS}, f"links to missing notebooks: {sorted(linked - names)}"
    assert names <= linked, f"notebooks missing from the map of 00_overview: {sorted(names - linked)}"
