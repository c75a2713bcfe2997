"""Colours chosen by array shape, the way meshplot chooses them.

`resolve_colors(c, n_vertices, n_faces)` turns whatever the user passed into RGB floats in [0, 1]
and says whether they live on vertices or faces:

=====================================  ==========================================
``c``                                  meaning
=====================================  ==========================================
``None``                               one default colour on every vertex
a colour name / hex string / (3,)      one colour on every vertex
``(n,)`` numbers                       per-vertex scalars through a colormap
``(m,)`` numbers                       per-face scalars through a colormap
``(n, 3)`` or ``(n, 4)`` in [0, 1]     per-vertex RGB(A) (alpha dropped)
``(m, 3)`` or ``(m, 4)`` in [0, 1]     per-face RGB(A)
=====================================  ==========================================

A length-3 sequence is one colour unless its length equals n or m (then it is scalars).

When ``n == m`` the vertex reading wins; pass ``on="faces"`` to force the face reading.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_COLOR = "#e0a96d"


@dataclass(frozen=True)
class Colors:
    """Resolved colours.

    Attributes:
        rgb: (n, 3) or (m, 3) float32 in [0, 1].
        on: ``"vertices"`` or ``"faces"``.
    """

    rgb: np.ndarray
    on: str


def scalars_to_rgb(values, cmap="viridis", vmin=None, vmax=None):
    """Map scalars through a matplotlib colormap.

    Args:
        values: (k,) real numbers (no NaN).
        cmap: colormap name or a matplotlib Colormap.
        vmin, vmax: range mapped to the ends of the colormap (default: min and max of ``values``;
            a constant array maps to the middle of the colormap).

    Returns:
        (k, 3) float32 RGB in [0, 1].
    """
    import matplotlib

    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1:
        raise ValueError(f"scalars must be a 1-D array, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("scalars contain NaN or inf; replace them before colouring")
    lo = float(values.min()) if vmin is None else float(vmin)
    hi = float(values.max()) if vmax is None else float(vmax)
    if hi < lo:
        raise ValueError(f"vmax ({hi}) is smaller than vmin ({lo})")
    t = np.full_like(values, 0.5) if hi == lo else np.clip((values - lo) / (hi - lo), 0.0, 1.0)
    colormap = matplotlib.colormaps[cmap] if isinstance(cmap, str) else cmap
    return np.ascontiguousarray(colormap(t)[:, :3], dtype=np.float32)


def _one_color(c):
    import matplotlib.colors as mcolors

    try:
        return np.asarray(mcolors.to_rgb(c), dtype=np.float32)
    except ValueError as err:
        raise ValueError(f"{c!r} is not a colour matplotlib knows ({err})") from None


def resolve_colors(c, n_vertices, n_faces, cmap="viridis", vmin=None, vmax=None, on=None):
    """Resolve a colour argument by its shape (see the module docstring for the table).

    Args:
        c: None, a colour, or an array as in the module docstring.
        n_vertices: n, number of vertices.
        n_faces: m, number of faces.
        cmap, vmin, vmax: used when ``c`` holds scalars.
        on: None (decide by shape), ``"vertices"`` or ``"faces"``.

    Returns:
        :class:`Colors` with (n, 3) or (m, 3) float32 RGB.

    Raises:
        ValueError: when the shape fits neither vertices nor faces, or RGB values leave [0, 1].

    >>> resolve_colors(np.arange(4.0), n_vertices=4, n_faces=2).on
    'vertices'
    >>> resolve_colors(np.zeros((2, 3)), n_vertices=4, n_faces=2).rgb.shape
    (2, 3)
    """
    if on not in (None, "vertices", "faces"):
        raise ValueError(f"on must be None, 'vertices' or 'faces', got {on!r}")
    if c is None:
        c = DEFAULT_COLOR
    if isinstance(c, str) or (np.ndim(c) == 1 and len(c) in (3, 4) and len(c) not in (n_vertices, n_faces)):
        rgb = _one_color(c if isinstance(c, str) else tuple(c[:3]))
        count = n_faces if on == "faces" else n_vertices
        return Colors(np.tile(rgb, (count, 1)), on or "vertices")
    arr = np.asarray(c)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"colours must be numbers, got dtype {arr.dtype}")
    if arr.ndim == 1:
        where = _where(arr.shape[0], n_vertices, n_faces, on, arr.shape)
        return Colors(scalars_to_rgb(arr, cmap, vmin, vmax), where)
    if arr.ndim == 2 and arr.shape[1] in (3, 4):
        where = _where(arr.shape[0], n_vertices, n_faces, on, arr.shape)
        rgb = arr[:, :3].astype(np.float64)
        if arr.dtype.kind in "biu" and rgb.max(initial=0) > 1:
            raise ValueError("integer RGB colours are ambiguous; pass floats in [0, 1]")
        if not np.all(np.isfinite(rgb)) or rgb.min(initial=0) < 0 or rgb.max(initial=0) > 1:
            raise ValueError("RGB colours must be finite floats in [0, 1]")
        return Colors(np.ascontiguousarray(rgb, dtype=np.float32), where)
    raise ValueError(
        f"colour array of shape {arr.shape} fits neither {n_vertices} vertices nor {n_faces} faces: "
        f"expected (n,), (m,), (n, 3) or (m, 3)")


def _where(k, n_vertices, n_faces, on, shape):
    if on == "vertices" and k == n_vertices or on is None and k == n_vertices:
        return "vertices"
    if on in (None, "faces") and k == n_faces:
        return "faces"
    raise ValueError(
        f"colour array of shape {shape} does not match {n_vertices} vertices or {n_faces} faces"
        + (f" (on={on!r})" if on else ""))
