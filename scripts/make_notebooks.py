"""Regenerate the course notebooks with their outputs: execute each one in a fresh kernel and save it
clean.

    python scripts/make_notebooks.py                      # every notebook in notebooks/
    python scripts/make_notebooks.py 01_meshes_and_operators 02_jacobian_poisson.ipynb

Each notebook runs top to bottom in a new ``python3`` kernel started in ``notebooks/`` (full
settings: ``PANDAS_NB_FAST`` is removed from the kernel's environment; the repository root is put
first on ``PYTHONPATH`` so the kernel imports this checkout). Then the saved file is cleaned:

- a picture's ``text/plain`` that is only an object repr (``<IPython.core.display.Image object>``)
  is dropped;
- an interactive widget's output keeps only its ``image/png`` (the static picture that
  :mod:`pandas_nb.viz` adds to every 3D view) and a one-line ``text/plain``; the widget view itself
  (``application/vnd.jupyter.widget-view+json``) is dropped, so a saved notebook opened before its
  kernel runs shows the picture, trusted or not, instead of "Error displaying widget: model not
  found". A widget output without a picture (a progress bar, say) is dropped.
- editor and run metadata are removed: the notebook keeps ``kernelspec`` and ``language_info``
  (no ``widgets`` state), cells keep only their ``tags`` (no execution timings).

A notebook whose run raises, or prints anything on stderr (a warning, a progress bar), is not
saved: the command stops with the cell and its text. :func:`problems` lists what a saved notebook
must not contain; the test suite runs it on every notebook.

The widget state that the saved notebook leaves out goes to a *sidecar*, ``notebooks/widgets/NAME.json``,
which the course website (``bash scripts/site.sh``) merges back so that its pages show the 3D views
live. After the last cell, the same kernel runs :func:`pandas_nb.viz.embed.harvest`, which describes
every widget that a cell returned (``Out[n]``): a view's or a player's widget state (with a player's
frames), or why a widget needs the kernel. The sidecar is ``{"format": SIDECAR_FORMAT, "notebook":
NAME, "outputs": [entry, ...]}``, one entry per saved 3D picture: ``cell`` and ``output`` (indices in
the saved notebook), ``source`` (:func:`source_hash` of the cell, so that a sidecar older than its
notebook is noticed) and the harvest's description (``kind``: ``view``, ``player`` or ``picture``;
``model_id`` and ``state``; ``player``; ``reason``). A notebook without 3D views has no sidecar.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_TEXT = "3D view (run the notebook for the interactive widget)"
OBJECT_REPR = re.compile(r"^<[\w.]+ (object( at 0x[0-9a-f]+)?|at 0x[0-9a-f]+)>$")   # <x.Image object>, <Generator at 0x7f..>
NOTEBOOK_METADATA = ("kernelspec", "language_info")
CELL_METADATA = ("tags",)
SIDECAR_FORMAT = 1
HARVEST_CODE = "from pandas_nb.viz.embed import harvest\nharvest(Out)"
HARVEST_MIME = "application/vnd.pandas-nb.embed+json"     # pandas_nb.viz.embed.HARVEST_MIME


def notebook_paths(names=()) -> list[Path]:
    """Paths of the notebooks called ``names`` (file names, stems or paths; default: every
    ``notebooks/*.ipynb``, sorted)."""
    if not names:
        return sorted(NOTEBOOKS.glob("*.ipynb"))
    out = []
    for name in names:
        p = Path(name)
        candidates = [p, NOTEBOOKS / p.name, NOTEBOOKS / f"{p.name}.ipynb"]
        found = next((c for c in candidates if c.suffix == ".ipynb" and c.is_file()), None)
        if found is None:
            known = ", ".join(q.stem for q in sorted(NOTEBOOKS.glob("*.ipynb")))
            raise SystemExit(f"make_notebooks: no notebook {name!r}; known: {known}")
        out.append(found.resolve())
    return out


def kept(out) -> bool:
    """Whether :func:`clean_outputs` keeps an output: all but a widget view without a picture."""
    data = out.get("data", {})
    return WIDGET_VIEW not in data or "image/png" in data


def clean_outputs(outputs: list) -> list:
    """Outputs of one cell with widget views replaced by their saved pictures and object reprs
    (``<IPython.core.display.Image object>``) dropped from pictures (see module doc)."""
    kept_outputs = []
    for out in outputs:
        data = out.get("data", {})
        if not kept(out):
            continue
        if WIDGET_VIEW in data:
            out["data"] = {"image/png": data["image/png"], "text/plain": WIDGET_TEXT}
            out.get("metadata", {}).pop(WIDGET_VIEW, None)
        elif "image/png" in data and OBJECT_REPR.match("".join(data.get("text/plain", ""))):
            del data["text/plain"]
        kept_outputs.append(out)
    return kept_outputs


def clean(nb):
    """Strip a notebook (an ``nbformat`` node, changed in place and returned) to what is saved."""
    nb.metadata = type(nb.metadata)({k: nb.metadata[k] for k in NOTEBOOK_METADATA if k in nb.metadata})
    for cell in nb.cells:
        cell.metadata = type(cell.metadata)({k: cell.metadata[k] for k in CELL_METADATA if k in cell.metadata})
        if cell.cell_type == "code":
            cell.outputs = clean_outputs(cell.outputs)
    return nb


def problems(nb) -> list[str]:
    """What a saved notebook must not contain: errors, stderr text, widget views or widget state,
    object reprs, metadata beyond :data:`NOTEBOOK_METADATA` / :data:`CELL_METADATA`, code cells that did not run
    in order. Returns one line per problem (empty when the notebook is clean)."""
    found = [f"notebook metadata {k!r}" for k in nb.metadata if k not in NOTEBOOK_METADATA]
    count = 0
    for i, cell in enumerate(nb.cells):
        found += [f"cell {i}: metadata {k!r}" for k in cell.metadata if k not in CELL_METADATA]
        if cell.cell_type != "code":
            continue
        count += 1
        if cell.execution_count != count:
            found.append(f"cell {i}: execution count {cell.execution_count}, expected {count} (run top to bottom)")
        for out in cell.outputs:
            kind = out.get("output_type")
            if kind == "error":
                found.append(f"cell {i}: error {out.get('ename')}: {out.get('evalue')}")
            elif kind == "stream" and out.get("name") == "stderr":
                found.append(f"cell {i}: stderr {''.join(out.get('text', ''))[:200]!r}")
            elif WIDGET_VIEW in out.get("data", {}):
                found.append(f"cell {i}: a widget view (saved notebooks keep its picture only)")
            elif OBJECT_REPR.match("".join(out.get("data", {}).get("text/plain", ""))):
                found.append(f"cell {i}: an object repr {''.join(out['data']['text/plain'])!r}")
    return found


def source_hash(cell) -> str:
    """First 16 hex digits of the SHA-256 of a cell's source (a sidecar entry's ``source``)."""
    src = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
    return hashlib.sha256(src.encode("utf-8")).hexdigest()[:16]


def sidecar(nb, described: dict, name: str):
    """The sidecar of an executed notebook ``nb`` (before :func:`clean`), from the harvest's
    ``described`` (execution count as a string -> description); None when no output is a 3D view.

    Every widget view that :func:`clean` keeps as a picture gets an entry. A view that is not a
    cell's value (shown with ``display``), or whose widget is not the one the cell returned, is a
    picture: the harvest cannot tell what it is."""
    entries = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        saved = [out for out in cell.outputs if kept(out)]
        for j, out in enumerate(saved):
            if WIDGET_VIEW not in out.get("data", {}):
                continue
            d = described.get(str(out.get("execution_count"))) if out.get("output_type") == "execute_result" else None
            if d is None or d.get("model_id", out["data"][WIDGET_VIEW]["model_id"]) != out["data"][WIDGET_VIEW]["model_id"]:
                d = {"kind": "picture", "object": None, "reason": "the view is not the value of its cell"}
            entries.append({**d, "cell": i, "output": j, "source": source_hash(cell)})
    if not entries:
        return None
    return {"format": SIDECAR_FORMAT, "notebook": name, "outputs": entries}


def sidecar_path(path: Path) -> Path:
    """Where the sidecar of the notebook at ``path`` lives: ``notebooks/widgets/NAME.json``."""
    return path.parent / "widgets" / f"{path.stem}.json"


def execute(path: Path, timeout: int = 600):
    """Run the notebook at ``path`` in a fresh kernel (cwd ``notebooks/``, full settings); return the
    executed, cleaned ``nbformat`` node and its :func:`sidecar` (None without 3D views)."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    env = dict(os.environ)
    env.pop("PANDAS_NB_FAST", None)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    nb.cells.append(nbformat.v4.new_code_cell(HARVEST_CODE))
    NotebookClient(nb, timeout=timeout, kernel_name="python3",
                   extra_arguments=["--IPKernelApp.log_level=ERROR"],       # no start-up chatter
                   resources={"metadata": {"path": str(path.parent)}}).execute(env=env)
    harvest = nb.cells.pop()
    found = [o["data"][HARVEST_MIME] for o in harvest.outputs if HARVEST_MIME in o.get("data", {})]
    if len(found) != 1 or len(harvest.outputs) != 1:
        raise RuntimeError(f"{path.name}: the widget harvest did not answer: {harvest.outputs}")
    side = sidecar(nb, found[0], path.name)
    clean(nb)
    bad = [p for p in problems(nb) if "error" in p or "stderr" in p]
    if bad:
        raise RuntimeError(f"{path.name} is not clean, not saved:\n  " + "\n  ".join(bad))
    return nb, side


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="notebooks to regenerate (default: all in notebooks/)")
    parser.add_argument("--timeout", type=int, default=600, help="seconds one cell may take (default 600)")
    args = parser.parse_args(argv)
    import nbformat

    for path in notebook_paths(args.names):
        t0 = time.perf_counter()
        nb, side = execute(path, args.timeout)
        nbformat.validate(nb)
        nbformat.write(nb, path)
        target = sidecar_path(path)
        if side is None:
            target.unlink(missing_ok=True)
        else:
            target.parent.mkdir(exist_ok=True)
            target.write_text(json.dumps(side, indent=1, sort_keys=True, allow_nan=False) + "\n", encoding="utf-8")
        print(f"{path.relative_to(REPO)}: {time.perf_counter() - t0:.0f} s"
              + ("" if side is None else f", widget state {target.stat().st_size / 1e6:.2f} MB"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
