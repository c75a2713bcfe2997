"""Static pictures (PNG) of the same views, for docs, the README and places without a kernel.

The mesh is projected orthographically along the view direction of :mod:`pandas_nb.viz.camera`
(same ``elev``/``azim`` as the widgets), faces are flat shaded with a two-sided Lambert term
``ambient + diffuse * |n . l|`` and drawn back to front (painter's algorithm) as one matplotlib
``PolyCollection``. This is an own 2-D projection rather than mplot3d's ``Poly3DCollection``: it
draws 20k faces in well under a second, gives exactly the widgets' view direction and keeps
equal axis scales without mplot3d's box.
"""
from __future__ import annotations

import io
from dataclasses import replace

import numpy as np

from ..mesh import as_mesh_arrays, face_normals
from .camera import view_direction
from .colors import resolve_colors
from .options import PICTURE_OPTIONS, CameraOptions, Coloring, Shading, split_options


def _frame(elev, azim):
    d = view_direction(elev, azim)               # towards the viewer
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.999 else np.array([0.0, 0.0, -1.0])
    right = np.cross(up, d)
    right /= np.linalg.norm(right)
    up2 = np.cross(d, right)
    return right, up2, d


def shade(V, F, rgb, on, **options):
    """Flat-shaded face colours.

    Args:
        V: (n, 3) vertices; F: (m, 3) faces.
        rgb: (n, 3) or (m, 3) colours in [0, 1], on vertices or faces as ``on`` says.
        **options: the view (``elev``, ``azim``) and the light (``light``, ``ambient``, ``diffuse``),
            see :mod:`pandas_nb.viz.options`.

    Returns:
        (m, 3) float64 shaded face colours in [0, 1].
    """
    o = split_options(options, {"shading": Shading, "view": CameraOptions}, "shade")
    sh, view = o["shading"], o["view"]
    right, up, d = _frame(view.elev, view.azim)
    l_world = np.asarray(sh.light, dtype=np.float64) @ np.stack([right, up, d])
    l_world /= np.linalg.norm(l_world)
    n = face_normals(V, F)  # zero on degenerate faces, which then get the ambient term only
    face_rgb = rgb[F].mean(axis=1) if on == "vertices" else rgb
    intensity = sh.ambient + sh.diffuse * np.abs(n @ l_world)
    return np.clip(face_rgb * intensity[:, None], 0.0, 1.0)


def draw(ax, V, F, c=None, *, title=None, **options):
    """Draw a flat-shaded mesh into a matplotlib ``Axes`` (equal aspect, no axis box).

    Args:
        ax: matplotlib Axes (2-D).
        V: (n, 3) vertices; F: (m, 3) integer faces, or ``None`` for a point cloud (drawn by
            :func:`draw_points`; ``wireframe`` and ``light`` do not apply).
        c: colours as for :func:`pandas_nb.viz.plot`.
        title: the panel's title.
        **options: ``cmap``, ``vmin``, ``vmax``, ``on``; ``elev``, ``azim`` (the widgets' view
            direction); ``wireframe`` (edges on top), ``wire_color``, ``light``, ``ambient``,
            ``diffuse``, ``point_size``, ``depth_shading``; or their groups
            (:mod:`pandas_nb.viz.options`).
    """
    from matplotlib.collections import PolyCollection

    o = split_options(options, {"coloring": Coloring, "shading": Shading, "view": CameraOptions}, "draw")
    if F is None:
        return draw_points(ax, V, c, title=title, **o)
    co, sh, view = o["coloring"], o["shading"], o["view"]
    V, F = as_mesh_arrays(V, F, "draw")
    cols = resolve_colors(c, len(V), len(F), co.cmap, co.vmin, co.vmax, co.on)
    right, up, d = _frame(view.elev, view.azim)
    xy = np.stack([V @ right, V @ up], axis=1)
    depth = (V @ d)[F].mean(axis=1)              # larger = nearer the viewer
    order = np.argsort(depth, kind="stable")     # far first
    face_rgb = shade(V, F, cols.rgb, cols.on, shading=sh, view=view)[order]
    polys = xy[F[order]]
    edge = sh.wire_color if sh.wireframe else face_rgb
    coll = PolyCollection(polys, facecolors=face_rgb, edgecolors=edge,
                          linewidths=0.25 if sh.wireframe else 0.3, antialiaseds=False)
    ax.add_collection(coll)
    _frame_axes(ax, xy, title)
    return coll


def _same_scale(axes) -> None:
    """Give every panel the largest panel's extent (centred on its own), so sizes compare."""
    half = max(max(np.diff(ax.get_xlim())[0], np.diff(ax.get_ylim())[0]) for ax in axes) / 2
    for ax in axes:
        cx, cy = np.mean(ax.get_xlim()), np.mean(ax.get_ylim())
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)


def _frame_axes(ax, xy, title) -> None:
    """Fit the limits of ``ax`` to the projected points ``xy`` (with a 4% margin), equal aspect, no
    axes, and the title."""
    lo, hi = xy.min(0), xy.max(0)
    pad = 0.04 * float(max(hi - lo)) or 1.0     # one point, or points on the view axis
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=10)

def draw_points(ax, P, c=None, *, title=None, **options):
    """Draw a point cloud into a matplotlib ``Axes``, in the view of :func:`draw`.

    Points are projected orthographically along the view direction and drawn far to near; a
    point's colour is darkened with its distance from the viewer, ``rgb * (1 - depth_shading * s)``
    with ``s`` in [0, 1] from the nearest to the farthest point, so that the shape reads without
    normals.

    Args:
        ax: matplotlib Axes (2-D).
        P: (n, 3) points.
        c: ``None``, one colour, (n,) scalars through ``cmap`` or (n, 3) RGB (per point).
        title: the panel's title.
        **options: ``cmap``, ``vmin``, ``vmax``; ``elev``, ``azim``; ``point_size`` (marker area in
            points^2, matplotlib's ``s``), ``depth_shading`` (how much the farthest point is
            darkened, in [0, 1)); or their groups (:mod:`pandas_nb.viz.options`).
    """
    o = split_options(options, {"coloring": Coloring, "shading": Shading, "view": CameraOptions}, "draw_points")
    co, sh, view = o["coloring"], o["shading"], o["view"]
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0 or not np.isfinite(P).all():
        raise ValueError(f"draw_points: P must be a non-empty finite (n, 3) array, got shape {P.shape}")
    if not 0 <= sh.depth_shading < 1:
        raise ValueError(f"draw_points: depth_shading must be in [0, 1), got {sh.depth_shading}")
    rgb = resolve_colors(c, len(P), 0, co.cmap, co.vmin, co.vmax, on="vertices").rgb.astype(np.float64)
    right, up, d = _frame(view.elev, view.azim)
    xy = np.stack([P @ right, P @ up], axis=1)
    depth = P @ d                                # larger = nearer the viewer
    order = np.argsort(depth, kind="stable")
    span = np.ptp(depth)
    far = (depth.max() - depth) / span if span > 0 else np.zeros(len(P))
    shaded = np.clip(rgb * (1.0 - sh.depth_shading * far)[:, None], 0.0, 1.0)
    coll = ax.scatter(xy[order, 0], xy[order, 1], s=sh.point_size, c=shaded[order], linewidths=0)
    _frame_axes(ax, xy, title)
    return coll


def _figure(ncols, size, dpi, background):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1]), dpi=dpi, facecolor=background)
    axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    for ax in axes:
        ax.set_facecolor(background)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.92, wspace=0.02)
    return fig, axes


def figure_png(fig, dpi) -> bytes:
    """PNG bytes of a matplotlib ``Figure`` made without pyplot, at ``dpi``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor=fig.get_facecolor())
    return buf.getvalue()


def render_figure(V, F, c=None, *, title=None, **options):
    """A matplotlib ``Figure`` (no pyplot state) with one mesh; the options of :func:`render`."""
    o = split_options(options, PICTURE_OPTIONS, "render")
    pic = o.pop("picture")
    fig, (ax,) = _figure(1, pic.size, pic.dpi, o["shading"].background)
    draw(ax, V, F, c, title=title, **o)
    return fig


def render(V, F, c=None, *, title=None, **options):
    """PNG bytes of one mesh (same view as the widgets).

    Args:
        V: (n, 3) vertices; F: (m, 3) faces; c: colours as for :func:`pandas_nb.viz.plot`.
        title: the picture's title.
        **options: ``size`` ((width, height) in inches, default (4, 4)), ``dpi`` (100),
            ``background`` (the figure's colour), and the options of :func:`draw` (``on``,
            ``cmap``, ``vmin``, ``vmax``, ``elev``, ``azim``, ``wireframe``, ``light``, ...); or
            their groups (:mod:`pandas_nb.viz.options`).

    Returns:
        bytes of a PNG image; show it with ``IPython.display.Image(data)``.
    """
    fig = render_figure(V, F, c, title=title, **options)
    return figure_png(fig, fig.dpi)


def render_row(meshes, titles=None, ons=None, **options):
    """PNG bytes of meshes side by side (e.g. source | interpolated | target).

    Args:
        meshes: list of (V, F) or (V, F, c); ``F = None`` draws ``V`` as a point cloud
            (:func:`draw_points`).
        titles: optional list of strings.
        ons: optional list of ``on`` values (``"vertices"``/``"faces"``/None), one per mesh.
        **options: as for :func:`render`; ``size`` is per panel (default (3, 3)).
    """
    meshes = [tuple(m) for m in meshes]
    if not meshes:
        raise ValueError("render_row needs at least one mesh")
    if titles is not None and len(titles) != len(meshes):
        raise ValueError(f"{len(titles)} titles for {len(meshes)} meshes")
    if ons is not None and len(ons) != len(meshes):
        raise ValueError(f"{len(ons)} 'ons' for {len(meshes)} meshes")
    o = split_options(options, PICTURE_OPTIONS, "render_row", size=(3.0, 3.0))
    pic = o.pop("picture")
    fig, axes = _figure(len(meshes), pic.size, pic.dpi, o["shading"].background)
    for i, (ax, m) in enumerate(zip(axes, meshes)):
        if len(m) not in (2, 3):
            raise ValueError("each mesh is (V, F) or (V, F, c)")
        coloring = o["coloring"] if ons is None else replace(o["coloring"], on=ons[i])
        draw(ax, m[0], m[1], m[2] if len(m) == 3 else None, title=None if titles is None else titles[i],
             coloring=coloring, shading=o["shading"], view=o["view"])
    _same_scale(axes)
    return figure_png(fig, pic.dpi)


def plot_curves(curves, *, size=(7.0, 3.2), dpi=100, log=True, title=None):
    """PNG bytes of training curves: the training loss per step and, when present, the validation
    RMS error over the bounding-box diagonal (in %) per validation step.

    Args:
        curves: dict with ``"step"`` and ``"loss"`` lists (as stored by :func:`pandas_nb.train.train`
            and in checkpoints), optionally ``"val_step"`` and ``"val_rms_over_diag"``.
        log: logarithmic loss axis.
    """
    for key in ("step", "loss"):
        if key not in curves:
            raise ValueError(f"plot_curves: curves need a {key!r} entry, got keys {sorted(curves)}")
    if len(curves["step"]) != len(curves["loss"]) or len(curves["step"]) == 0:
        raise ValueError("plot_curves: 'step' and 'loss' must be non-empty and of equal length")
    from matplotlib.figure import Figure

    has_val = len(curves.get("val_step", ())) > 0
    fig = Figure(figsize=size, dpi=dpi, facecolor="white")
    axes = [fig.add_subplot(1, 2 if has_val else 1, i + 1) for i in range(2 if has_val else 1)]
    axes[0].plot(curves["step"], curves["loss"], lw=1.0, color="tab:blue")
    axes[0].set_xlabel("step")
    axes[0].set_ylabel("training loss")
    if log:
        axes[0].set_yscale("log")
    if has_val:
        axes[1].plot(curves["val_step"], 100 * np.asarray(curves["val_rms_over_diag"]), "o-", color="tab:orange")
        axes[1].set_xlabel("step")
        axes[1].set_ylabel("validation RMS / diagonal (%)")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return figure_png(fig, dpi)


def _field_range(values, vmin, vmax, symmetric):
    lo = float(np.min(values)) if vmin is None else float(vmin)
    hi = float(np.max(values)) if vmax is None else float(vmax)
    if symmetric:
        a = max(abs(lo), abs(hi))
        lo, hi = -a, a
    if hi <= lo:
        hi = lo + 1.0 if hi == lo else hi
    return lo, hi


def render_fields(meshes, titles=None, ons=None, *, symmetric=False, shared=False, label=None, ncols=None,
                  **options):
    """PNG bytes of scalar fields drawn on meshes, each panel with a title and a colorbar.

    Args:
        meshes: list of (V, F, values), ``values`` (n,) per-vertex or (m,) per-face scalars.
        titles: optional list of strings, one per panel.
        ons: optional list of ``on`` values (``"vertices"``/``"faces"``/None), one per mesh.
        symmetric: make the range symmetric about zero (``[-a, a]``, ``a`` the largest magnitude),
            for signed fields such as eigenfunctions (use a diverging ``cmap``).
        shared: one colour range and one colorbar for all panels (values that compare);
            otherwise one colorbar under each panel.
        label: colorbar label.
        ncols: panels per row (default: all in one row).
        **options: ``cmap`` (colormap name); ``vmin``, ``vmax``: ends of the colour range (default:
            each panel's minimum and maximum, or the minimum and maximum over all panels with
            ``shared``); ``size`` ((width, height) in inches per panel, default (3, 3)), ``dpi``,
            ``background``; ``elev``, ``azim``, ``wireframe``, ``light`` (see :func:`draw`); or
            their groups (:mod:`pandas_nb.viz.options`).

    The panels share one length scale (as :func:`render_row`), so sizes compare.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    meshes = [tuple(m) for m in meshes]
    if not meshes:
        raise ValueError("render_fields needs at least one mesh")
    if any(len(m) != 3 for m in meshes):
        raise ValueError("render_fields: each mesh is (V, F, values) with values (n,) or (m,) scalars")
    for name, seq in (("titles", titles), ("ons", ons)):
        if seq is not None and len(seq) != len(meshes):
            raise ValueError(f"render_fields: {len(seq)} {name} for {len(meshes)} meshes")
    values = []
    for V, F, c in meshes:
        c = np.asarray(c, dtype=np.float64)
        if c.ndim != 1:
            raise ValueError(f"render_fields: values must be (n,) or (m,) scalars, got shape {c.shape}")
        values.append(c)
    if "on" in options or "title" in options:
        raise ValueError("render_fields: pass ons and titles as its own arguments")
    o = split_options(options, PICTURE_OPTIONS, "render_fields", size=(3.0, 3.0))
    co, pic, background = o["coloring"], o["picture"], o["shading"].background
    cmap, vmin, vmax, size, dpi = co.cmap, co.vmin, co.vmax, pic.size, pic.dpi
    ncols = len(meshes) if ncols is None else int(ncols)
    if ncols < 1:
        raise ValueError(f"render_fields: ncols must be >= 1, got {ncols}")
    nrows = -(-len(meshes) // ncols)
    fig = Figure(figsize=(size[0] * ncols, (size[1] + 0.5) * nrows), dpi=dpi, facecolor=background)
    axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(len(meshes))]
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.04, top=0.94, wspace=0.04, hspace=0.2)
    if shared:
        everything = np.concatenate(values)
        ranges = [_field_range(everything, vmin, vmax, symmetric)] * len(meshes)
    else:
        ranges = [_field_range(c, vmin, vmax, symmetric) for c in values]
    for i, (ax, (V, F, _), c, (lo, hi)) in enumerate(zip(axes, meshes, values, ranges)):
        ax.set_facecolor(background)
        draw(ax, V, F, c, title=None if titles is None else titles[i],
             coloring=replace(co, on=None if ons is None else ons[i], vmin=lo, vmax=hi),
             shading=o["shading"], view=o["view"])
    _same_scale(axes)
    if shared:
        bar = fig.colorbar(ScalarMappable(Normalize(*ranges[0]), cmap), ax=axes, orientation="horizontal",
                           fraction=0.05 if nrows == 1 else 0.03, pad=0.03, shrink=min(0.6, 0.3 * ncols))
        bar.ax.tick_params(labelsize=8)
        if label:
            bar.set_label(label, fontsize=9)
    else:
        for ax, (lo, hi) in zip(axes, ranges):
            bar = fig.colorbar(ScalarMappable(Normalize(lo, hi), cmap), ax=ax, orientation="horizontal",
                               fraction=0.06, pad=0.02, shrink=0.8)
            bar.ax.tick_params(labelsize=7)
            if label:
                bar.set_label(label, fontsize=8)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor=fig.get_facecolor(), bbox_inches="tight", pad_inches=0.05)
    return buf.getvalue()


def _series(series):
    out = []
    for name, s in series.items():
        if len(s) not in (2, 3):
            raise ValueError(f"series {name!r} must be (x, y) or (x, y, fmt), got {len(s)} items")
        x, y = np.asarray(s[0], dtype=np.float64), np.asarray(s[1], dtype=np.float64)
        if x.ndim != 1 or x.shape != y.shape or x.size == 0:
            raise ValueError(f"series {name!r}: x and y must be non-empty 1-D arrays of one length, "
                             f"got {x.shape} and {y.shape}")
        out.append((name, x, y, s[2] if len(s) == 3 else "-"))
    if not out:
        raise ValueError("plot_lines needs at least one series")
    return out


def plot_lines(series, *, xlabel=None, ylabel=None, title=None, logx=False, logy=False, size=(5.0, 3.2),
               dpi=100):
    """PNG bytes of one panel of curves (with a legend).

    Args:
        series: dict label -> (x, y) or (x, y, fmt) with 1-D ``x``, ``y`` of one length and a
            matplotlib format string ``fmt`` (default ``"-"``; e.g. ``"o"`` for markers only).
        xlabel, ylabel, title: axis labels and the panel's title.
        logx, logy: logarithmic axes.
    """
    from matplotlib.figure import Figure

    items = _series(series)
    fig = Figure(figsize=size, dpi=dpi, facecolor="white")
    ax = fig.add_subplot(1, 1, 1)
    for name, x, y, fmt in items:
        ax.plot(x, y, fmt, label=name, lw=1.3, ms=4)
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel or "")
    ax.set_ylabel(ylabel or "")
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return figure_png(fig, dpi)


def plot_bars(values, *, ylabel=None, title=None, log=False, fmt="{:.3g}", size=(5.0, 3.2), dpi=100, legend="best",
              label_rotation: float = 0.0):
    """PNG bytes of a bar chart, each bar labelled with its value.

    Args:
        values: dict label -> number (one bar each), or dict group -> (dict label -> number) for
            grouped bars (every group with the same labels, one colour per label). Negative values
            are drawn below a zero line, never clipped.
        ylabel, title: axis label and the panel's title.
        log: logarithmic value axis.
        fmt: format of the number written on each bar.
        legend: where the legend of grouped bars goes: a matplotlib ``loc`` inside the axes
            (default ``"best"``), or ``"outside"``, to the right of the axes, so that it covers no bar.
        label_rotation: angle (degrees) of the category labels on the x axis; use 45 or 90 when
            many long labels would overlap.
    """
    from matplotlib.figure import Figure

    if not values:
        raise ValueError("plot_bars needs at least one value")
    grouped = all(isinstance(v, dict) for v in values.values())
    if not grouped and any(isinstance(v, dict) for v in values.values()):
        raise ValueError("plot_bars: values must be all numbers or all dicts (groups)")
    groups = values if grouped else {"": values}
    labels = list(next(iter(groups.values())))
    if any(list(g) != labels for g in groups.values()):
        raise ValueError(f"plot_bars: every group needs the labels {labels} in that order")
    data = np.array([[float(g[k]) for k in labels] for g in groups.values()])
    if not np.isfinite(data).all() or (log and (data <= 0).any()):
        raise ValueError("plot_bars: values must be finite (and positive on a log axis)")
    fig = Figure(figsize=size, dpi=dpi, facecolor="white")
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / len(labels) if grouped else 0.6
    x = np.arange(len(groups))
    for i, name in enumerate(labels):
        pos = x + (i - (len(labels) - 1) / 2) * width if grouped else np.array([i])
        bars = ax.bar(pos, data[:, i], width=width, label=name if grouped else None, color=f"C{i}")
        ax.bar_label(bars, labels=[fmt.format(v) for v in data[:, i]], fontsize=7, padding=1)
    tick = dict(rotation=label_rotation, ha="right" if label_rotation else "center",
                rotation_mode="anchor" if label_rotation else "default")
    if grouped:
        ax.set_xticks(x, list(groups), **tick)
        if legend == "outside":
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        else:
            ax.legend(fontsize=8, loc=legend)
    else:
        ax.set_xticks(np.arange(len(labels)), labels, fontsize=8, **tick)
    if (data < 0).any():
        ax.axhline(0.0, color="black", linewidth=0.8)
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel or "")
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    ax.margins(y=0.15)
    fig.tight_layout()
    return figure_png(fig, dpi)
