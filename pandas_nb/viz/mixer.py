"""Pose mixer: one dropdown per region picks a target pose; the mixed shape updates live.

The widget knows nothing about the model: it calls ``mix(assignment)`` with a dict
``region name -> target name or None`` (None: the region keeps the source pose) and shows the
returned (n, 3) vertices. With PaNDaS, ``mix`` builds z_new,j = sum_i M_i,j z_i from the region
masks M_i and the codes z_i of the chosen targets, then decodes.
"""
from __future__ import annotations

from .options import VIEWER_OPTIONS, split_options
from .viewer import Viewer, check_mesh, returned_vertices, widget_bundle

SOURCE = "(source)"


class PoseMixer:
    """Mix poses region by region.

    Args:
        V: (n, 3) source vertices; F: (m, 3) faces.
        mix: callable ``dict region -> target name | None  ->  (n, 3)``.
        regions: list of region names (one dropdown each).
        targets: list of target pose names offered in every dropdown.
        c: colours of the mixed shape (e.g. (n,) region labels), see :func:`pandas_nb.viz.plot`.
        initial: optional dict region -> target name to start from.
        **view: options of :func:`pandas_nb.viz.plot` (``title``, of the saved picture, defaults to
            ``"mixed pose"``; ``static_fallback`` to False).

    Attributes:
        dropdowns: dict region -> ``Dropdown``; viewer; widget; assignment (current dict);
        vertices: (n, 3) the mixed shape shown.
    """

    def __init__(self, V, F, mix, regions, targets, *, c=None, initial=None, **view):
        import ipywidgets as W

        self.V, self.F = check_mesh(V, F)
        if not callable(mix):
            raise ValueError("mix must be a callable dict(region -> target or None) -> (n, 3)")
        regions, targets = list(regions), list(targets)
        if not regions or not targets:
            raise ValueError("PoseMixer needs at least one region and one target")
        if len(set(regions)) != len(regions) or len(set(targets)) != len(targets):
            raise ValueError("region names and target names must be unique")
        initial = dict(initial or {})
        bad = {r: t for r, t in initial.items() if r not in regions or (t is not None and t not in targets)}
        if bad:
            raise ValueError(f"initial assignment {bad} names unknown regions or targets")
        self.mix = mix
        self.viewer = Viewer(self.V, self.F, c, **split_options(view, VIEWER_OPTIONS, "PoseMixer", title="mixed pose",
                                                                static_fallback=False))
        self.dropdowns = {
            r: W.Dropdown(options=[SOURCE, *targets], value=initial.get(r) or SOURCE, description=r,
                          style={"description_width": "initial"})
            for r in regions}
        for d in self.dropdowns.values():
            d.observe(self._on_change, names="value")
        self.status = W.HTML()
        self.widget = W.HBox([self.viewer.widget, W.VBox([*self.dropdowns.values(), self.status])])
        self.widget.add_class("pandas-nb-pose-mixer")     # CSS hook (the browser test finds widgets by it)
        self._apply()

    @property
    def assignment(self):
        """dict region -> target name, or None where the region keeps the source pose."""
        return {r: (None if d.value == SOURCE else d.value) for r, d in self.dropdowns.items()}

    def set(self, **assignment):
        """Set dropdowns from keyword arguments region=target (None for the source)."""
        for r, t in assignment.items():
            if r not in self.dropdowns:
                raise ValueError(f"unknown region {r!r}; regions are {list(self.dropdowns)}")
            self.dropdowns[r].value = SOURCE if t is None else t

    def _apply(self):
        X = returned_vertices(self.mix(self.assignment), self.V, "mix")
        self.vertices = X
        self.viewer.update(vertices=X)
        chosen = ", ".join(f"{r}: {t}" for r, t in self.assignment.items() if t) or "all source"
        self.status.value = f"<small>{chosen}</small>"

    def _on_change(self, change):
        self._apply()

    def _repr_mimebundle_(self, **kwargs):
        return widget_bundle(self.widget, [self.viewer], titles=[self.viewer.title], **kwargs)
