"""The interactive :class:`MaskEditor`: parts by checkbox, a geodesic ball by double-clicking a
point, a soft falloff, shown as colour on the mesh.

The maths is :mod:`pandas_nb.masks` (one definition in the package): the ball's weights are
:func:`pandas_nb.masks.falloff_weights` of the geodesic distance (smoothstep profile),

    m(d) = 1 for d <= r,   1 - smoothstep((d - r) / w) for r < d < r + w,   0 for d >= r + w,

(w = 0 gives the binary ball of the paper), the per-face mask is
:func:`pandas_nb.masks.vertex_to_face_mask` with the ``"mean"`` rule, which is also what
``python -m pandas_nb interpolate --mask MASK.npy`` reads back (:func:`pandas_nb.masks.load_mask`).
The edited vertex mask is the union (pointwise max) of the selected parts
(:func:`pandas_nb.masks.vertex_mask_from_parts`) and the ball; a mask
loaded from a file (:meth:`MaskEditor.load_mask`) joins the union on the faces. The distances
come from :class:`pandas_nb.masks.GeodesicDistance`, which factors the heat method once per mesh
and caches one distance field per picked vertex (what a slider needs).
"""
from __future__ import annotations

import numpy as np

from ..masks import GeodesicDistance, falloff_weights, mask_from_array, vertex_mask_from_parts, vertex_to_face_mask
from ..mesh import bounding_box_diagonal
from .options import VIEWER_OPTIONS, split_options
from .viewer import Viewer, check_mesh, widget_bundle

__all__ = ["MaskEditor", "mask_colors"]


def mask_colors(mask, base=(0.82, 0.82, 0.82), high=(0.86, 0.18, 0.16)):
    """(k, 3) float32 colours blending ``base`` (mask 0) to ``high`` (mask 1)."""
    m = np.clip(np.asarray(mask, dtype=np.float64), 0, 1)[:, None]
    return ((1 - m) * np.asarray(base) + m * np.asarray(high)).astype(np.float32)


class MaskEditor:
    """Paint a mask: parts by checkbox, a geodesic ball by double-clicking a point, soft falloff.

    Args:
        V: (n, 3) vertices; F: (m, 3) faces.
        labels: optional (n,) integer part label per vertex.
        part_names: names of the parts (label i is ``part_names[i]``); default ``part 0``, ...
        radius: initial ball radius (default 15% of the bounding-box diagonal).
        falloff: initial falloff width (default 0).
        center: initial ball centre vertex or None (no ball until one is picked).
        geodesic: ``"heat"`` or ``"exact"`` (see :class:`pandas_nb.masks.GeodesicDistance`).
        **view: options of :func:`pandas_nb.viz.plot` (``title``, of the saved picture, defaults to
            ``"painted mask (red: M = 1)"``; ``controls`` and ``static_fallback`` to False).

    Attributes:
        mask_vertices: (n,) float64 in [0, 1], the mask shown on the vertices.
        mask_faces: (m,) float64 in [0, 1], what the model and the CLI take.
        viewer: the :class:`~pandas_nb.viz.Viewer` (mask shown as colour).
        part_boxes, radius_slider, falloff_slider, ball_box, loaded_box, picker: the controls
        (``loaded_box`` is hidden until a mask is loaded).
        widget: the whole editor.
    """

    def __init__(self, V, F, labels=None, part_names=None, *, radius=None, falloff=0.0, center=None,
                 geodesic="heat", **view):
        import ipywidgets as W
        import pythreejs as p3

        self.V, self.F = check_mesh(V, F)
        n = len(self.V)
        if labels is not None:
            labels = np.asarray(labels)
            if labels.shape != (n,):
                raise ValueError(f"labels must have shape ({n},), got {labels.shape}")
            n_parts = int(labels.max()) + 1
            if part_names is None:
                part_names = [f"part {i}" for i in range(n_parts)]
            if len(part_names) < n_parts:
                raise ValueError(f"{len(part_names)} part names for labels up to {n_parts - 1}")
        elif part_names is not None:
            raise ValueError("part_names given without labels")
        self.labels = labels
        self.part_names = list(part_names) if part_names is not None else []
        self.geodesic = GeodesicDistance(self.V, self.F, method=geodesic)
        diag = bounding_box_diagonal(self.V)
        self.center = None if center is None else int(center)
        self._callbacks = []

        self.viewer = Viewer(self.V, self.F, mask_colors(np.zeros(n)), **split_options(
            view, VIEWER_OPTIONS, "MaskEditor", title="painted mask (red: M = 1)", controls=False,
            static_fallback=False))
        self.part_boxes = [W.Checkbox(value=False, description=name, indent=False,
                                      layout=W.Layout(width="auto"))
                           for name in self.part_names]
        self.ball_box = W.Checkbox(value=True, description="ball (double-click the mesh)", indent=False)
        r0 = 0.15 * diag if radius is None else float(radius)
        if not r0 > 0:
            raise ValueError(f"radius must be > 0, got {r0}")
        self.radius_slider = W.FloatSlider(value=r0, min=round(diag / 200, 6), max=round(0.6 * diag, 6),
                                           step=round(diag / 200, 6), description="radius",
                                           continuous_update=True, readout_format=".3f")
        self.falloff_slider = W.FloatSlider(value=float(falloff), min=0.0, max=round(0.4 * diag, 6),
                                            step=round(diag / 200, 6), description="falloff",
                                            continuous_update=True, readout_format=".3f")
        self.loaded = None
        self.loaded_box = W.Checkbox(value=False, description="loaded mask", indent=False,
                                     layout=W.Layout(display="none"))
        self.status = W.HTML()
        self.picker = p3.Picker(controlling=self.viewer.mesh, event="dblclick")
        self.viewer.renderer.controls = list(self.viewer.renderer.controls) + [self.picker]
        self.picker.observe(self._on_pick, names=["point"])
        for w in [*self.part_boxes, self.ball_box, self.radius_slider, self.falloff_slider, self.loaded_box]:
            w.observe(self._on_control, names="value")
        columns = 3 if len(self.part_boxes) > 6 else 1
        parts = W.GridBox(self.part_boxes, layout=W.Layout(
            grid_template_columns=f"repeat({columns}, max-content)", grid_gap="0px 12px"))
        controls = W.VBox([W.HTML("<b>parts</b>"), parts, self.ball_box,
                           self.radius_slider, self.falloff_slider, self.loaded_box, self.status])
        self.widget = W.HBox([self.viewer.widget, controls])
        self.widget.add_class("pandas-nb-mask-editor")     # CSS hook (the browser test finds widgets by it)
        self._recompute()

    # -- maths ----------------------------------------------------------------------------
    @property
    def selected_parts(self):
        """List of selected part ids."""
        return [i for i, b in enumerate(self.part_boxes) if b.value]

    def _recompute(self):
        n = len(self.V)
        m = np.zeros(n)
        if self.labels is not None and self.selected_parts:
            m = vertex_mask_from_parts(self.labels, [self.part_names[i] for i in self.selected_parts],
                                       self.part_names)
        if self.ball_box.value and self.center is not None:
            ball = falloff_weights(self.geodesic(self.center), self.radius_slider.value,
                                   self.falloff_slider.value, profile="smoothstep")
            m = np.maximum(m, ball)
        faces = vertex_to_face_mask(self.F, m, rule="mean")
        if self.loaded is not None and self.loaded_box.value:
            faces = np.maximum(faces, self.loaded)
            shown = np.zeros(n)
            np.maximum.at(shown, self.F.ravel(), np.repeat(self.loaded, 3))
            m = np.maximum(m, shown)
        self.mask_vertices = m
        self.mask_faces = faces
        self.viewer.update(colors=mask_colors(m))
        centre = "none" if self.center is None else f"vertex {self.center}"
        self.status.value = (f"ball centre: {centre}; mask covers {100 * self.mask_faces.mean():.1f}% "
                             f"of faces (mean value)")
        for cb in self._callbacks:
            cb(self)

    def _on_control(self, change):
        self._recompute()

    def _on_pick(self, change):
        face = int(self.picker.faceIndex)
        if face < 0 or face >= len(self.F):
            return
        corners = self.F[face]
        p = np.asarray(self.picker.point, dtype=np.float64) + self.viewer.offset    # scene -> mesh
        self.set_center(int(corners[np.argmin(np.linalg.norm(self.V[corners] - p, axis=1))]))

    # -- API ------------------------------------------------------------------------------
    def set_center(self, vertex):
        """Put the ball's centre on vertex index ``vertex`` (what a double-click does)."""
        vertex = int(vertex)
        if not 0 <= vertex < len(self.V):
            raise ValueError(f"vertex {vertex} is outside 0..{len(self.V) - 1}")
        self.center = vertex
        self._recompute()

    def select_parts(self, names):
        """Tick exactly the parts named in ``names`` (list of part names)."""
        unknown = set(names) - set(self.part_names)
        if unknown:
            raise ValueError(f"unknown part names {sorted(unknown)}; parts are {self.part_names}")
        for b, name in zip(self.part_boxes, self.part_names):
            b.unobserve(self._on_control, names="value")
            b.value = name in names
            b.observe(self._on_control, names="value")
        self._recompute()

    def load_mask(self, mask, name="loaded mask"):
        """Add a saved mask to the union: an (m,) per-face or (n,) per-vertex array in [0, 1]
        (:func:`pandas_nb.masks.mask_from_array`). It acts on the faces as it is; a vertex shows
        the largest value of its faces. The ``loaded_box`` checkbox (shown from now on) turns it
        off and on."""
        self.loaded = mask_from_array(mask, self.F, len(self.V))
        self.loaded_box.unobserve(self._on_control, names="value")
        self.loaded_box.description = str(name)
        self.loaded_box.value = True
        self.loaded_box.layout.display = None
        self.loaded_box.observe(self._on_control, names="value")
        self._recompute()

    def on_change(self, callback):
        """Call ``callback(editor)`` after every change of the mask."""
        self._callbacks.append(callback)

    def drive(self, interpolator, player=None):
        """Make this editor's mask the mask of ``interpolator``, now and after every change, and
        refresh ``player`` (an :class:`~pandas_nb.viz.InterpolationPlayer` that plays it).

        Args:
            interpolator: anything with a settable per-face ``mask`` attribute, e.g. a
                :class:`pandas_nb.interpolate.Interpolator` (its ``frame`` then decodes under the
                painted mask).
            player: optional player whose decoder reads ``interpolator``; its cached frames are
                dropped and the current frame decoded again on every change
                (:meth:`~pandas_nb.viz.InterpolationPlayer.refresh`).
        """
        if not hasattr(interpolator, "mask"):
            raise ValueError(f"drive: {type(interpolator).__name__} has no 'mask' attribute "
                             "(expected a pandas_nb.interpolate.Interpolator)")
        if player is not None and not callable(getattr(player, "refresh", None)):
            raise ValueError(f"drive: player {type(player).__name__} has no refresh() method "
                             "(expected a pandas_nb.viz.InterpolationPlayer)")

        def apply(editor):
            interpolator.mask = editor.mask_faces
            if player is not None:
                player.refresh()

        apply(self)
        self.on_change(apply)

    def save(self, path):
        """Save the per-face mask, (m,) float32, as .npy (what the interpolate CLI takes)."""
        path = str(path)
        if not path.endswith(".npy"):
            raise ValueError(f"mask files are .npy, got {path!r}")
        np.save(path, self.mask_faces.astype(np.float32))
        return path

    def _repr_mimebundle_(self, **kwargs):
        return widget_bundle(self.widget, [self.viewer], titles=[self.viewer.title], **kwargs)
