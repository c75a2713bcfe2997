"""Page side of the widget sidecars: put a notebook's saved widget state back into a copy of it.

``scripts/make_notebooks.py`` saves each notebook with a picture in place of every 3D view, and
writes the views' widget state to ``notebooks/widgets/NAME.json`` (see its module doc and
:mod:`pandas_nb.viz.embed`). :func:`merge` undoes the first for the website: a live output gets its
widget view back and its state goes into the notebook's ``widgets`` metadata, which myst-nb writes
into the page; a player's frames follow it as a JSON script that the site's JavaScript
(``_static/pandas-nb-widgets.js``) plays. Every other 3D output keeps its picture, with a line
(``<p class="pandas-nb-note">``) saying why.
"""
from __future__ import annotations

import json

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"
NOTE_CLASS = "pandas-nb-note"
PLAYER_CLASS = "pandas-nb-player-frames"


def _html(html: str) -> dict:
    return {"output_type": "display_data", "metadata": {}, "data": {"text/html": html}}


def merge(nb, side, *, picture_text: str, source_hash, sidecar_format: int) -> list:
    """Put the sidecar ``side`` (a dict; None when the notebook has none) into ``nb``, a copy of a
    saved notebook (a dict or ``nbformat`` node, changed in place).

    Args:
        nb: the notebook; its 3D outputs are those whose ``text/plain`` is ``picture_text``.
        side: the sidecar: ``{"format": sidecar_format, "outputs": [entry, ...]}``, each entry with
            ``cell``, ``output`` (indices in the saved notebook), ``source`` (``source_hash`` of the
            cell it was made from) and what :func:`pandas_nb.viz.embed.describe` returned.
        picture_text: the ``text/plain`` that ``make_notebooks.py`` writes beside a view's picture.
        source_hash: callable cell -> str; an entry whose ``source`` differs is stale (not used).
        sidecar_format: the format number this reader understands.

    Returns:
        one dict per 3D output: ``cell``, ``output``, ``shown`` (``"view"``, ``"player"`` or
        ``"picture"``) and ``why`` (the reason for a picture, else None).

    Raises:
        ValueError: a sidecar of another format.
    """
    if side is not None and side.get("format") != sidecar_format:
        raise ValueError(f"widget sidecar of format {side.get('format')!r}, expected {sidecar_format}")
    by_key = {(e["cell"], e["output"]): e for e in (side or {}).get("outputs", [])}
    state, report = {}, []
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "code":
            continue
        outputs = []
        for j, out in enumerate(cell.get("outputs", [])):
            outputs.append(out)
            if "".join(out.get("data", {}).get("text/plain", "")) != picture_text:
                continue
            e = by_key.get((i, j))
            if e is None:
                why = ("the site was built without this view's widget state "
                       "(scripts/make_notebooks.py writes it to notebooks/widgets/)")
            elif e["source"] != source_hash(cell):
                why = "the widget state in notebooks/widgets/ is older than this cell (run scripts/make_notebooks.py)"
            elif e["kind"] == "picture":
                why = f"{e['reason']}, so this view needs a running kernel: run the notebook to use it"
            else:
                why = None
            if why is not None:
                outputs.append(_html(f'<p class="{NOTE_CLASS}">Saved picture: {why}.</p>'))
                report.append({"cell": i, "output": j, "shown": "picture", "why": why})
                continue
            out["data"] = {WIDGET_VIEW: {"model_id": e["model_id"], "version_major": 2, "version_minor": 0},
                           "text/plain": picture_text}
            state.update(e["state"])
            if e["kind"] == "player":
                body = json.dumps(e["player"]).replace("</", "<\\/")
                outputs.append(_html(f'<script type="application/json" class="{PLAYER_CLASS}">{body}</script>'))
            report.append({"cell": i, "output": j, "shown": e["kind"], "why": None})
        cell["outputs"] = outputs
    if state:
        nb["metadata"]["widgets"] = {WIDGET_STATE: {"state": state, "version_major": 2, "version_minor": 0}}
    return report
