"""Pictures that are not meshes: a legend of part colours and a diagram of the PaNDaS pipeline.

- :func:`part_colors`, :func:`part_legend`: the colour that :func:`pandas_nb.viz.static.render_row`
  gives each part when a mesh is coloured by its part labels (``c=labels, cmap="tab20"``), and a
  legend strip of them, so that a reader can tell the thumb from the index finger.
- :func:`plot_architecture`: the pipeline from ``S`` and ``T`` to ``X`` with every tensor's shape
  written on it, for one mesh and one architecture.

Both return PNG bytes (show them with ``IPython.display.Image``), like :mod:`pandas_nb.viz.static`.
"""
from __future__ import annotations

import numpy as np

from .colors import scalars_to_rgb
from .static import figure_png


def part_colors(labels, names, cmap: str = "tab20", vmin=None, vmax=None) -> dict:
    """Colour of every part that occurs in ``labels``, as the mesh pictures draw it.

    Args:
        labels: (n,) or (m,) int part index of every vertex or face (the array passed as ``c``).
        names: part names, ``names[k]`` the name of label ``k``.
        cmap, vmin, vmax: the colouring options given to the picture (default range: the labels'
            min and max, as :func:`pandas_nb.viz.colors.scalars_to_rgb` uses).

    Returns:
        dict name -> (3,) float RGB in [0, 1], in label order.

    >>> colors = part_colors(np.array([0, 1, 1, 2]), ["a", "b", "c"])
    >>> list(colors), bool(np.allclose(colors["a"], colors["c"]))
    (['a', 'b', 'c'], False)
    """
    labels = np.asarray(labels)
    if labels.ndim != 1 or labels.dtype.kind not in "iu":
        raise ValueError(f"labels must be a 1-D integer array, got dtype {labels.dtype} and shape {labels.shape}")
    present = np.unique(labels)
    if present.min() < 0 or present.max() >= len(names):
        raise ValueError(f"labels run from {present.min()} to {present.max()}, but there are {len(names)} names")
    lo = float(labels.min()) if vmin is None else float(vmin)
    hi = float(labels.max()) if vmax is None else float(vmax)
    rgb = scalars_to_rgb(present.astype(np.float64), cmap, lo, hi)
    return {names[k]: rgb[i].astype(np.float64) for i, k in enumerate(present)}


def part_legend(labels, names, cmap: str = "tab20", vmin=None, vmax=None, *, ncols: int = 6,
                size: tuple[float, float] | None = None, dpi: int = 100, title: str | None = "part colours") -> bytes:
    """PNG bytes of a legend: one swatch per part that occurs in ``labels``, with its name.

    Args: as :func:`part_colors`; ``ncols`` swatches per row; ``size`` in inches (default: from the
    number of rows); ``title`` above the swatches (``None``: none).
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    colors = part_colors(labels, names, cmap, vmin, vmax)
    if ncols < 1:
        raise ValueError(f"ncols must be at least 1, got {ncols}")
    rows = int(np.ceil(len(colors) / ncols))
    size = size or (1.6 * ncols, 0.32 * rows + (0.35 if title else 0.1))
    fig = Figure(figsize=size, dpi=dpi, facecolor="white")
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0, ncols)
    ax.set_ylim(rows + (0.9 if title else 0.1), 0)
    ax.axis("off")
    top = 0.9 if title else 0.1
    if title:
        ax.text(0.05, 0.45, title, fontsize=9, va="center", weight="bold")
    for i, (name, rgb) in enumerate(colors.items()):
        r, c = divmod(i, ncols)
        ax.add_patch(Rectangle((c + 0.05, top + r + 0.15), 0.22, 0.7, facecolor=rgb, edgecolor="0.3", linewidth=0.5))
        ax.text(c + 0.33, top + r + 0.5, name, fontsize=8, va="center")
    return figure_png(fig, dpi)


def plot_architecture(n: int, m: int, arch, *, n_target: int | None = None, size=(12.0, 5.6), dpi: int = 100) -> bytes:
    """PNG bytes of the PaNDaS pipeline, with the shape of every tensor for one mesh.

    From the source ``S`` and the target ``T`` through the local features ``u = g(S)``, the global
    encoder's per-face features ``b``, their spectral coefficients, the code ``z = z(T) - z(S)``,
    the per-face code under a mask, the generator ``h``, the Jacobians ``J`` and the Poisson solve,
    to the vertices ``X``.

    Args:
        n, m: vertices and faces of the source.
        arch: a :class:`pandas_nb.config.PaNDaSArchitecture` (``model.config.arch``).
        n_target: vertices of the target, when the figure shows one target (default: ``n_T``, any
            number: the target may have any mesh, it enters only through its code).
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    n_target = "n_T" if n_target is None else n_target
    l, C, s, r = arch.local_dim, arch.encoder_channels, arch.n_spectral, arch.code_dim
    w, L = arch.gen_width, arch.gen_layers
    fig = Figure(figsize=size, dpi=dpi, facecolor="white")
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0, 12)
    ax.set_ylim(0, 5.6)
    ax.axis("off")
    data, net = "#dbe9f6", "#fde6c8"

    def box(x, y, text, color, width=1.8, height=0.8):
        ax.add_patch(FancyBboxPatch((x - width / 2, y - height / 2), width, height, boxstyle="round,pad=0.04",
                                    facecolor=color, edgecolor="0.35", linewidth=0.8))
        ax.text(x, y, text, ha="center", va="center", fontsize=7.5)
        return x, y, width, height

    def arrow(a, b, text=None):
        (xa, ya, wa, ha), (xb, yb, wb, hb) = a, b
        if abs(ya - yb) < 1e-9:
            p, q = (xa + wa / 2, ya), (xb - wb / 2, yb)
        else:
            p, q = (xa, ya - ha / 2 if yb < ya else ya + ha / 2), (xb, yb + hb / 2 if yb < ya else yb - hb / 2)
        ax.add_patch(FancyArrowPatch(p, q, arrowstyle="-|>", mutation_scale=10, color="0.25", linewidth=0.9))
        if text:
            ax.text((p[0] + q[0]) / 2, (p[1] + q[1]) / 2 + 0.5, text, ha="center", fontsize=6.5, color="0.3")

    def link(p, q, text=None, dy=0.12):
        ax.add_patch(FancyArrowPatch(p, q, arrowstyle="-|>", mutation_scale=10, color="0.25", linewidth=0.9))
        if text:
            ax.text((p[0] + q[0]) / 2, (p[1] + q[1]) / 2 + dy, text, ha="center", fontsize=6.5, color="0.3")

    y1, y2, y3 = 4.6, 2.8, 1.0
    ax.text(0.1, 5.4, "data (blue) and networks or solves (orange), with tensor shapes for this mesh", fontsize=8, color="0.3")
    T = box(1.0, y1, f"target T\n({n_target}, 3), any mesh", data)
    f = box(3.2, y1, "f: DiffusionNet\nglobal encoder", net, width=1.6)
    b = box(5.1, y1, f"b: per-face\nfeatures (m_T, {C})", data, width=1.6)
    p = box(7.2, y1, f"spectral coeffs\n$\\Phi_s^\\top A\\, b$: ({s}, {C})", net, width=1.9)
    zT = box(9.25, y1, f"sign-free descriptor\n+ MLP: z(T) ({r},)", net, width=1.8)
    z = box(11.2, y1, f"z = z(T) - z(S)\n({r},)", data, width=1.5)
    S = box(1.0, y2, f"source S\nV ({n}, 3), F ({m}, 3)", data)
    g = box(3.4, y2, "g: DiffusionNet\nlocal features", net)
    u = box(5.8, y2, f"u = g(S)\n({m}, {l}) per face", data)
    zj = box(11.1, y2, f"per-face code\n$z_j = t\\,M_j z$: ({m}, {r})", data, width=1.7)
    h = box(10.4, y3, f"h: MLP {L} x {w} on\n$[u_j, z_j]$: ({m}, {l + r}) -> ({m}, 9)", net, width=2.6)
    J = box(7.2, y3, f"$J_j = I + h(u_j, z_j) - h(u_j, 0)$\n({m}, 3, 3)", data, width=2.6)
    P = box(4.2, y3, "Poisson solve\n$G^\\top A G X = G^\\top A J$", net, width=2.2)
    X = box(1.4, y3, f"X ({n}, 3)\nsame faces as S", data)
    arrow(T, f)
    arrow(f, b)
    arrow(b, p, "project on s modes")
    arrow(p, zT)
    arrow(zT, z)
    link((z[0], y1 - 0.4), (zj[0], y2 + 0.4), "mask M, time t", dy=0.0)
    arrow(S, g)
    arrow(g, u)
    link((u[0] + u[2] / 2, y2 - 0.2), (h[0] - 0.6, y3 + 0.4), "u, per face")
    link((zj[0] - 0.3, y2 - 0.4), (zj[0] - 0.3, y3 + 0.4))
    link((h[0] - h[2] / 2, y3), (J[0] + J[2] / 2, y3))
    link((J[0] - J[2] / 2, y3), (P[0] + P[2] / 2, y3))
    link((P[0] - P[2] / 2, y3), (X[0] + X[2] / 2, y3))
    link((S[0], y2 + 0.4), (S[0] + 1.6, y1 - 0.4), "z(S): the same encoder on S", dy=-0.05)
    return figure_png(fig, dpi)
