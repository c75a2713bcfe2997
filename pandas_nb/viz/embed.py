"""What a page without a kernel needs to show a displayed viewer: its widget state, and a player's frames.

The course website (``bash scripts/site.sh``) shows the notebooks' 3D views live: the page carries
each view's widget state, and the HTML widget manager with pythreejs' front end draws it, so the
mesh turns and zooms with the mouse without a kernel. ``scripts/make_notebooks.py`` runs
:func:`harvest` in each notebook's kernel after the last cell and writes what it finds to
``notebooks/widgets/NAME.json``.

- a *view* (:func:`~pandas_nb.viz.plot`, :func:`~pandas_nb.viz.plot_row`) needs nothing but its
  state: orbiting and zooming happen in the browser;
- a *player* (:class:`~pandas_nb.viz.InterpolationPlayer`) also carries its frames
  (:func:`player_frames`), which the site's JavaScript writes into the middle view's position
  buffer when the t slider or Play moves;
- a *picture* (:class:`~pandas_nb.viz.MaskEditor`, :class:`~pandas_nb.viz.PoseMixer`,
  :class:`~pandas_nb.viz.CodeExplorer`, any other widget) runs Python on every change: the page
  shows its saved picture, with the reason.

The viewers link their wireframe checkbox to the wireframe mesh in Python; :func:`describe` adds
the same links as ``jslink`` so that the checkbox works in the page too. Camera moves made through
pythreejs' ``exec_three_obj_method`` would not be in the state; the viewers keep their camera in
plain traits (position, quaternion, up), which it carries.
"""
from __future__ import annotations

import base64
import math

import numpy as np

#: mime type of the harvest's output (read by make_notebooks.py, never saved in a notebook)
HARVEST_MIME = "application/vnd.pandas-nb.embed+json"
#: bytes of float32 vertex frames embedded per player at most (the page blends between them)
FRAME_BUDGET = 1_500_000
KINDS = ("view", "player", "picture")
#: why a widget needs the kernel, by class name (anything else gets GENERIC_REASON)
KERNEL_REASONS = {
    "MaskEditor": "the mask editor computes the mask in Python",
    "PoseMixer": "the pose mixer decodes every choice with the model",
    "CodeExplorer": "the code explorer decodes every slider position with the model",
}
GENERIC_REASON = "this widget computes in Python"


def json_safe(value):
    """``value`` with every infinite or NaN float replaced by its repr (``"inf"``, ``"-inf"``,
    ``"nan"``), as the kernel sends it to the browser (JSON has no infinity; pythreejs reads these
    strings back as numbers), so that the state is valid JSON.

    >>> json_safe({"maxDistance": float("inf"), "near": [0.5, float("-inf")]})
    {'maxDistance': 'inf', 'near': [0.5, '-inf']}
    """
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def _b64(array) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def _wire_links(box, viewers):
    """``jslink`` a wireframe checkbox to each viewer's wireframe mesh (a link made in the browser,
    which a page without a kernel keeps; the viewers' own links run in Python)."""
    import ipywidgets as W

    return [W.jslink((box, "value"), (v.wire, "visible")) for v in viewers]


def player_frames(player, budget: int = FRAME_BUDGET) -> dict:
    """The frames of an :class:`~pandas_nb.viz.InterpolationPlayer` for a page without a kernel.

    At most ``budget`` bytes of float32 vertices: every frame of the player's grid when they fit,
    else evenly spaced ones, t = 0 and t = 1 included (the page blends linearly between them).
    Decodes the frames it needs (``player.frame``).

    Returns:
        dict: ``slider``, ``play``, ``attribute`` (model ids of the t slider, the Play widget and
        the middle view's position buffer), ``t`` (k values of t, increasing from 0 to 1),
        ``shape`` ([k, n]), ``frames`` (base64 of (k, n, 3) float32 little-endian vertices),
        ``faces`` (base64 of (m, 3) int32 little-endian faces when the view draws per-face colours
        from unrolled corners, three per face; None when its buffer holds the n vertices).

    Raises:
        ValueError: when the middle view is smooth-shaded (its normals would have to be recomputed
            in the page), or ``budget`` is not positive.
    """
    if budget <= 0:
        raise ValueError(f"player_frames: budget must be a positive number of bytes, got {budget}")
    v = player.viewer
    if not v.shading.flat:
        raise ValueError("player_frames: the middle view is smooth-shaded (flat=False); only flat views embed")
    K = len(player.ts)
    count = int(max(2, min(K, budget // (v.V.size * 4))))
    ks = np.unique(np.round(np.linspace(0, K - 1, count)).astype(int))
    frames = np.stack([player.frame(k) for k in ks]).astype("<f4")
    return {
        "slider": player.t_slider.model_id,
        "play": player.play.model_id,
        "attribute": v.position_attribute.model_id,
        "t": [float(t) for t in player.ts[ks]],
        "shape": [int(len(ks)), int(len(v.V))],
        "frames": _b64(frames),
        "faces": _b64(v.F.astype("<i4")) if v.colors_on == "faces" else None,
    }


def describe(obj, budget: int = FRAME_BUDGET) -> dict:
    """What a page without a kernel needs to show ``obj``, a displayed :mod:`pandas_nb.viz` object.

    Returns:
        dict: ``kind`` (one of :data:`KINDS`), ``object`` (the class name); for a view or a player
        also ``model_id`` (the displayed widget) and ``state`` (the widget state of it and all it
        refers to, with the links between them: ``ipywidgets.embed.dependency_state``); for a
        player ``player`` (:func:`player_frames`); for a picture the ``reason`` it needs a kernel.
    """
    from ipywidgets.embed import dependency_state

    from .player import InterpolationPlayer
    from .viewer import Row, Viewer

    name = type(obj).__name__
    if isinstance(obj, InterpolationPlayer):
        if not obj.viewer.shading.flat:
            return {"kind": "picture", "object": name, "reason": "its smooth shading is recomputed in Python"}
        _wire_links(obj.row.wireframe_box, obj.row.viewers)
        out = {"kind": "player", "object": name, "player": player_frames(obj, budget)}
    elif isinstance(obj, Row):
        _wire_links(obj.wireframe_box, obj.viewers)
        out = {"kind": "view", "object": name}
    elif isinstance(obj, Viewer):
        if obj.widget is not obj.renderer:           # the view has its wireframe checkbox
            _wire_links(obj.wireframe_box, [obj])
        out = {"kind": "view", "object": name}
    else:
        return {"kind": "picture", "object": name, "reason": KERNEL_REASONS.get(name, GENERIC_REASON)}
    out["model_id"] = obj.widget.model_id
    out["state"] = json_safe(dependency_state([obj.widget], drop_defaults=True))
    return out


def harvest(out_history) -> None:
    """Display (as :data:`HARVEST_MIME`) :func:`describe` of every value in ``out_history`` (IPython's
    ``Out``: execution count -> the object a cell returned) that is shown as a widget: an
    ipywidget, or an object with a ``widget`` attribute that is one (the :mod:`pandas_nb.viz`
    viewers). Keys are the execution counts, as strings."""
    import ipywidgets as W
    from IPython.display import display

    found = {}
    for n, obj in out_history.items():
        if isinstance(obj, W.Widget) or isinstance(getattr(obj, "widget", None), W.Widget):
            found[str(n)] = describe(obj)
    display({HARVEST_MIME: found}, raw=True)
