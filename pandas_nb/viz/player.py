"""Interpolation player: Play + slider over t in [0, 1], source | interpolated | target.

Frames come from an array (K, n, 3) (playback only rewrites a buffer) or from a decoder callable
``t -> (n, 3)``. With a callable, frames are computed on a grid of ``n_steps`` values of t, cached,
and decoded ahead: after showing frame k a single background worker decodes the next
``lookahead`` frames in the playing direction, so the kernel only waits when the slider jumps.
All decodes run on that one worker, so the callable never runs twice at once.

The picture a notebook saves (where no widget manager runs) is a filmstrip: the interpolated
shape at ``static_frames`` times from 0 to 1 (and the target, when it is given apart from the
frames), never only the t = 0 frame, which is the source. :meth:`InterpolationPlayer.refresh`
forgets decoded frames after the decoder changed (a new mask on the interpolator it calls).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

from .options import pop_group
from .static import render_row
from .viewer import check_mesh, plot_row, returned_vertices, widget_bundle


@dataclass(frozen=True)
class Playback:
    """How an :class:`InterpolationPlayer` plays.

    Attributes:
        n_steps: number of t values when decoding (>= 2).
        lookahead: frames decoded ahead in the playing direction (0 disables the background worker).
        interval: milliseconds between Play steps.
        static_frames: number of times (from 0 to 1) in the saved picture, :meth:`~InterpolationPlayer.filmstrip` (>= 2).
    """

    n_steps: int = 21
    lookahead: int = 3
    interval: int = 80
    static_frames: int = 5


class InterpolationPlayer:
    """Play an interpolation between a source and a target.

    Args:
        V: (n, 3) source vertices (shown left, and as frame 0 when decoding).
        F: (m, 3) faces.
        frames: (K, n, 3) precomputed frames for t = linspace(0, 1, K), or None.
        decode: callable ``t (float) -> (n, 3)``, used when ``frames`` is None.
        target: (n, 3) target vertices for the right view; default the last frame
            (decoded at t = 1 when a callable is given).
        c: colours for all views (see :func:`pandas_nb.viz.plot`).
        side_by_side: show source | interpolated | target (else the interpolated view only).
        titles: three titles (source, interpolated, target); the filmstrip's panels are titled
            ``"<interpolated>, t = 0.50"``.
        **options: the fields of :class:`Playback` (``n_steps``, ``lookahead``, ``interval``,
            ``static_frames``) or ``playback=Playback(...)``, and the options of
            :func:`pandas_nb.viz.plot_row` (per view).

    Attributes:
        t_slider (FloatSlider), play (Play), row (:class:`~pandas_nb.viz.Row`),
        viewer (the middle :class:`~pandas_nb.viz.Viewer`), widget, ts (K,) values of t,
        target ((n, 3) the right view's shape).
    """

    def __init__(self, V, F, frames=None, decode=None, *, target=None, c=None, side_by_side=True,
                 titles=("source", "interpolated", "target"), **options):
        import ipywidgets as W

        play, view = pop_group(options, "playback", Playback, "InterpolationPlayer")
        n_steps, lookahead, static_frames = play.n_steps, play.lookahead, play.static_frames
        self.playback = play
        self.V, self.F = check_mesh(V, F)
        if (frames is None) == (decode is None):
            raise ValueError("give exactly one of frames (K, n, 3) or decode (callable t -> (n, 3))")
        if len(titles) != 3:
            raise ValueError(f"titles must be three strings (source, interpolated, target), got {len(titles)}")
        if int(static_frames) < 2:
            raise ValueError(f"static_frames must be >= 2 (a filmstrip from t = 0 to t = 1), got {static_frames}")
        self.static_frames = int(static_frames)
        self.titles = tuple(titles)
        self._target_given = target is not None
        self._cache = {}
        self._futures = {}
        self._executor = None
        if frames is not None:
            frames = np.asarray(frames, dtype=np.float64)
            if frames.ndim != 3 or frames.shape[1:] != self.V.shape or frames.shape[0] < 2:
                raise ValueError(f"frames must have shape (K >= 2, {len(self.V)}, 3), got {frames.shape}")
            self.ts = np.linspace(0.0, 1.0, frames.shape[0])
            self._cache = {k: frames[k] for k in range(len(frames))}
            self.decode = None
        else:
            if not callable(decode):
                raise ValueError("decode must be a callable t -> (n, 3)")
            if int(n_steps) < 2:
                raise ValueError(f"n_steps must be >= 2, got {n_steps}")
            self.ts = np.linspace(0.0, 1.0, int(n_steps))
            self.decode = decode
            if lookahead > 0:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pandas-nb-decode")
        self.lookahead = int(lookahead)
        self._direction = 1
        self._k = 0
        K = len(self.ts)
        T = self.frame(K - 1) if target is None else check_mesh(target, self.F)[0]
        self.target = T
        meshes = [(self.V, self.F, c), (self.frame(0), self.F, c), (T, self.F, c)]
        shown = list(titles)
        if not side_by_side:
            meshes, shown = meshes[1:2], shown[1:2]
        self.row = plot_row(meshes, titles=shown, **view)
        self.viewer = self.row[1] if side_by_side else self.row[0]
        self.t_slider = W.FloatSlider(value=0.0, min=0.0, max=1.0, step=1.0 / (K - 1),
                                      description="t", readout_format=".3f", continuous_update=True)
        self.play = W.Play(value=0, min=0, max=K - 1, step=1, interval=int(play.interval),
                           description="play")
        self.play.observe(self._on_play, names="value")
        self.t_slider.observe(self._on_t, names="value")
        self.widget = W.VBox([self.row.widget, W.HBox([self.play, self.t_slider])])
        self.widget.add_class("pandas-nb-player")     # CSS hook (the browser test finds widgets by it)

    # -- frames ---------------------------------------------------------------------------
    def _decode_checked(self, k):
        return returned_vertices(self.decode(float(self.ts[k])), self.V, f"decode({self.ts[k]:.3f})")

    def _submit(self, k):
        if k in self._cache or k in self._futures:
            return
        self._futures[k] = self._executor.submit(self._decode_checked, k)

    def frame(self, k):
        """(n, 3) float64 frame k (t = ts[k]), decoding it (and caching it) if needed."""
        k = int(k)
        if not 0 <= k < len(self.ts):
            raise ValueError(f"frame index {k} is outside 0..{len(self.ts) - 1}")
        if k not in self._cache:
            if self._executor is not None:
                self._submit(k)
                self._cache[k] = self._futures.pop(k).result()
            else:
                self._cache[k] = self._decode_checked(k)
        return self._cache[k]

    def _prefetch(self, k):
        if self._executor is None:
            return
        for j in range(1, self.lookahead + 1):
            i = k + j * self._direction
            if 0 <= i < len(self.ts):
                self._submit(i)
        for i, fut in list(self._futures.items()):      # harvest finished work
            if fut.done():
                self._cache[i] = self._futures.pop(i).result()

    def precompute(self, progress=True):
        """Decode every frame now (tqdm bar); afterwards playback only rewrites buffers."""
        from tqdm.auto import tqdm

        for k in tqdm(range(len(self.ts)), desc="decoding frames", disable=not progress):
            self.frame(k)

    @property
    def n_cached(self):
        """Number of frames decoded so far."""
        return len(self._cache)

    def refresh(self):
        """Forget the decoded frames and show the current one again.

        Call it when the decoder's output changed (e.g. a new mask on the
        :class:`~pandas_nb.interpolate.Interpolator` whose ``frame`` it is; a
        :class:`~pandas_nb.viz.MaskEditor` does it through :meth:`~pandas_nb.viz.MaskEditor.drive`).
        Decodes in flight are waited for and dropped. The target view follows when the target is the
        decoded last frame. Frames given as an array are kept.
        """
        if self.decode is None:
            return
        for fut in self._futures.values():
            fut.cancel()
        wait(list(self._futures.values()))
        self._futures.clear()
        self._cache.clear()
        if not self._target_given:
            self.target = self.frame(len(self.ts) - 1)
            if len(self.row) == 3:
                self.row.update(2, vertices=self.target)
        self.show_frame(self._k)

    def filmstrip_indices(self, n=None):
        """Frame indices of the filmstrip: ``n`` (default ``static_frames``) evenly spaced grid
        points from t = 0 to t = 1, both included (fewer when the grid has fewer frames)."""
        n = self.static_frames if n is None else int(n)
        if n < 2:
            raise ValueError(f"a filmstrip needs n >= 2 frames, got {n}")
        K = len(self.ts)
        return np.unique(np.round(np.linspace(0, K - 1, min(n, K))).astype(int))

    def filmstrip(self, n=None, size=(2.6, 2.6)):
        """PNG bytes of the interpolated shape at several times side by side (decoding the frames it
        needs), followed by the target when it was given apart from the frames; the view and
        colours of the middle viewer. This is the player's saved picture.

        Args:
            n: number of times from 0 to 1 (default ``static_frames``).
            size: (width, height) in inches per panel.
        """
        v = self.viewer
        ks = self.filmstrip_indices(n)
        meshes = [(self.frame(k), self.F, v.rgb) for k in ks]
        titles = [f"{self.titles[1]}, t = {self.ts[k]:.2f}" for k in ks]
        ons = [v.colors_on] * len(ks)
        if self._target_given:
            tv = self.row[len(self.row) - 1] if len(self.row) == 3 else v
            meshes.append((self.target, self.F, tv.rgb))
            titles.append(self.titles[2])
            ons.append(tv.colors_on)
        return render_row(meshes, titles=titles, ons=ons, view=v.view, size=size)

    # -- controls -------------------------------------------------------------------------
    def show_frame(self, k):
        """Show frame k in the middle view (what the slider and Play call)."""
        k = int(k)
        self._direction = 1 if k >= self._k else -1
        self._k = k
        self.viewer.update(vertices=self.frame(k))
        self._prefetch(k)

    def _on_t(self, change):
        k = int(round(change["new"] * (len(self.ts) - 1)))
        if self.play.value != k:
            self.play.value = k          # triggers show_frame through _on_play
        else:
            self.show_frame(k)

    def _on_play(self, change):
        k = int(change["new"])
        t = float(self.ts[k])
        if abs(self.t_slider.value - t) > 1e-12:
            self.t_slider.unobserve(self._on_t, names="value")
            self.t_slider.value = t
            self.t_slider.observe(self._on_t, names="value")
        self.show_frame(k)

    def close(self):
        """Stop the background worker and close the widgets."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        self.widget.close()

    def _repr_mimebundle_(self, **kwargs):
        return widget_bundle(self.widget, [], picture=self.filmstrip(), **kwargs)
