"""The evaluation's shared parts: method and metric names, the settings, the registry of
experiments, the context every experiment reads and the outcome it returns.

An experiment is one function ``f(ctx: Context) -> Outcome`` registered with
:func:`experiment`. It reads the dataset, the models, the settings and the shared decoders
from the :class:`Context`, adds one metric row per item and method to its :class:`Outcome`
(with the item's subset: a motion, a part mask, a remesh kind), and :func:`records` turns the
rows into the flat records of the JSON (the mean over the items of each method and metric, with
``n``, ``units`` and ``translation``). Adding an experiment is writing one such function; a field
that every record carries is one line in :func:`records`.

>>> sorted(SHORT_SETTINGS)
['arap_iters', 'arap_steps', 'max_items', 'n_samples']
>>> out = Outcome()
>>> out.add("identity", {"rms_over_diag": 0.25}, "test")
>>> out.add("identity", {"rms_over_diag": 0.75}, "test")
>>> [(r["method"], r["metric"], r["value"], r["n"]) for r in records(out.rows, "reconstruction", "hand")]
[('identity', 'rms_over_diag', 0.5, 2)]
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import metrics as M

__all__ = ["LEARNED", "BASELINE_METHODS", "REFERENCES", "COMPANIONS", "METRICS", "EvalSettings", "SHORT_SETTINGS",
           "Experiment", "REGISTRY", "experiment", "Context", "Outcome", "Scorer", "Learned", "records",
           "centroid_aligned"]

LEARNED = ("pandas", "pandas_meanpool", "pandas_maxpool", "pandas_no_normal", "pandas_signed", "njf")
BASELINE_METHODS = ("linear", "jacobian_interp", "arap")
REFERENCES = ("identity", "ground_truth", "input", "vertex_blend", "registration")

#: checkpoint names of a family's companions (``{family}`` is the PaNDaS checkpoint's name)
COMPANIONS = {
    "njf": "njf_{family}",
    "pandas_meanpool": "{family}_meanpool",
    "pandas_maxpool": "{family}_maxpool",
    "pandas_no_normal": "{family}_no_normal",
    "pandas_signed": "{family}_signed",
}

_DIAG = "fraction of the ground truth's bounding-box diagonal"
_SOURCE_DIAG = "fraction of the source's bounding-box diagonal"
#: metric -> (units, translation)
METRICS = {
    "mse": ("squared units of the data (mean over vertices of the squared distance)", "target_centroid"),
    "mse_as_solved": ("squared units of the data (mean over vertices of the squared distance)", "as_solved"),
    "rms_over_diag": (_DIAG, "target_centroid"),
    "rms_over_diag_as_solved": (_DIAG, "as_solved"),
    "cosd": ("unitless, mean over faces of 1 - n.n' (0 to 2)", "invariant"),
    "normal_angle": ("degrees, mean over faces", "invariant"),
    "edge_distortion": ("unitless, mean over edges of |l / l_source - 1|", "invariant"),
    "area_distortion": ("unitless, mean over faces of |A / A_source - 1|", "invariant"),
    "locality": ("unitless, mean displacement outside the mask over inside", "as_solved"),
    "chamfer": (_DIAG, "target_centroid"),
    "chamfer_as_solved": (_DIAG, "as_solved"),
    "hausdorff": (_DIAG, "target_centroid"),
    "hausdorff_as_solved": (_DIAG, "as_solved"),
    "code_ratio": ("unitless, code change from remeshing over code change between poses", "invariant"),
    "rms_over_diag_coarse": ("fraction of the bounding-box diagonal of the ground truth carried to the coarse mesh",
                             "target_centroid"),
    "partial_rms_over_diag": (_SOURCE_DIAG, "as_solved"),
    "partial_rms_over_diag_inside": (_SOURCE_DIAG + ", over the vertices a masked face touches", "as_solved"),
    "partial_rms_over_diag_outside": (_SOURCE_DIAG + ", over the vertices no masked face touches", "as_solved"),
    "outside_displacement_mean": (_SOURCE_DIAG + ", mean over the vertices no masked face touches", "as_solved"),
    "outside_displacement_max": (_SOURCE_DIAG + ", largest over the vertices no masked face touches", "as_solved"),
}


@dataclass
class EvalSettings:
    """Settings of an evaluation (recorded in the JSON).

    Attributes:
        handle_fraction: ARAP handles as a fraction of the vertices (at least 3).
        arap_iters: ARAP local-global iterations per frame.
        arap_steps: frames of the straight handle path when only the end is wanted
            (reconstruction, local, scan).
        n_samples: surface samples per mesh for CD and HD; sample_seed: their seed.
        max_items: if > 0, at most this many items per experiment (test poses, motions, partial
            poses, scans) and identity: the short-run switch.
        scan_faces: the ``remeshed/`` variant the correspondence-free targets are built on (0: the
            dataset's first); scan_corruption: their noise, holes and misalignment
            (:data:`pandas_nb.evaluate.free.SCAN_CORRUPTION`).
    """

    handle_fraction: float = 0.03
    arap_iters: int = 50
    arap_steps: int = 8
    n_samples: int = 10000
    sample_seed: int = 0
    max_items: int = 0
    scan_faces: int = 0
    scan_corruption: dict = field(default_factory=lambda: dict(SCAN_CORRUPTION))

    @classmethod
    def for_environment(cls, environ=None) -> "EvalSettings":
        """The settings of this run: the defaults, or :data:`SHORT_SETTINGS` when the short-run
        switch ``PANDAS_NB_FAST`` is set to anything but ``""`` or ``"0"`` in ``environ``
        (default ``os.environ``); what ``python -m pandas_nb evaluate`` and the course use.

        >>> EvalSettings.for_environment({}).max_items, EvalSettings.for_environment({"PANDAS_NB_FAST": "1"}).max_items
        (0, 2)
        """
        env = os.environ if environ is None else environ
        return cls(**SHORT_SETTINGS) if env.get("PANDAS_NB_FAST", "") not in ("", "0") else cls()


#: the corruption of the correspondence-free track's targets (see :mod:`pandas_nb.evaluate.free`)
SCAN_CORRUPTION = {"noise": 0.003, "holes": 4, "hole_radius": 0.025, "max_angle": 35.0, "max_shift": 0.1}

#: the short-run evaluation of ``PANDAS_NB_FAST=1`` (tests, CI): every experiment on at most two
#: items, fewer surface samples and ARAP iterations
SHORT_SETTINGS = {"max_items": 2, "n_samples": 2000, "arap_iters": 10, "arap_steps": 4}


# -------------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class Experiment:
    """A registered experiment: its ``name`` (the records' ``experiment``), the function that runs
    it, and whether it runs when no experiments are named (``default``)."""

    name: str
    run: Callable
    default: bool = True
    track: str = "oracle"


#: name -> :class:`Experiment`, in the order they run (and their records come)
REGISTRY: dict[str, Experiment] = {}


def experiment(name: str, default: bool = True, track: str = "oracle"):
    """Register the decorated function ``f(ctx: Context) -> Outcome`` as experiment ``name``.

    ``default=False``: the experiment runs only when it is named (``experiments=[...]``,
    ``--experiments``). ``track``: ``"free"`` (every method gets the same scan-like target, no
    correspondences) or ``"oracle"`` (the baselines get the target in correspondence or landmarks).
    """
    if track not in ("free", "oracle"):
        raise ValueError(f"experiment track must be 'free' or 'oracle', got {track!r}")

    def register(fn):
        if name in REGISTRY:
            raise ValueError(f"experiment {name!r} is registered twice")
        REGISTRY[name] = Experiment(name, fn, default, track)
        return fn

    return register


# --------------------------------------------------------------------------------- outcome


class Outcome:
    """What one experiment produced: metric rows per method, each with the subset of its item, one
    example to draw, and per-method summaries (JSON-able sheets); or the reason it was skipped."""

    def __init__(self, skipped: str | None = None):
        self.skipped = skipped
        self.rows: dict = {}
        self.subsets: dict = {}
        self.example: dict | None = None
        self.summaries: dict = {}

    @classmethod
    def skip(cls, reason: str) -> "Outcome":
        """An outcome without rows: the experiment did not run, for ``reason``."""
        return cls(skipped=reason)

    def add(self, method: str, row: dict, subset: str) -> None:
        """One item's metrics ``row`` (metric -> value) for ``method``, in ``subset``."""
        self.rows.setdefault(method, []).append(row)
        self.subsets.setdefault(method, []).append(subset)

    def extend(self, method: str, rows, subset: str) -> None:
        """Several items of one subset."""
        for row in rows:
            self.add(method, row, subset)


def records(per_method_rows: dict, experiment: str, family, track: str | None = None) -> list:
    """The records of rows ``{method: [metric dict, ...]}``: one per method and metric, the mean
    over the rows that have it (non-finite values left out), with ``n``, ``units``, ``translation``
    (:data:`METRICS`), ``family`` and, when given, ``track``."""
    out = []
    for method, rows in per_method_rows.items():
        for metric in dict.fromkeys(k for r in rows for k in r):
            vals = [r[metric] for r in rows if metric in r and np.isfinite(r[metric])]
            if not vals:
                continue
            units, translation = METRICS[metric]
            out.append({"method": method, "experiment": experiment, "metric": metric, "value": float(np.mean(vals)),
                        "n": len(vals), "units": units, "translation": translation, "family": family,
                        **({} if track is None else {"track": track})})
    return out


# --------------------------------------------------------------------------------- scoring


def centroid_aligned(X, T) -> np.ndarray:
    """``X`` moved so that its vertex mean is ``T``'s (the ``target_centroid`` translation)."""
    return X - X.mean(0) + T.mean(0)


class Scorer:
    """Metrics of a prediction ``X`` (n, 3) on the dataset's faces against a ground truth ``T``,
    with the surface samplings of the ground truths kept for CD and HD."""

    def __init__(self, F, settings: EvalSettings):
        self.F, self.s = F, settings
        self._samplings: dict = {}

    def sampling(self, key, T) -> M.SurfaceSampling:
        """The surface sampling of ground truth ``T`` (drawn once per ``key``)."""
        if key not in self._samplings:
            self._samplings[key] = M.SurfaceSampling(T, self.F, self.s.n_samples, self.s.sample_seed)
        return self._samplings[key]

    def registered(self, X, T, source=None, surface_key=None) -> dict:
        """Registered metrics; with ``source`` also the distortion against it; with ``surface_key``
        also CD and HD on the sampling cached under that key."""
        diag = M.bounding_box_diagonal(T)
        Xc = centroid_aligned(X, T)
        out = {"mse": M.mse(Xc, T), "mse_as_solved": M.mse(X, T),
               "rms_over_diag": M.rms_over_diag(Xc, T), "rms_over_diag_as_solved": M.rms_over_diag(X, T),
               "cosd": M.normal_cosine_distance(X, T, self.F), "normal_angle": M.normal_angle(X, T, self.F)}
        if source is not None:
            out["edge_distortion"] = M.edge_length_distortion(X, source, self.F)
            out["area_distortion"] = M.area_distortion(X, source, self.F)
        if surface_key is not None:
            out.update(self.surface(X, T, surface_key, diag))
        return out

    def surface(self, X, T, key, diag=None) -> dict:
        """CD and HD of ``X`` to ``T`` over ``T``'s diagonal, centroid-aligned and as solved."""
        diag = M.bounding_box_diagonal(T) if diag is None else diag
        s = self.sampling(key, T)
        out = {}
        for suffix, Y in (("", centroid_aligned(X, T)), ("_as_solved", X)):
            out["chamfer" + suffix] = M.chamfer(Y, self.F, T, self.F, samples_a=s, samples_b=s) / diag
            out["hausdorff" + suffix] = M.hausdorff(Y, self.F, T, self.F, samples_a=s, samples_b=s) / diag
        return out


class Learned:
    """A learned model's decodes on one source, through one :class:`~pandas_nb.interpolate.Interpolator`
    (the code path of PaNDaS' frames, masked or not)."""

    def __init__(self, model, V_S, F):
        from ..interpolate import Interpolator

        self.model = model
        self.ctx_S = model.prepare(V_S, F)
        self.ip = Interpolator(model, self.ctx_S, code=np.zeros(model.config.arch.code_dim))

    def codes(self, meshes) -> np.ndarray:
        """(N, r) codes ``z(T) - z(S)`` of a list of ``(V, F)`` (any connectivity)."""
        from ..interpolate import encode

        return encode(self.model, self.ctx_S, list(meshes))

    def decode(self, Z, mask=None) -> np.ndarray:
        """(N, n, 3) decodes of the codes ``Z (N, r)`` on the source, optionally under a per-face mask."""
        return np.stack([self.ip.decode(z, mask=mask) for z in np.atleast_2d(Z)])


# --------------------------------------------------------------------------------- context


class Context:
    """What every experiment reads: the dataset, the settings, the learned models (loaded), the
    methods asked for, the decoders shared between experiments, and the timing.

    Args:
        ds: the dataset (:class:`pandas_nb.dataset.Dataset`).
        models: method name -> loaded model (eval mode).
        methods: the method names to run (``None``: every model, baseline and reference).
        settings: :class:`EvalSettings`.
    """

    def __init__(self, ds, models: dict, methods, settings: EvalSettings):
        self.ds, self.settings = ds, settings
        self.F, self.n = ds.F, ds.V.shape[1]
        self.family = ds.family
        self.models = dict(models)
        self._methods = None if methods is None else set(methods)
        self.baselines = [b for b in BASELINE_METHODS if self.wants(b)]
        self.scorer = Scorer(self.F, settings)
        #: the identities whose motions, partial poses and scans are scored: each on its own rest pose
        self.identities = [(k, int(src)) for k, src in enumerate(ds.sources)]
        self.test = self.take(int(i) for i in ds.split("test")) if "test" in ds.meta.get("splits", {}) else []
        self.timing: dict = {}
        #: what experiments share besides the decoders (targets, registrations), by key
        self.cache: dict = {}
        self._decoders: dict = {}
        #: (method, segment) -> decoded in-between frames, shared by the experiments that score them
        self.in_between: dict = {}

    def wants(self, method: str) -> bool:
        """Whether ``method`` is among the methods asked for."""
        return self._methods is None or method in self._methods

    def take(self, items) -> list:
        """The items an experiment scores: all, or the first ``settings.max_items``."""
        items = list(items)
        return items[: self.settings.max_items] if self.settings.max_items > 0 else items

    def tag(self, name: str, k: int) -> str:
        """The subset name of an item of identity ``k`` (``name@id<k>`` when there are several)."""
        return name if len(self.identities) == 1 else f"{name}@id{k}"

    @property
    def arap_options(self) -> dict:
        """The ARAP options of :class:`~pandas_nb.baselines.BaselineInterpolator`."""
        s = self.settings
        return dict(handle_fraction=s.handle_fraction, max_iter=s.arap_iters, arap_steps=s.arap_steps)

    def learned(self, src: int) -> dict:
        """name -> :class:`Learned` on the source ``V[src]`` (one per model and source, shared by
        the experiments)."""
        for name, model in self.models.items():
            if (name, src) not in self._decoders:
                self._decoders[(name, src)] = Learned(model, self.ds.V[src], self.F)
        return {name: self._decoders[(name, src)] for name in self.models}

    def clock(self, experiment: str, method: str, t0: float) -> None:
        """Add the time since ``t0`` to ``method``'s seconds in ``experiment``."""
        times = self.timing.setdefault(experiment, {})
        times[method] = times.get(method, 0.0) + time.perf_counter() - t0

