"""pythreejs mesh viewers in the shape of meshplot: ``plot(V, F, c)`` returns a handle whose
``update(vertices=, colors=)`` rewrites the geometry buffers in place.

One :class:`Viewer` owns one ``BufferGeometry``. With per-vertex colours the geometry is indexed
(positions (n, 3), index (3m,)); with per-face colours it is unrolled (positions (3m, 3), three
corners per face) because WebGL colours corners, not faces. ``update`` always assigns a new array
of the same shape to the *same* ``BufferAttribute`` widget, so the browser keeps its objects and
only uploads the bytes.

Views side by side (:func:`plot_row`) share one camera object, so orbiting one view moves all.

The scene is shifted so that the point the camera looks at (the bounding-box centre) is the
origin: the meshes sit at ``position = -offset``, the camera orbits around (0, 0, 0). three.js'
``OrbitControls`` turns the camera towards the origin when it is created in the browser (its
constructor calls ``update()`` before the widget's ``target`` arrives), so a camera aimed at
any other point would first show the mesh off-centre, until the first drag.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..mesh import as_mesh_arrays, vertex_normals
from .camera import fit_camera, look_at_quaternion
from .colors import resolve_colors
from .options import VIEWER_OPTIONS, Coloring, split_options
from .static import render, render_row


def check_mesh(V, F):
    """Validate (n, 3) vertices and (m, 3) faces; return float64 and int64 copies.

    The checks are :func:`pandas_nb.mesh.as_mesh_arrays` (shapes, dtypes, NaN/inf, index range).

    Raises:
        ValueError: naming the problem.
    """
    V, F = as_mesh_arrays(V, F)
    return V.copy(), F.copy()


def returned_vertices(X, V, what: str) -> np.ndarray:
    """``X`` as float64, checked to have the shape of the shown vertices ``V`` (n, 3): what a
    callback (a decoder, a mixer) returned for a widget to show. ``what`` names it in the error."""
    X = np.asarray(X, dtype=np.float64)
    if X.shape != V.shape:
        raise ValueError(f"{what} returned shape {X.shape}, expected {V.shape}")
    return X


class Viewer:
    """Handle on one interactive 3D view of a triangle mesh. Build it with :func:`plot`.

    Args:
        V: (n, 3) vertices; F: (m, 3) faces; c: colours (see :func:`plot`).
        **options: the options of :func:`plot`, as keywords or groups (:mod:`pandas_nb.viz.options`).

    Attributes:
        widget: the ipywidget to display (``Renderer``, or a ``VBox`` with a wireframe checkbox).
        renderer, scene, camera, controls, mesh, wire: the pythreejs objects.
        geometry: the ``BufferGeometry``; ``geometry.attributes['position']`` is rewritten by
            :meth:`update`, ``'color'`` too.
        V: (n, 3) float64 vertices currently shown; F: (m, 3) int64 faces.
        offset: (3,) float64, the scene's shift: a point p of the mesh is drawn (and picked) at
            ``p - offset``.
        colors_on: ``"vertices"`` or ``"faces"`` (fixed at construction).
        coloring, shading, view, panel: the options (:mod:`pandas_nb.viz.options`); ``view.camera``
            is the camera in use.
    """

    def __init__(self, V, F, c=None, **options):
        import ipywidgets as W
        import pythreejs as p3

        o = split_options(options, VIEWER_OPTIONS, "plot")
        co, sh, view, panel = o["coloring"], o["shading"], o["view"], o["panel"]
        self.V, self.F = check_mesh(V, F)
        self.coloring, self.shading, self.panel = co, sh, replace(
            panel, title=None if panel.title is None else str(panel.title))
        cols = resolve_colors(c, len(self.V), len(self.F), co.cmap, co.vmin, co.vmax, co.on)
        self.colors_on = cols.on
        self._rgb = cols.rgb

        attrs = {
            "position": p3.BufferAttribute(array=self._positions(self.V), normalized=False),
            "color": p3.BufferAttribute(array=self._corner_colors(cols.rgb), normalized=False),
        }
        if self.colors_on == "vertices":
            attrs["index"] = p3.BufferAttribute(
                array=self.F.astype(np.uint32).ravel(), normalized=False)
        if not sh.flat:
            attrs["normal"] = p3.BufferAttribute(array=self._normals(self.V), normalized=False)
        self.geometry = p3.BufferGeometry(attributes=attrs)
        material = p3.MeshStandardMaterial(
            vertexColors="VertexColors", flatShading=bool(sh.flat), side="DoubleSide",
            roughness=0.8, metalness=0.0, polygonOffset=True, polygonOffsetFactor=1,
            polygonOffsetUnits=1)
        camera = view.camera
        if camera is None:
            camera = make_camera(self.V, panel.width / panel.height, elev=view.elev, azim=view.azim, fov=view.fov)
        self.camera = camera
        self.view = replace(view, camera=camera)
        self.offset = np.asarray(camera._pandas_target, dtype=np.float64)
        shift = tuple(float(x) for x in -self.offset)
        self.mesh = p3.Mesh(geometry=self.geometry, material=material, position=shift)
        self.wire = p3.Mesh(geometry=self.geometry, visible=bool(sh.wireframe), position=shift,
                            material=p3.MeshBasicMaterial(color=sh.wire_color, wireframe=True))
        # hemisphere lights only: pythreejs 2.4.2's DirectionalLight and PointLight log
        # "Error setting state: t.on is not a function" in the browser (their shadow/target models)
        lights = [p3.AmbientLight(color="#ffffff", intensity=0.3),
                  p3.HemisphereLight(color="#ffffff", groundColor="#303030", position=[0.4, 1.0, 0.7],
                                     intensity=0.9)]
        self.scene = p3.Scene(children=[self.mesh, self.wire, *lights], background=sh.background)
        self.controls = p3.OrbitControls(controlling=camera, target=[0.0, 0.0, 0.0])
        width, height = int(panel.width), int(panel.height)
        self.renderer = p3.Renderer(camera=camera, scene=self.scene, controls=[self.controls],
                                    width=width, height=height, antialias=True,
                                    layout=W.Layout(width=f"{width}px", height=f"{height}px"))
        self.wireframe_box = W.Checkbox(value=bool(sh.wireframe), description="wireframe", indent=False)
        W.link((self.wireframe_box, "value"), (self.wire, "visible"))
        self.widget = W.VBox([self.renderer, self.wireframe_box]) if panel.controls else self.renderer

    @property
    def title(self):
        """The title of the saved picture (``panel.title``), or None."""
        return self.panel.title

    # -- buffers -----------------------------------------------------------------------------
    def _positions(self, V):
        P = V if self.colors_on == "vertices" else V[self.F].reshape(-1, 3)
        return np.ascontiguousarray(P, dtype=np.float32)

    def _normals(self, V):
        N = vertex_normals(V, self.F).astype(np.float32)
        return N if self.colors_on == "vertices" else np.ascontiguousarray(N[self.F].reshape(-1, 3))

    def _corner_colors(self, rgb):
        return rgb if self.colors_on == "vertices" else np.ascontiguousarray(np.repeat(rgb, 3, axis=0))

    @property
    def position_attribute(self):
        """The ``BufferAttribute`` holding positions (the same object for the viewer's lifetime)."""
        return self.geometry.attributes["position"]

    @property
    def color_attribute(self):
        """The ``BufferAttribute`` holding corner colours (same object for the viewer's lifetime)."""
        return self.geometry.attributes["color"]

    def update(self, vertices=None, colors=None):
        """Rewrite positions and/or colours in place (no new widgets).

        Args:
            vertices: (n, 3) new vertex positions (same n as at construction).
            colors: anything :func:`~pandas_nb.viz.colors.resolve_colors` takes; it must land on
                the same element kind (vertices or faces) as at construction.
        """
        if vertices is not None:
            V = np.asarray(vertices, dtype=np.float64)
            if V.shape != self.V.shape:
                raise ValueError(f"vertices must have shape {self.V.shape}, got {V.shape}")
            if not np.all(np.isfinite(V)):
                raise ValueError("vertices contain NaN or inf")
            self.V = V
            with self.geometry.hold_sync():
                self.position_attribute.array = self._positions(V)
                if not self.shading.flat:
                    self.geometry.attributes["normal"].array = self._normals(V)
        if colors is not None:
            co = self.coloring
            cols = resolve_colors(colors, len(self.V), len(self.F), co.cmap, co.vmin, co.vmax, on=self.colors_on)
            self._rgb = cols.rgb
            self.color_attribute.array = self._corner_colors(cols.rgb)

    @property
    def rgb(self):
        """(n, 3) or (m, 3) float32 colours currently shown (per ``colors_on``)."""
        return self._rgb

    def set_wireframe(self, on):
        """Show or hide the wireframe overlay."""
        self.wireframe_box.value = bool(on)

    def to_png(self, **options):
        """PNG bytes of the current state by the static renderer (same view direction and shading);
        ``options`` as for :func:`~pandas_nb.viz.static.render` (e.g. ``size``, ``title``)."""
        return render(self.V, self.F, self._rgb, **{
            "coloring": Coloring(on=self.colors_on), "view": self.view,
            "shading": replace(self.shading, wireframe=self.wire.visible), **options})

    def _repr_mimebundle_(self, **kwargs):
        return widget_bundle(self.widget, [self] if self.panel.static_fallback else [],
                             titles=None if self.title is None else [self.title], **kwargs)


def widget_bundle(widget, viewers, titles=None, picture=None, **kwargs):
    """Mime bundle of ``widget`` plus, when ``viewers`` is not empty, an ``image/png`` picture of them
    side by side (with ``titles``), so a notebook saved with outputs shows a picture where no
    widget manager runs. ``picture`` (PNG bytes) is used instead when given (a player's filmstrip)."""
    import base64

    bundle = widget._repr_mimebundle_(**kwargs)
    if picture is not None:
        bundle = dict(bundle)
        bundle["image/png"] = base64.b64encode(picture).decode("ascii")
    elif viewers:
        png = render_row([(v.V, v.F, v.rgb) for v in viewers],
                         ons=[v.colors_on for v in viewers], view=viewers[0].view, size=(3.0, 3.0), titles=titles)
        bundle = dict(bundle)
        bundle["image/png"] = base64.b64encode(png).decode("ascii")
    return bundle


def make_camera(V, aspect=1.0, elev=15.0, azim=30.0, fov=30.0):
    """A pythreejs ``PerspectiveCamera`` fitted to the bounding box of (n, 3) points ``V``.

    The camera looks at the origin of a scene shifted by the fitted target (the bounding-box
    centre, see the module docstring). That target is kept on the camera as
    ``camera._pandas_target`` (the viewers' ``offset``) and the fit in the coordinates of ``V`` as
    ``camera._pandas_fit``, so that viewers sharing the camera shift their meshes alike.
    """
    import pythreejs as p3

    fit = fit_camera(V, fov=fov, aspect=aspect, elev=elev, azim=azim)
    position = fit.position - fit.target
    # the orientation is set here too, for the first frame before the controls update it
    quat = look_at_quaternion(position, np.zeros(3), fit.up)
    cam = p3.PerspectiveCamera(position=position.tolist(), up=fit.up.tolist(), fov=fit.fov,
                               aspect=fit.aspect, near=fit.near, far=fit.far,
                               quaternion=quat.tolist())
    cam._pandas_target = fit.target
    cam._pandas_fit = fit
    return cam


def plot(V, F, c=None, **options):
    """Show a triangle mesh in an interactive 3D view (meshplot's shape).

    Args:
        V: (n, 3) vertex positions (any real dtype; stored float64, sent float32).
        F: (m, 3) integer faces.
        c: colours, chosen by shape: None, one colour, (n,) or (m,) scalars through ``cmap``,
            (n, 3) or (m, 3) RGB in [0, 1] (see :mod:`pandas_nb.viz.colors`).
        **options: ``cmap`` ("viridis"), ``vmin``, ``vmax``, ``on``; ``flat`` (True), ``wireframe``
            (False), ``wire_color``, ``background``; ``elev``, ``azim``, ``fov``, ``camera`` (share
            one); ``width``, ``height``, ``controls`` (show the wireframe checkbox),
            ``static_fallback`` (PNG in the saved output), ``title`` (the saved picture's title);
            or their groups ``coloring=``, ``shading=``, ``view=``, ``panel=``
            (:mod:`pandas_nb.viz.options`).

    Returns:
        :class:`Viewer`; display it (last expression of a cell) and call ``.update(...)``.
    """
    return Viewer(V, F, c, **options)


class Row:
    """Viewers side by side with one shared camera. Build it with :func:`plot_row`.

    Attributes:
        viewers: list of :class:`Viewer`.
        camera: the shared ``PerspectiveCamera``.
        widget: ``HBox`` of titled views.
    """

    def __init__(self, meshes, titles=None, link_cameras=True, static_fallback=True, **options):
        import ipywidgets as W

        meshes = [tuple(m) for m in meshes]
        if not meshes:
            raise ValueError("plot_row needs at least one mesh")
        for m in meshes:
            if len(m) not in (2, 3):
                raise ValueError("each mesh is (V, F) or (V, F, c)")
        if titles is not None and len(titles) != len(meshes):
            raise ValueError(f"{len(titles)} titles for {len(meshes)} meshes")
        o = split_options(options, VIEWER_OPTIONS, "plot_row", width=300, height=300)
        view, panel = o["view"], replace(o["panel"], controls=False, static_fallback=False)
        camera = None
        if link_cameras:
            allV = np.concatenate([check_mesh(m[0], m[1])[0] for m in meshes])
            camera = make_camera(allV, panel.width / panel.height, elev=view.elev, azim=view.azim, fov=view.fov)
            view = replace(view, camera=camera)
        self.camera = camera
        self.viewers = [Viewer(m[0], m[1], m[2] if len(m) == 3 else None, coloring=o["coloring"],
                               shading=o["shading"], view=view, panel=panel) for m in meshes]
        self.static_fallback = bool(static_fallback)
        self.titles = None if titles is None else list(titles)
        boxes = []
        for i, v in enumerate(self.viewers):
            label = W.HTML(f"<b>{titles[i]}</b>") if titles is not None else W.HTML("")
            boxes.append(W.VBox([label, v.renderer]))
        self.wireframe_box = W.Checkbox(value=self.viewers[0].wire.visible, description="wireframe",
                                        indent=False)
        for v in self.viewers:
            W.link((self.wireframe_box, "value"), (v.wire, "visible"))
        self.widget = W.VBox([W.HBox(boxes), self.wireframe_box])
        self.widget.add_class("pandas-nb-row")        # CSS hooks (the browser test finds rows by them)
        if link_cameras:
            self.widget.add_class("pandas-nb-linked")

    def __getitem__(self, i):
        return self.viewers[i]

    def __len__(self):
        return len(self.viewers)

    def update(self, i, vertices=None, colors=None):
        """``update`` of viewer ``i``."""
        self.viewers[i].update(vertices=vertices, colors=colors)

    def _repr_mimebundle_(self, **kwargs):
        return widget_bundle(self.widget, self.viewers if self.static_fallback else [],
                             titles=self.titles, **kwargs)


def plot_row(meshes, titles=None, link_cameras=True, **options):
    """Several meshes side by side (e.g. source | interpolated | target) with linked cameras.

    Args:
        meshes: list of (V, F) or (V, F, c) tuples.
        titles: optional list of strings, one per mesh.
        link_cameras: share one camera (fitted to all meshes) so orbiting one view moves all.
        **options: as for :func:`plot`; ``width``/``height`` are per view (default 300);
            ``static_fallback`` puts one PNG of the whole row into the saved output.

    Returns:
        :class:`Row`.
    """
    return Row(meshes, titles=titles, link_cameras=link_cameras, **options)
