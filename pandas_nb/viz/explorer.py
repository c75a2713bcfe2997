"""Code explorer: sliders along principal directions of a collection of codes.

With mean mu (r,), unit directions d_i (k, r) and standard deviations sigma_i (k,) the sliders
give coefficients s_i (in units of sigma_i) and the decoded code is

    z = mu + sum_i s_i * sigma_i * d_i.
"""
from __future__ import annotations

import numpy as np

from .options import VIEWER_OPTIONS, split_options
from .viewer import Viewer, check_mesh, returned_vertices, widget_bundle


def pca(codes, k=None):
    """Principal components of a collection of codes.

    Args:
        codes: (N, r) float array, N >= 2.
        k: number of components (default min(N - 1, r)).

    Returns:
        (mean (r,), directions (k, r) orthonormal rows, stddevs (k,) descending), float64;
        stddevs use the unbiased 1 / (N - 1) normalisation. The arrays of
        :meth:`pandas_nb.interpolate.CodeStats.fit`, which computes them.
    """
    from ..interpolate import CodeStats

    stats = CodeStats.fit(codes, k)
    return stats.mean, stats.directions, stats.stddevs


class CodeExplorer:
    """Move along principal directions of the code and watch the decoded shape.

    Args:
        V: (n, 3) source vertices; F: (m, 3) faces.
        decode: callable ``code (r,) -> (n, 3)``.
        mean: (r,) mean code; directions: (k, r); stddevs: (k,) positive.
        n_sliders: how many directions get a slider (default min(k, 5)).
        span: slider range is [-span, span] standard deviations.
        c: colours, see :func:`pandas_nb.viz.plot`.
        **view: options of :func:`pandas_nb.viz.plot` (``title``, of the saved picture, defaults to
            ``"decoded code"``; ``static_fallback`` to False).

    Attributes:
        sliders (list of FloatSlider), viewer, widget, code ((r,) current), vertices ((n, 3)).
    """

    def __init__(self, V, F, decode, mean, directions, stddevs, *, n_sliders=None, span=3.0, c=None,
                 **view):
        import ipywidgets as W

        self.V, self.F = check_mesh(V, F)
        if not callable(decode):
            raise ValueError("decode must be a callable code (r,) -> (n, 3)")
        mean = np.asarray(mean, dtype=np.float64)
        D = np.asarray(directions, dtype=np.float64)
        sd = np.asarray(stddevs, dtype=np.float64)
        if mean.ndim != 1 or D.ndim != 2 or D.shape[1] != mean.shape[0] or sd.shape != (D.shape[0],):
            raise ValueError(f"expected mean (r,), directions (k, r), stddevs (k,); got {mean.shape}, "
                             f"{D.shape}, {sd.shape}")
        if np.any(sd < 0):
            raise ValueError("stddevs must be >= 0")
        k = min(D.shape[0], 5) if n_sliders is None else int(n_sliders)
        if not 1 <= k <= D.shape[0]:
            raise ValueError(f"n_sliders must be in 1..{D.shape[0]}, got {n_sliders}")
        self.decode, self.mean, self.directions, self.stddevs = decode, mean, D[:k], sd[:k]
        self.viewer = Viewer(self.V, self.F, c, **split_options(view, VIEWER_OPTIONS, "CodeExplorer",
                                                                title="decoded code", static_fallback=False))
        self.sliders = [W.FloatSlider(value=0.0, min=-float(span), max=float(span), step=0.05,
                                      description=f"PC {i + 1}", readout_format=".2f",
                                      continuous_update=True) for i in range(k)]
        for s in self.sliders:
            s.observe(self._on_change, names="value")
        self.reset_button = W.Button(description="reset")
        self.reset_button.on_click(lambda _: self.set(np.zeros(k)))
        self.widget = W.HBox([self.viewer.widget, W.VBox([*self.sliders, self.reset_button])])
        self.widget.add_class("pandas-nb-code-explorer")     # CSS hook (the browser test finds widgets by it)
        self._apply()

    @property
    def coefficients(self):
        """(k,) slider values in standard deviations."""
        return np.array([s.value for s in self.sliders])

    @property
    def code(self):
        """(r,) code mu + sum_i s_i sigma_i d_i."""
        return self.mean + (self.coefficients * self.stddevs) @ self.directions

    def set(self, coefficients):
        """Set all sliders at once ((k,) in standard deviations) with one decode."""
        c = np.asarray(coefficients, dtype=np.float64)
        if c.shape != (len(self.sliders),):
            raise ValueError(f"coefficients must have shape ({len(self.sliders)},), got {c.shape}")
        for s, v in zip(self.sliders, c):
            s.unobserve(self._on_change, names="value")
            s.value = float(v)
            s.observe(self._on_change, names="value")
        self._apply()

    def _apply(self):
        X = returned_vertices(self.decode(self.code), self.V, "decode")
        self.vertices = X
        self.viewer.update(vertices=X)

    def _on_change(self, change):
        self._apply()

    def _repr_mimebundle_(self, **kwargs):
        return widget_bundle(self.widget, [self.viewer], titles=[self.viewer.title], **kwargs)
