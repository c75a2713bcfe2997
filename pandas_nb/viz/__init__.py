"""Interactive 3D widgets (pythreejs + ipywidgets) and static pictures (matplotlib).

- :func:`plot`, :func:`plot_row`: meshplot-shaped viewers whose ``update`` rewrites buffers in place.
- :class:`InterpolationPlayer`: Play + slider over t, frames from an array or a decoder callable.
- :class:`MaskEditor`: parts by checkbox, a geodesic ball by picking, soft falloff -> per-face mask.
- :class:`PoseMixer`: region -> target pose dropdowns.
- :class:`CodeExplorer`: sliders along PCA directions of the code.
- :mod:`pandas_nb.viz.static`: ``render`` / ``render_row`` / ``plot_curves`` -> PNG bytes.
- :mod:`pandas_nb.viz.options`: the display options of all of them in small groups
  (:class:`Coloring`, :class:`Shading`, :class:`CameraOptions`, :class:`Panel`, :class:`Picture`),
  given as keywords (``plot(V, F, c, cmap="tab20", wireframe=True)``) or as objects.

The widgets take the arrays and callables they are given; none loads a checkpoint or a file. The
classroom page that does, on the shipped models, is :class:`pandas_nb.demo.app.DemoApp`.
"""
from .explorer import CodeExplorer, pca
from .mask import MaskEditor
from .mixer import PoseMixer
from .options import CameraOptions, Coloring, Panel, Picture, Shading
from .player import InterpolationPlayer
from .static import plot_curves, render, render_row
from .viewer import Row, Viewer, plot, plot_row

__all__ = ["plot", "plot_row", "Viewer", "Row", "render", "render_row", "plot_curves", "InterpolationPlayer",
           "MaskEditor", "PoseMixer", "CodeExplorer", "pca", "Coloring", "Shading", "CameraOptions", "Panel",
           "Picture"]
