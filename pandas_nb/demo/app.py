r"""The classroom demo as one widget app: pick a model and a target, paint a mask, play, mix, save.

:class:`DemoApp` builds the whole page of ``pandas-nb demo`` (served without code by Voilà, see
:mod:`pandas_nb.demo`) for a list of shipped model names. It is the one place of the presentation
layer that loads checkpoints and galleries (:class:`DemoModel`); the widgets of :mod:`pandas_nb.viz`
it shows only take the arrays and callables given to them. For the chosen model it shows

- a gallery of the model's target poses (:mod:`pandas_nb.gallery`, thumbnails rendered at build time);
- three views with one camera: the source coloured by the mask (the :class:`~pandas_nb.viz.MaskEditor`'s
  view: double-click to place the geodesic ball), the learned masked interpolation
  :math:`\gamma(t) = \mathrm{decode}(u,\, t\, M z)` and the target, with a Play button and a t slider;
- the locality of the edit as a number, updated with every frame (:func:`pandas_nb.metrics.displacement_outside`);
- pose mixing region by region, :math:`z_j = \sum_i M_{i,j} z_i` over the gallery's regions
  (:func:`pandas_nb.interpolate.mix_codes`), in a fourth view;
- saving the mask (``.npy``) and the frames (a frame folder, :mod:`pandas_nb.frames`, plus what the
  command line needs to redo them) under one output folder, and loading a mask file.

All frames of one model come from one :class:`~pandas_nb.interpolate.Interpolator` built on the
source by :class:`DemoModel` (local features ``u`` and the Poisson factorisation once); target codes are encoded on
first use and kept. A slider step is one generator pass on the masked faces, one solve and one
buffer upload; frames are cached per t until the mask or the target changes.

Inputs the page cannot accept (a file name that leaves the output folder, a malformed upload)
raise ``ValueError`` in the functions below; the app shows the message on the page.
"""
from __future__ import annotations

import html
import io
import os
from pathlib import Path

import numpy as np

from ..checkpoint import load_checkpoint, pretrained
from ..frames import write_frames
from ..gallery import check_demo_models, load_gallery
from ..interpolate import Interpolator, encode, mix_codes
from ..masks import mask_from_array
from ..mesh import save_mesh
from ..metrics import displacement_outside
from ..viz import MaskEditor, PoseMixer
from ..viz.mask import mask_colors
from ..viz.viewer import Viewer, make_camera

__all__ = ["DemoApp", "DemoModel", "close_tree", "output_path", "preload", "read_mask_upload"]

#: RGB of the target view (plain numbers: a colour name would import matplotlib on the first view)
TARGET_RGB = (0.79, 0.72, 0.61)


# ----------------------------------------------------------------------------- plain functions
def output_path(folder, name, suffix=None):
    """The path ``folder/name``, refused unless it stays inside ``folder``.

    Args:
        folder: the output folder the user chose (need not exist yet).
        name: a relative file or folder name typed on the page (sub-folders allowed).
        suffix: required suffix such as ``".npy"`` (added when ``name`` has none), or None.

    Returns:
        absolute ``Path`` inside ``folder`` (links resolved).

    Raises:
        ValueError: an empty name, an absolute path, ``..``, a link that leads out of ``folder``,
            the folder itself, or another suffix than ``suffix``.

    >>> output_path("/tmp/out", "masks/index.npy", ".npy").as_posix()
    '/tmp/out/masks/index.npy'
    >>> output_path("/tmp/out", "../x.npy", ".npy")
    Traceback (most recent call last):
    ...
    ValueError: '../x.npy' leaves the output folder /tmp/out: give a name inside it, without '..'
    """
    root = Path(folder).resolve()
    if not isinstance(name, str) or not name.strip():
        raise ValueError("give a file name, e.g. 'my_mask.npy'")
    name = name.strip()
    if "\x00" in name:
        raise ValueError(f"{name!r} holds a NUL character")
    rel = Path(name)
    if rel.is_absolute():
        raise ValueError(f"{name!r} is an absolute path: give a name inside the output folder {root}")
    if ".." in rel.parts:
        raise ValueError(f"{name!r} leaves the output folder {root}: give a name inside it, without '..'")
    if not rel.parts:
        raise ValueError(f"{name!r} is the output folder itself: give a name inside it")
    if suffix is not None:
        if rel.suffix == "":
            rel = rel.with_name(rel.name + suffix)
        elif rel.suffix.lower() != suffix:
            raise ValueError(f"{name!r}: this file must end in {suffix}")
    path = (root / rel).resolve()
    if path == root:
        raise ValueError(f"{name!r} is the output folder itself: give a name inside it")
    if root not in path.parents:
        raise ValueError(f"{name!r} leads out of the output folder {root} (through a link)")
    return path


def read_mask_upload(filename, content, F, n_vertices):
    """Read an uploaded ``.npy`` mask (per face or per vertex) as an (m,) per-face mask.

    Args:
        filename: the uploaded file's name (for the messages).
        content: its bytes.
        F: (m, 3) faces of the source; n_vertices: n.

    Raises:
        ValueError: not a plain ``.npy`` array, or a wrong length or range (the message names the file).
    """
    if not str(filename).lower().endswith(".npy"):
        raise ValueError(f"{filename}: a mask file is a .npy array (numpy.save), got another kind of file")
    try:
        arr = np.load(io.BytesIO(bytes(content)), allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise ValueError(f"{filename} is not a readable .npy array: {err}") from err
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"{filename} holds an archive of several arrays, not one mask")
    try:
        return mask_from_array(arr, F, n_vertices)
    except ValueError as err:
        raise ValueError(f"{filename}: {err}") from err


def close_tree(widget):
    """Close ``widget`` and every widget it holds (children, layouts, pythreejs scene objects,
    cameras, controls), so that a rebuilt page leaves no live widgets behind."""
    from ipywidgets import Widget

    seen, stack = set(), [widget]
    while stack:
        w = stack.pop()
        if id(w) in seen or w.comm is None:
            continue
        seen.add(id(w))
        for key in w.keys:
            value = getattr(w, key, None)
            if isinstance(value, dict):
                value = list(value.values())
            stack.extend(x for x in (value if isinstance(value, (list, tuple)) else [value]) if isinstance(x, Widget))
        w.close()


def _html_message(text, ok=True):
    colour = "#1b5e20" if ok else "#b71c1c"
    return f'<span style="color:{colour}">{html.escape(text)}</span>'


def _percent(x):
    return "n/a" if not np.isfinite(x) else f"{100 * x:.3f}%"


# ----------------------------------------------------------------------------- the app
#: models loaded once before the kernels are forked (:func:`preload`): (name, gallery_dir) -> DemoModel
_PRELOADED = {}


def preload(models=None, gallery_dir=None):
    """Load the :class:`DemoModel` of each model, with the codes of all its gallery targets, for every
    :class:`DemoApp` of this process and of the processes forked from it (the demo's model server,
    :mod:`pandas_nb.demo.forkserver`). Also decodes one frame, so that what the first decode sets up
    is shared too. Returns the model names."""
    names = check_demo_models(models, gallery_dir)
    for name in names:
        if (name, gallery_dir) in _PRELOADED:
            continue
        st = DemoModel(name, gallery_dir)
        for target in st.gallery.target_names:
            st.code(target)
        st.interpolator.decode(0.5 * st.code(st.gallery.target_names[0]))
        _PRELOADED[(name, gallery_dir)] = st
    return names


class DemoModel:
    """One shipped model as the demo uses it: its gallery, its network, an interpolator on the
    gallery's source and the target codes encoded so far. The only place the demo loads a
    checkpoint or a gallery.

    Args:
        name: a shipped model name with a checkpoint and a gallery.
        gallery_dir: folder of the galleries (default the package's).

    Attributes:
        name; gallery (:class:`~pandas_nb.gallery.Gallery`); model (the network); ctx (the source's context); interpolator
        (:class:`~pandas_nb.interpolate.Interpolator` on the source); codes (dict target -> (r,)).
    """

    def __init__(self, name, gallery_dir=None):
        self.name = name
        self.gallery = load_gallery(name, gallery_dir)
        self.model = load_checkpoint(pretrained(name))
        V, F = self.gallery.V, self.gallery.F
        self.ctx = self.model.prepare(V, F)
        self.interpolator = Interpolator(self.model, self.ctx, code=np.zeros(self.model.config.arch.code_dim))
        self.codes = {}

    def code(self, target):
        """(r,) code z(T) - z(S) of a gallery target (encoded once)."""
        if target not in self.codes:
            self.codes[target] = encode(self.model, self.ctx, [(self.gallery.target(target), self.gallery.F)])[0]
        return self.codes[target]


class DemoApp:
    """The classroom demo page (see the module docstring).

    Args:
        models: shipped model names (each needs a checkpoint and a gallery); default
            :func:`pandas_nb.gallery.demo_models` (ValueError for a name without both).
        out_dir: the folder saved masks and frames go to (created on the first save).
        n_steps: number of t values of the player (>= 2).
        view_size: width and height of each 3D view in pixels.
        gallery_dir: folder of the galleries (default the package's).

    Attributes:
        widget: the page. model_dropdown, target_buttons, t_slider, play, locality, mix_locality,
        message, mask_name, frames_name, save_mask_button, save_frames_button, upload: controls.
        editor (:class:`~pandas_nb.viz.MaskEditor`), interp_view, target_view (Viewers), mixer
        (:class:`~pandas_nb.viz.PoseMixer`): the parts of the current model, rebuilt on a switch.
        state: the current model's :class:`DemoModel` (``state.gallery``, network and codes); models
        are loaded when first shown and kept.
    """

    def __init__(self, models=None, *, out_dir="demo_output", n_steps=21, view_size=300, gallery_dir=None):
        import ipywidgets as W

        self.models = check_demo_models(models, gallery_dir)
        if int(n_steps) < 2:
            raise ValueError(f"n_steps must be >= 2, got {n_steps}")
        self.out_dir = Path(out_dir).resolve()
        self.ts = np.linspace(0.0, 1.0, int(n_steps))
        self.view_size = int(view_size)
        self.gallery_dir = gallery_dir
        self._states = {}
        self._frames = {}
        self.editor = self.mixer = self.interp_view = self.target_view = None
        self.target = None

        self.model_dropdown = W.Dropdown(options=self.models, value=self.models[0], description="model")
        self.model_dropdown.add_class("pandas-nb-demo-model")
        self.message = W.HTML()
        self.message.add_class("pandas-nb-demo-message")
        self.gallery_box = W.HBox(layout=W.Layout(flex_flow="row wrap"))
        self.target_buttons = {}
        K = len(self.ts)
        self.t_slider = W.FloatSlider(value=1.0, min=0.0, max=1.0, step=1.0 / (K - 1), description="t",
                                      readout_format=".2f", continuous_update=True)
        self.play = W.Play(value=K - 1, min=0, max=K - 1, step=1, interval=100, description="play")
        self.play.observe(self._on_play, names="value")
        self.t_slider.observe(self._on_t, names="value")
        self.t_slider.add_class("pandas-nb-demo-t")
        self.locality = W.HTML()
        self.locality.add_class("pandas-nb-demo-locality")
        self.mix_locality = W.HTML()
        self.views_box = W.HBox(layout=W.Layout(flex="0 0 auto"))
        self.mask_controls = W.VBox(layout=W.Layout(margin="0 0 0 12px"))
        self.mixer_box = W.HBox()
        self.mask_name = W.Text(value="mask.npy", description="mask file", style={"description_width": "initial"})
        self.frames_name = W.Text(value="frames", description="frames folder", style={"description_width": "initial"})
        self.save_mask_button = W.Button(description="save mask (.npy)")
        self.save_frames_button = W.Button(description="save frames (.obj)")
        for w, css in [(self.mask_name, "mask-name"), (self.frames_name, "frames-name"),
                       (self.save_mask_button, "save-mask"), (self.save_frames_button, "save-frames")]:
            w.add_class(f"pandas-nb-demo-{css}")
        self.save_mask_button.on_click(lambda _: self._guarded(self.save_mask, self.mask_name.value))
        self.save_frames_button.on_click(lambda _: self._guarded(self.save_frames, self.frames_name.value))
        self.upload = W.FileUpload(accept=".npy", multiple=False, description="load a mask")
        self.upload.add_class("pandas-nb-demo-upload")
        self.upload.observe(self._on_upload, names="value")
        files = W.VBox([
            W.HTML(f"<b>Save and load</b> &nbsp; files go under <code>{html.escape(str(self.out_dir))}</code>"),
            W.HBox([self.mask_name, self.save_mask_button]),
            W.HBox([self.frames_name, self.save_frames_button]),
            self.upload])
        self.title = W.HTML("<h2 style='margin:4px 0'>PaNDaS: learned shape interpolation with localized control</h2>")
        self.widget = W.VBox([
            self.title,
            W.HBox([self.model_dropdown, self.message], layout=W.Layout(align_items="center")),
            W.HTML("<b>Target pose</b> (click one)"), self.gallery_box,
            W.HBox([self.views_box, self.mask_controls]),
            W.HBox([self.play, self.t_slider]), self.locality,
            W.HTML("<b>Mix poses region by region</b>: each region takes the code of the target you pick"),
            self.mixer_box, self.mix_locality, files])
        self.widget.add_class("pandas-nb-demo")
        self.model_dropdown.observe(self._on_model, names="value")
        self.select_model(self.models[0])

    # -- models and targets -------------------------------------------------------------------
    @property
    def state(self):
        """The current model's :class:`DemoModel`."""
        return self._states[self.model_dropdown.value]

    def _state(self, name):
        if name not in self.models:
            raise ValueError(f"unknown model {name!r}; this demo shows {self.models}")
        if name not in self._states:
            shared = _PRELOADED.get((name, self.gallery_dir))
            self._states[name] = shared if shared is not None else DemoModel(name, self.gallery_dir)
        return self._states[name]

    def select_model(self, name):
        """Show model ``name``: its gallery, its mask editor, its views and its mixer (rebuilt)."""
        import ipywidgets as W

        st = self._state(name)
        if self.model_dropdown.value != name:
            self.model_dropdown.value = name       # observer calls select_model again
            return
        g = st.gallery
        old = [*self.gallery_box.children, *self.views_box.children, *self.mask_controls.children,
               *self.mixer_box.children]
        old += [w.widget for w in (self.editor, self.mixer, self.interp_view, self.target_view) if w is not None]
        old += [v.wireframe_box for v in (self.interp_view, self.target_view) if v is not None]   # not in a tree
        old += [w.viewer.wireframe_box for w in (self.editor, self.mixer) if w is not None]
        for w in old:
            close_tree(w)
        self._frames = {}
        size = self.view_size
        allV = np.concatenate([g.V[None], g.V[None] + g.displacements]).reshape(-1, 3)
        cam = make_camera(allV, 1.0, elev=g.view[0], azim=g.view[1])
        view = dict(width=size, height=size, camera=cam, elev=g.view[0], azim=g.view[1],
                    static_fallback=False, controls=False)
        c, r, f = g.ball
        diag = g.diagonal
        self.editor = MaskEditor(g.V, g.F, g.labels, g.part_names if g.labels is not None else None,
                                 center=c, radius=r * diag, falloff=f * diag, **view)
        self.interp_view = Viewer(g.V, g.F, mask_colors(self.editor.mask_vertices), **view)
        self.target = g.target_names[0]
        self.target_view = Viewer(g.target(self.target), g.F, np.tile(TARGET_RGB, (len(g.V), 1)), **view)
        self.editor.on_change(self._on_mask)

        regions = g.region_names
        initial = {regions[i]: g.target_names[i % len(g.target_names)] for i in range(min(3, len(regions)))}
        self.mixer = PoseMixer(g.V, g.F, self._mix, regions=regions, targets=g.target_names,
                               c=mask_colors(np.zeros(len(g.V))), initial=initial, **view)
        for d in self.mixer.dropdowns.values():
            d.observe(self._on_mix, names="value")

        self.target_buttons = {}
        tiles = []
        for name_t, png in zip(g.target_names, g.thumbnails):
            b = W.Button(description=name_t, layout=W.Layout(width=f"{size // 3}px"))
            b.on_click(lambda _, t=name_t: self._guarded(self.select_target, t))
            self.target_buttons[name_t] = b
            img = W.Image(value=png, format="png", layout=W.Layout(width=f"{size // 3}px"))
            tiles.append(W.VBox([img, b], layout=W.Layout(margin="0 6px 0 0")))
        self.gallery_box.children = tiles

        def titled(title, renderer, css):
            box = W.VBox([title, renderer], layout=W.Layout(flex="0 0 auto", margin="0 4px 0 0"))
            box.add_class(css)     # CSS hooks: the browser test finds the views by them
            return box

        self._interp_title = W.HTML()
        self._target_title = W.HTML()
        self.views_box.children = [
            titled(W.HTML("<b>mask: double-click to place the ball</b>"), self.editor.viewer.renderer,
                   "pandas-nb-demo-mask-view"),
            titled(self._interp_title, self.interp_view.renderer, "pandas-nb-demo-interp-view"),
            titled(self._target_title, self.target_view.renderer, "pandas-nb-demo-target-view")]
        e = self.editor
        parts = W.GridBox(e.part_boxes, layout=W.Layout(grid_template_columns="repeat(3, max-content)",
                                                        grid_gap="0px 10px"))
        self.mask_controls.children = ([W.HTML("<b>Mask</b>: parts")] if e.part_boxes else []) + [
            parts, e.ball_box, e.radius_slider, e.falloff_slider, e.loaded_box, e.status]
        self.mixer_box.children = [
            titled(W.HTML("<b>mixed pose</b>"), self.mixer.viewer.renderer, "pandas-nb-demo-mix-view"),
            W.VBox([*self.mixer.dropdowns.values()], layout=W.Layout(margin="0 0 0 12px"))]
        e.status.add_class("pandas-nb-demo-status")
        e.radius_slider.add_class("pandas-nb-demo-radius")
        self._mark_target()
        self._on_mix(None)
        self.show_frame(self._k)
        self.message.value = _html_message(f"{name}: {len(g.V)} vertices, {len(g.F)} faces, "
                                           f"{len(g.target_names)} targets")
        return True

    def _on_model(self, change):
        if self._guarded(self.select_model, change["new"]) is False:
            self.model_dropdown.unobserve(self._on_model, names="value")
            self.model_dropdown.value = change["old"]
            self.model_dropdown.observe(self._on_model, names="value")

    def select_target(self, name):
        """Interpolate towards gallery target ``name`` (the right view shows it)."""
        g = self.state.gallery
        X = g.target(name)
        self.target = name
        self._frames = {}
        self.target_view.update(vertices=X)
        self._mark_target()
        self.show_frame(self._k)

    def _mark_target(self):
        for t, b in self.target_buttons.items():
            b.button_style = "info" if t == self.target else ""
        self._target_title.value = f"<b>target: {self.target}</b>"

    # -- frames --------------------------------------------------------------------------------
    @property
    def _k(self):
        return int(round(self.t_slider.value * (len(self.ts) - 1)))

    def frame(self, k):
        """(n, 3) frame ``gamma(ts[k])`` for the current target and mask (cached until either changes)."""
        k = int(k)
        if not 0 <= k < len(self.ts):
            raise ValueError(f"frame index {k} is outside 0..{len(self.ts) - 1}")
        if k not in self._frames:
            st = self.state
            self._frames[k] = st.interpolator.decode(self.ts[k] * st.code(self.target), mask=self.editor.mask_faces)
        return self._frames[k]

    def show_frame(self, k):
        """Decode (or reuse) frame k, draw it and update the locality numbers."""
        X = self.frame(k)
        self.interp_view.update(vertices=X)
        g = self.state.gallery
        d = displacement_outside(X, g.V, g.F, self.editor.mask_faces)
        self.last_locality = d
        self._interp_title.value = f"<b>PaNDaS, t = {self.ts[k]:.2f}</b>"
        if d["n_outside"]:
            text = (f"outside the mask ({d['n_outside']} vertices): mean displacement "
                    f"<b>{_percent(d['mean_outside'])}</b>, max {_percent(d['max_outside'])} of the diagonal")
        else:
            text = "every vertex is inside the mask"
        self.locality.value = f"{text}; inside: mean {_percent(d['mean_inside'])}"

    def _on_t(self, change):
        k = int(round(change["new"] * (len(self.ts) - 1)))
        if self.play.value != k:
            self.play.value = k            # shows the frame through _on_play
        else:
            self.show_frame(k)

    def _on_play(self, change):
        k = int(change["new"])
        if abs(self.t_slider.value - self.ts[k]) > 1e-12:
            self.t_slider.unobserve(self._on_t, names="value")
            self.t_slider.value = float(self.ts[k])
            self.t_slider.observe(self._on_t, names="value")
        self.show_frame(k)

    def _on_mask(self, editor):
        self._frames = {}
        self.interp_view.update(colors=mask_colors(editor.mask_vertices))
        self.show_frame(self._k)

    # -- mixing --------------------------------------------------------------------------------
    def mixed_code(self, assignment):
        """(m, r) code ``sum_i M_i z_i`` for a dict region -> target name or None."""
        st = self.state
        chosen = [(r, t) for r, t in assignment.items() if t is not None]
        if not chosen:
            return np.zeros((len(st.gallery.F), st.model.config.arch.code_dim))
        codes = np.stack([st.code(t) for _, t in chosen])
        return mix_codes(codes, np.stack([st.gallery.region(r) for r, _ in chosen]))

    def mix_mask(self, assignment):
        """(m,) faces that some region assigned to a target covers (the sum of their masks, clipped)."""
        g = self.state.gallery
        chosen = [g.region(r) for r, t in assignment.items() if t is not None]
        return np.clip(np.sum(chosen, axis=0), 0, 1) if chosen else np.zeros(len(g.F))

    def _mix(self, assignment):
        return self.state.interpolator.decode(self.mixed_code(assignment))

    def _on_mix(self, change):
        g = self.state.gallery
        M = self.mix_mask(self.mixer.assignment)
        vertex = np.zeros(len(g.V))
        np.maximum.at(vertex, g.F.ravel(), np.repeat(M, 3))
        self.mixer.viewer.update(colors=mask_colors(vertex))
        d = displacement_outside(self.mixer.vertices, g.V, g.F, M)
        used = sorted({t for t in self.mixer.assignment.values() if t})
        text = (f"mixed from {len(used)} target{'s' if len(used) != 1 else ''} ({', '.join(used) or 'none'}); ")
        if d["n_outside"]:
            text += (f"outside the mixed regions: mean displacement <b>{_percent(d['mean_outside'])}</b>, "
                     f"max {_percent(d['max_outside'])} of the diagonal")
        else:
            text += "every vertex is in a mixed region"
        self.mix_locality.value = text

    # -- files ---------------------------------------------------------------------------------
    def save_mask(self, name):
        """Save the per-face mask as ``out_dir/name`` (.npy, (m,) float32); returns the path."""
        path = output_path(self.out_dir, name, ".npy")
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, self.editor.mask_faces.astype(np.float32))
        self.message.value = _html_message(f"saved the mask ({len(self.editor.mask_faces)} faces) to {path}")
        return path

    def save_frames(self, name):
        """Write the frames t = 0 .. 1 of the current interpolation into the folder ``out_dir/name``.

        Besides ``frame_000.obj ...`` the folder gets ``source.obj``, ``target.obj``, ``mask.npy``
        and ``frames.json`` (times, files, and the ``interpolate`` command that decodes the same
        frames). Returns the folder.
        """
        folder = output_path(self.out_dir, name)
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"{folder} exists and is not a folder")
        g = self.state.gallery
        folder.mkdir(parents=True, exist_ok=True)
        save_mesh(folder / "source.obj", g.V, g.F)
        save_mesh(folder / "target.obj", g.target(self.target), g.F)
        np.save(folder / "mask.npy", self.editor.mask_faces.astype(np.float32))
        command = (f"python -m pandas_nb interpolate --ckpt {g.name} --source source.obj --target target.obj "
                   f"--mask mask.npy --frames {len(self.ts)} --out frames_cli")
        meta = {"model": g.name, "target": self.target, "t": self.ts.tolist(), "source": "source.obj",
                "target_file": "target.obj", "mask": "mask.npy", "command": command}
        names = write_frames(folder, [self.frame(k) for k in range(len(self.ts))], g.F, meta)
        self.message.value = _html_message(f"saved {len(names)} frames to {folder}")
        return folder

    def load_mask(self, filename, content):
        """Add an uploaded ``.npy`` mask to the editor (see :meth:`MaskEditor.load_mask`)."""
        g = self.state.gallery
        mask = read_mask_upload(filename, content, g.F, len(g.V))
        self.editor.load_mask(mask, name=os.path.basename(str(filename)))
        self.message.value = _html_message(f"loaded the mask {os.path.basename(str(filename))}")

    def _on_upload(self, change):
        files = change["new"]
        if not files:
            return
        f = files[0]
        self._guarded(self.load_mask, f["name"], f["content"])
        self.upload.unobserve(self._on_upload, names="value")
        self.upload.value = ()
        self.upload.observe(self._on_upload, names="value")

    def _guarded(self, fn, *args):
        """Run a control's action; a bad input shows its message on the page instead of a traceback
        (and the call returns False)."""
        try:
            return fn(*args)
        except (ValueError, OSError) as err:
            self.message.value = _html_message(str(err), ok=False)
            return False

    def _repr_mimebundle_(self, **kwargs):
        return self.widget._repr_mimebundle_(**kwargs)
