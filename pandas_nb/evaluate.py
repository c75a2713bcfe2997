r"""Evaluation: PaNDaS, its ablations, the NJF-style model and the baselines, scored against the
ground truth that the dataset stores.

``python -m pandas_nb evaluate --ckpt CKPT --data DIR --json OUT [--experiments ...]`` runs
:func:`evaluate` and writes ``{"results": [{"method", "experiment", "metric", "value", ...}, ...],
"details": [...], "settings": {...}, "timing": {...}}``: ``results`` holds one record per
(method, experiment, metric), the mean over the experiment's items (with ``n``, ``units`` and
``translation``); ``details`` the same per subset (a motion, a part mask, a remesh kind).

Methods (:data:`LEARNED`, :data:`BASELINE_METHODS`, :data:`REFERENCES`):

* ``pandas`` (the checkpoint given), the ablations ``pandas_meanpool``, ``pandas_maxpool``,
  ``pandas_no_normal``, ``pandas_signed`` and ``njf`` (:mod:`pandas_nb.nn.njf`). With a shipped
  name (``--ckpt hand``) the shipped companions of that family are scored too
  (:data:`COMPANIONS`: ``njf_hand``, ``hand_meanpool``, ...), whichever are present;
* the untrained baselines ``linear``, ``jacobian_interp`` and ``arap``
  (:class:`pandas_nb.baselines.BaselineInterpolator`). They are given the target in
  correspondence (ARAP on a scan: landmarks, see below), which the learned models are not;
* references: ``identity`` (the source, unchanged), ``ground_truth`` (distortion of the true
  frames) and ``input`` (a scan itself).

Experiments (:data:`EXPERIMENTS`); every learned model decodes on the source S of the item (the
rest pose of its identity; a dataset with several identities is scored on each one's own motions,
partial poses and scans) through :class:`pandas_nb.interpolate.Interpolator` (codes from
:func:`pandas_nb.interpolate.encode`):

* ``reconstruction``: the test poses, decoded from their codes; ARAP from sparse handles (a path
  of ``arap_steps`` frames). Linear and Jacobian interpolation are exact here by construction and
  are not scored.
* ``interpolation``: every in-between frame of every named motion against the generator's frames.
  A motion is cut into runs of frames along which the pose parameters change linearly (its
  keyframe segments); each run from frame ``a`` (A) to frame ``b`` (B) is an interpolation
  problem whose inner frames ``k`` are scored at ``t = (k - a) / (b - a)``. Learned models decode
  ``(1 - t) z_A + t z_B`` on S; the baselines deform A towards B.
* ``local``: the dataset's ground-truth partial poses. The target is the full pose; the mask is
  the partial pose's vertex weight carried to faces (mean rule); the result at ``t = 1`` is
  compared with the partial pose, and :func:`pandas_nb.metrics.locality` measures how much moved
  outside the mask (the vertices no masked face touches). The partial pose keeps the parents of the
  moved parts at rest, while in the full target the region also carries its parents' motion (the
  wrist's, for a finger): every method here transfers the region as the target has it and pays
  for that difference; the ``identity`` row is the error of doing nothing.
* ``scan``: the dataset's scans (another meshing of the posed surface, noise, holes), rigidly
  aligned back with their stored map, are the targets; CD and HD to the ground-truth posed
  surface. ARAP gets landmarks: its handles are driven to the closest scan points of their
  ground-truth positions.
* ``remesh_code``: ``code_ratio`` is the distance between the code of a test pose and the code of
  a remesh of it, over the mean distance between the codes of the test poses; remeshes are
  ``subdivided`` (libigl's midpoint upsample), ``remeshed`` (upsampled, then decimated back to
  the original face count: a new triangulation at the same density), the pose's ``scan`` and the
  dataset's own remeshed variants (``faces_C``) when it has them.
  ``rms_over_diag`` is the error of the decode of the remesh's code.
* ``normal_ablation``: normals of the in-between frames (``interpolation``'s frames) of
  ``pandas`` and ``pandas_no_normal``.

Translation (every record says which): ``target_centroid``, the prediction is moved so that its
vertex mean is the ground truth's (how training measures); ``as_solved`` (metric names ending in
``_as_solved``), the result where the method put it: the Poisson solve's default for learned
models (the source's vertex mean; with a mask, the untouched vertices keep their source mean),
see :mod:`pandas_nb.baselines` for the baselines; ``invariant`` for metrics that do not see it.
Units: see :data:`METRICS`; distances are fractions of the ground truth's bounding-box diagonal,
``mse`` is in squared units of the data.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import metrics as M

__all__ = [
    "EXPERIMENTS", "LEARNED", "BASELINE_METHODS", "REFERENCES", "COMPANIONS", "METRICS", "EvalSettings", "SHORT_SETTINGS",
    "Evaluation", "companion_checkpoints", "motion_segments", "remeshes", "evaluate", "add_parser", "run_cli",
]

EXPERIMENTS = ("reconstruction", "interpolation", "local", "scan", "remesh_code", "normal_ablation")
LEARNED = ("pandas", "pandas_meanpool", "pandas_maxpool", "pandas_no_normal", "pandas_signed", "njf")
BASELINE_METHODS = ("linear", "jacobian_interp", "arap")
REFERENCES = ("identity", "ground_truth", "input")

#: shipped checkpoint names of a family's companions (``{family}`` is the PaNDaS checkpoint's name)
COMPANIONS = {
    "njf": "njf_{family}",
    "pandas_meanpool": "{family}_meanpool",
    "pandas_maxpool": "{family}_maxpool",
    "pandas_no_normal": "{family}_no_normal",
    "pandas_signed": "{family}_signed",
}

_DIAG = "fraction of the ground truth's bounding-box diagonal"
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
            poses, scans): the short-run switch.
    """

    handle_fraction: float = 0.03
    arap_iters: int = 50
    arap_steps: int = 8
    n_samples: int = 10000
    sample_seed: int = 0
    max_items: int = 0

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


#: the short-run evaluation of ``PANDAS_NB_FAST=1`` (tests, CI): every experiment on at most two
#: items, fewer surface samples and ARAP iterations
SHORT_SETTINGS = {"max_items": 2, "n_samples": 2000, "arap_iters": 10, "arap_steps": 4}


@dataclass
class Evaluation:
    """What :func:`evaluate` returns: ``results`` and ``details`` (lists of records), ``settings``,
    ``timing`` (seconds per experiment and method) and, when asked, ``examples``: experiment ->
    dict with the shapes to draw (not written to JSON)."""

    results: list
    details: list
    settings: dict
    timing: dict
    examples: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The JSON document (without the examples)."""
        return {"results": self.results, "details": self.details, "settings": self.settings, "timing": self.timing}

    def value(self, method: str, experiment: str, metric: str) -> float:
        """The aggregated value of one record (``KeyError`` if absent)."""
        for r in self.results:
            if (r["method"], r["experiment"], r["metric"]) == (method, experiment, metric):
                return r["value"]
        raise KeyError((method, experiment, metric))


# ---------------------------------------------------------------------------------- helpers


def companion_checkpoints(spec: str, checkpoint_dir=None) -> tuple[dict, dict]:
    """The shipped companions of a checkpoint name: ``({method: path}, {method: missing name})``.

    Only a bare shipped name (``"hand"``, not a path) has companions; for a path both are empty.
    """
    from .checkpoint import CHECKPOINT_DIR, available

    if Path(str(spec)).is_file() or Path(str(spec)).name != str(spec) or Path(str(spec)).suffix:
        return {}, {}
    folder = CHECKPOINT_DIR if checkpoint_dir is None else Path(checkpoint_dir)
    names = set(available(folder))
    found, missing = {}, {}
    for method, pattern in COMPANIONS.items():
        name = pattern.format(family=spec)
        if name in names and (folder / f"{name}.pt").is_file():
            found[method] = folder / f"{name}.pt"
        else:
            missing[method] = name
    return found, missing


def motion_segments(params, rtol: float = 1e-6) -> list[tuple[int, int]]:
    """Maximal runs ``(a, b)`` of frames over which the parameters ``params (K, P)`` change linearly.

    A frame where the parameter path bends (a keyframe) ends one run and starts the next; a run of
    two frames (a bend between two frames) has no inner frame to score and is dropped.

    >>> P = np.array([[0.0], [1], [2], [3], [2], [1]])
    >>> motion_segments(P)
    [(0, 3), (3, 5)]
    """
    P = np.asarray(params, dtype=np.float64)
    if P.ndim != 2 or len(P) < 2:
        raise ValueError(f"motion_segments: params must be (K >= 2, P), got {P.shape}")
    tol = rtol * max(1.0, float(np.abs(P).max()))
    bend = np.abs(P[2:] - 2 * P[1:-1] + P[:-2]).max(axis=1) > tol  # at frames 1..K-2
    cuts = [0] + [int(k) + 1 for k in np.flatnonzero(bend)] + [len(P) - 1]
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b - a >= 2]


def remeshes(V, F) -> dict:
    """Other triangulations of the surface ``(V, F)``: name -> ``(V', F')``.

    ``subdivided``: libigl's midpoint upsample (4x the faces, the same surface); ``remeshed``:
    that, decimated back to ``len(F)`` faces by libigl's shortest-edge collapse (a new
    triangulation at the same density; a collapsed edge's vertex sits at its midpoint).
    """
    import igl

    Vu, Fu = igl.upsample(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))
    U, G, _, _ = igl.decimate(np.asfortranarray(Vu), np.asfortranarray(Fu.astype(np.int32)), int(len(F)))
    used = np.unique(G)
    remap = -np.ones(len(U), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return {"subdivided": (Vu, Fu), "remeshed": (np.ascontiguousarray(U[used]), remap[np.asarray(G)])}


def _centroid_aligned(X, T):
    return X - X.mean(0) + T.mean(0)


class _Scorer:
    """Metrics of a prediction ``X`` (n, 3) on the dataset's faces against a ground truth ``T``."""

    def __init__(self, F, settings: EvalSettings):
        self.F, self.s = F, settings
        self._samplings: dict = {}

    def sampling(self, key, T):
        if key not in self._samplings:
            self._samplings[key] = M.SurfaceSampling(T, self.F, self.s.n_samples, self.s.sample_seed)
        return self._samplings[key]

    def registered(self, X, T, source=None, surface_key=None) -> dict:
        """Registered metrics; with ``source`` also the distortion against it; with ``surface_key``
        also CD and HD on the sampling cached under that key."""
        diag = M.bounding_box_diagonal(T)
        Xc = _centroid_aligned(X, T)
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
        diag = M.bounding_box_diagonal(T) if diag is None else diag
        s = self.sampling(key, T)
        out = {}
        for suffix, Y in (("", _centroid_aligned(X, T)), ("_as_solved", X)):
            out["chamfer" + suffix] = M.chamfer(Y, self.F, T, self.F, samples_a=s, samples_b=s) / diag
            out["hausdorff" + suffix] = M.hausdorff(Y, self.F, T, self.F, samples_a=s, samples_b=s) / diag
        return out


class _Learned:
    """A learned model's decodes on the source, through one :class:`~pandas_nb.interpolate.Interpolator`
    (the code path of PaNDaS' frames, masked or not)."""

    def __init__(self, model, V_S, F):
        from .interpolate import Interpolator

        self.model = model
        self.ctx_S = model.prepare(V_S, F)
        self.ip = Interpolator(model, self.ctx_S, code=np.zeros(model.config.arch.code_dim))

    def codes(self, meshes) -> np.ndarray:
        """(N, r) codes ``z(T) - z(S)`` of a list of ``(V, F)`` (any connectivity)."""
        from .interpolate import encode

        return encode(self.model, self.ctx_S, list(meshes))

    def decode(self, Z, mask=None) -> np.ndarray:
        """(N, n, 3) decodes of the codes ``Z (N, r)`` on the source, optionally under a per-face mask."""
        return np.stack([self.ip.decode(z, mask=mask) for z in np.atleast_2d(Z)])


def _mean_records(rows, method, experiment, family):
    """Aggregate ``rows`` (list of metric dicts) into one record per metric (mean over items)."""
    out = []
    for metric in dict.fromkeys(k for r in rows for k in r):
        vals = [r[metric] for r in rows if metric in r and np.isfinite(r[metric])]
        if not vals:
            continue
        units, translation = METRICS[metric]
        out.append({"method": method, "experiment": experiment, "metric": metric, "value": float(np.mean(vals)),
                    "n": len(vals), "units": units, "translation": translation, "family": family})
    return out


# -------------------------------------------------------------------------------- evaluate


def evaluate(models: dict, data, experiments=None, methods=None, settings: EvalSettings | None = None,
             keep_examples: bool = False, progress: bool = False) -> Evaluation:
    """Score learned models and the baselines on a dataset with ground truth.

    Args:
        models: dict method name (one of :data:`LEARNED`) -> model (a loaded checkpoint) or a
            checkpoint path/name. May be empty (only the baselines run).
        data: a dataset folder or :class:`pandas_nb.dataset.Dataset`.
        experiments: names from :data:`EXPERIMENTS` (default all); an experiment whose data the
            dataset lacks is skipped and listed in ``settings["skipped"]``.
        methods: restrict to these method names (default: every model given, the baselines and
            the references).
        settings: :class:`EvalSettings`.
        keep_examples: keep one item per experiment (all methods' shapes) in ``examples``.
        progress: print one line per experiment.

    Returns:
        :class:`Evaluation`.
    """
    import torch

    from .baselines import ARAPInterpolation, BaselineInterpolator, farthest_point_samples, handle_count
    from .checkpoint import load_checkpoint
    from .dataset import load_dataset
    from .masks import vertex_to_face_mask
    from .poisson import untouched_vertices

    s = settings or EvalSettings()
    ds = load_dataset(data) if isinstance(data, (str, os.PathLike)) else data
    experiments = list(EXPERIMENTS if experiments is None else experiments)
    unknown = sorted(set(experiments) - set(EXPERIMENTS))
    if unknown:
        raise ValueError(f"unknown experiments {unknown}; choose from {list(EXPERIMENTS)}")
    bad = sorted(set(models) - set(LEARNED))
    if bad:
        raise ValueError(f"unknown learned methods {bad}; choose from {list(LEARNED)}")
    known = set(LEARNED) | set(BASELINE_METHODS) | set(REFERENCES)
    if methods is not None and sorted(set(methods) - known):
        raise ValueError(f"unknown methods {sorted(set(methods) - known)}; choose from {sorted(known)}")
    want = (lambda m: True) if methods is None else (lambda m: m in set(methods))
    family, F = ds.family, ds.F
    n = ds.V.shape[1]
    scorer = _Scorer(F, s)
    take = (lambda xs: list(xs)[: s.max_items]) if s.max_items > 0 else list
    arap_kw = dict(handle_fraction=s.handle_fraction, max_iter=s.arap_iters, arap_steps=s.arap_steps)

    loaded, ck_info = {}, {}
    for name, m in models.items():
        if not want(name):
            continue
        model = load_checkpoint(m) if isinstance(m, (str, os.PathLike)) else m
        model.eval()
        loaded[name] = model
        info = getattr(model, "checkpoint_info", {}) or {}
        tc, met, dat = info.get("train_config") or {}, info.get("metrics") or {}, info.get("data") or {}
        ck_info[name] = {"path": info.get("path"), "step": info.get("step"),
                         "data_fingerprint": dat.get("fingerprint"), "data_shapes": dat.get("n_shapes"),
                         "batch_size": tc.get("batch_size"), "processes": met.get("world_size", 1),
                         "train_seconds": met.get("train_seconds"), "model_config": model.config.to_dict()}
    baselines = [b for b in BASELINE_METHODS if want(b)]
    _decoders: dict = {}

    def learned(src: int) -> dict:
        """name -> :class:`_Learned` on the source ``V[src]`` (one per model and source)."""
        for name, model in loaded.items():
            if (name, src) not in _decoders:
                _decoders[(name, src)] = _Learned(model, ds.V[src], F)
        return {name: _decoders[(name, src)] for name in loaded}

    # the identities whose motions, partial poses and scans are scored: each on its own rest pose
    identities = [(k, int(src)) for k, src in enumerate(ds.sources)]
    tag = (lambda name, k: name) if len(identities) == 1 else (lambda name, k: f"{name}@id{k}")

    records, details, skipped, examples = [], [], {}, {}
    timing: dict = {}

    def clock(exp, method, t0):
        timing.setdefault(exp, {})
        timing[exp][method] = timing[exp].get(method, 0.0) + time.perf_counter() - t0

    def emit(exp, per_method_rows, subset_of):
        for method, rows in per_method_rows.items():
            records.extend(_mean_records(rows, method, exp, family))
            for sub in dict.fromkeys(subset_of[method]):
                for rec in _mean_records([r for r, k in zip(rows, subset_of[method]) if k == sub], method, exp, family):
                    details.append({**rec, "subset": sub})

    test = take(int(i) for i in ds.split("test")) if "test" in ds.meta.get("splits", {}) else []
    interp_frames: dict = {}  # method -> list of (X, GT) of the in-between frames (normal_ablation)

    with torch.no_grad():
        # ------------------------------------------------------------------ reconstruction
        if "reconstruction" in experiments:
            t_exp = time.perf_counter()
            if not test:
                skipped["reconstruction"] = "the dataset has no test split"
            else:
                rows, subs, ex = {}, {}, None
                for i in test:
                    src = int(ds.source_of[i])
                    S, T, key = ds.V[src], ds.V[i], ("pose", i)
                    preds = {}
                    for name, L in learned(src).items():
                        t0 = time.perf_counter()
                        preds[name] = L.decode(L.codes([(T, F)]))[0]
                        clock("reconstruction", name, t0)
                    if "arap" in baselines:
                        t0 = time.perf_counter()
                        preds["arap"] = BaselineInterpolator("arap", S, T, F, **arap_kw).frame(1.0)
                        clock("reconstruction", "arap", t0)
                    if want("identity"):
                        preds["identity"] = S
                    for name, X in preds.items():
                        rows.setdefault(name, []).append(scorer.registered(X, T, surface_key=key))
                        subs.setdefault(name, []).append(tag("test", ds.identity_of(i)))
                    if ex is None:
                        ex = {"target": T, "methods": preds}
                emit("reconstruction", rows, subs)
                examples["reconstruction"] = ex
            _finish(progress, "reconstruction", timing, t_exp)

        # ------------------------------------------------------------------- interpolation
        if "interpolation" in experiments or "normal_ablation" in experiments:
            t_exp = time.perf_counter()
            only_ablation = "interpolation" not in experiments
            runs = [(k, src, motion, frames, ds.sequence_params_of(k)[motion])
                    for k, src in identities for motion, frames in sorted(ds.sequences_of(k).items())]
            runs = take(runs)
            if not runs:
                skipped["interpolation"] = "the dataset has no named motions"
            else:
                rows, subs, ex = {}, {}, None
                for k, src, motion, frames, params in runs:
                    S = ds.V[src]
                    for a, b in motion_segments(params):
                        ts = (np.arange(a + 1, b) - a) / (b - a)
                        gts = frames[a + 1:b]
                        preds = {}
                        for name, L in learned(src).items():
                            if only_ablation and name not in ("pandas", "pandas_no_normal"):
                                continue
                            t0 = time.perf_counter()
                            za, zb = L.codes([(frames[a], F), (frames[b], F)])
                            preds[name] = L.decode((1 - ts)[:, None] * za + ts[:, None] * zb)
                            clock("interpolation", name, t0)
                        for base in ([] if only_ablation else baselines):
                            t0 = time.perf_counter()
                            preds[base] = BaselineInterpolator(base, frames[a], frames[b], F, **arap_kw).frames(ts)
                            clock("interpolation", base, t0)
                        for name, X in preds.items():
                            rows.setdefault(name, []).extend(scorer.registered(x, g, source=S) for x, g in zip(X, gts))
                            subs.setdefault(name, []).extend([tag(motion, k)] * len(ts))
                            interp_frames.setdefault(name, []).extend(zip(X, gts))
                        if want("ground_truth"):
                            rows.setdefault("ground_truth", []).extend(
                                {"edge_distortion": M.edge_length_distortion(g, S, F),
                                 "area_distortion": M.area_distortion(g, S, F)} for g in gts)
                            subs.setdefault("ground_truth", []).extend([tag(motion, k)] * len(ts))
                        if ex is None:
                            ex = {"motion": motion, "segment": (a, b), "t": ts, "ground_truth": gts,
                                  "start": frames[a], "end": frames[b], "methods": preds}
                if "interpolation" in experiments:
                    emit("interpolation", rows, subs)
                    examples["interpolation"] = ex
            _finish(progress, "interpolation", timing, t_exp)

        # --------------------------------------------------------------------------- local
        if "local" in experiments:
            t_exp = time.perf_counter()
            partials = take((k, src, item) for k, src in identities for item in ds.partials_of(k))
            if not partials:
                skipped["local"] = "the dataset has no ground-truth partial poses"
            else:
                rows, subs, ex = {}, {}, None
                for k, src, item in partials:
                    S, T, GT = ds.V[src], ds.V[int(item["pose_index"])], item["V"]
                    mask = vertex_to_face_mask(F, np.clip(item["mask"], 0.0, 1.0), rule="mean")
                    inside = ~untouched_vertices(F, mask > 0, n)
                    sub = tag("+".join(item.get("parts") or [item["name"]]), k)
                    preds = {}
                    for name, L in learned(src).items():
                        t0 = time.perf_counter()
                        preds[name] = L.decode(L.codes([(T, F)]), mask=mask)[0]
                        clock("local", name, t0)
                    for base in baselines:
                        t0 = time.perf_counter()
                        preds[base] = BaselineInterpolator(base, S, T, F, mask=mask, **arap_kw).frame(1.0)
                        clock("local", base, t0)
                    if want("identity"):
                        preds["identity"] = S
                    for name, X in preds.items():
                        r = scorer.registered(X, GT)
                        if name != "identity":
                            r["locality"] = M.locality(X, S, inside)
                        rows.setdefault(name, []).append(r)
                        subs.setdefault(name, []).append(sub)
                    if ex is None:
                        ex = {"item": item["name"], "mask": mask, "target": T, "ground_truth": GT, "methods": preds}
                emit("local", rows, subs)
                examples["local"] = ex
            _finish(progress, "local", timing, t_exp)

        # ---------------------------------------------------------------------------- scan
        if "scan" in experiments:
            t_exp = time.perf_counter()
            scans = take((k, src, sc) for k, src in identities for sc in ds.scans_of(k))
            if not scans:
                skipped["scan"] = "the dataset has no scans"
            else:
                import igl

                rows, subs, ex = {}, {}, None
                for k, src, sc in scans:
                    S = ds.V[src]
                    Vs, Fs = sc.aligned(), sc.F
                    GT = ds.V[sc.pose_index]
                    key = ("pose", sc.pose_index)
                    preds = {}
                    for name, L in learned(src).items():
                        t0 = time.perf_counter()
                        preds[name] = L.decode(L.codes([(Vs, Fs)]))[0]
                        clock("scan", name, t0)
                    if "arap" in baselines:
                        t0 = time.perf_counter()
                        b = farthest_point_samples(S, handle_count(n, s.handle_fraction))
                        landmarks = igl.point_mesh_squared_distance(GT[b], Vs, Fs)[2]
                        preds["arap"] = ARAPInterpolation(S, F, b, landmarks, s.arap_iters)(1.0, s.arap_steps)
                        clock("scan", "arap", t0)
                    if want("identity"):
                        preds["identity"] = S
                    for name, X in preds.items():
                        rows.setdefault(name, []).append(scorer.registered(X, GT, surface_key=key))
                        subs.setdefault(name, []).append(tag("scan", k))
                    if want("input"):
                        diag = M.bounding_box_diagonal(GT)
                        own = M.SurfaceSampling(Vs, Fs, s.n_samples, s.sample_seed + 1)
                        gs = scorer.sampling(key, GT)
                        rows.setdefault("input", []).append(
                            {"chamfer_as_solved": M.chamfer(Vs, Fs, GT, F, samples_a=own, samples_b=gs) / diag,
                             "hausdorff_as_solved": M.hausdorff(Vs, Fs, GT, F, samples_a=own, samples_b=gs) / diag})
                        subs.setdefault("input", []).append(tag("scan", k))
                    if ex is None:
                        ex = {"scan": (Vs, Fs), "ground_truth": GT, "methods": preds}
                emit("scan", rows, subs)
                examples["scan"] = ex
            _finish(progress, "scan", timing, t_exp)

        # --------------------------------------------------------------------- remesh_code
        if "remesh_code" in experiments:
            t_exp = time.perf_counter()
            groups: dict = {}
            for i in test:
                groups.setdefault(int(ds.source_of[i]), []).append(i)
            groups = {src: poses for src, poses in groups.items() if len(poses) >= 2}
            if not loaded:
                skipped["remesh_code"] = "no learned model to encode with"
            elif not groups:
                skipped["remesh_code"] = "needs at least two test poses of one source"
            else:
                scan_of = {sc.pose_index: sc for k, _ in identities for sc in ds.scans_of(k)}
                given = {}
                for faces, rm in ds.remeshed.items():
                    for r, p in enumerate(rm.pose_index):
                        given.setdefault(int(p), {})[f"faces_{faces}"] = (rm.V[r], rm.F)
                meshes = {}
                for poses in groups.values():
                    for i in poses:
                        meshes[i] = {**remeshes(ds.V[i], F), **given.get(i, {})}
                        if i in scan_of:
                            meshes[i]["scan"] = (scan_of[i].aligned(), scan_of[i].F)
                rows, subs = {}, {}
                first = next(iter(groups.values()))[0]
                ex = {"pose": first, "remeshes": meshes[first], "methods": {}}
                for src, poses in groups.items():
                    for name, L in learned(src).items():
                        t0 = time.perf_counter()
                        Z = L.codes([(ds.V[i], F) for i in poses])
                        D = np.linalg.norm(Z[:, None] - Z[None], axis=-1)
                        pose_dist = D.sum(1) / (len(poses) - 1)
                        for a, i in enumerate(poses):
                            kinds = list(meshes[i])
                            Zr = L.codes([meshes[i][kind] for kind in kinds])
                            for kind, z, x in zip(kinds, Zr, L.decode(Zr)):
                                rows.setdefault(name, []).append(
                                    {"code_ratio": float(np.linalg.norm(z - Z[a]) / pose_dist[a]),
                                     "rms_over_diag": M.rms_over_diag(_centroid_aligned(x, ds.V[i]), ds.V[i])})
                                subs.setdefault(name, []).append(kind)
                                if i == first:
                                    ex["methods"].setdefault(name, {})[kind] = x
                        clock("remesh_code", name, t0)
                emit("remesh_code", rows, subs)
                examples["remesh_code"] = ex
            _finish(progress, "remesh_code", timing, t_exp)

        # ----------------------------------------------------------------- normal_ablation
        if "normal_ablation" in experiments:
            present = [m for m in ("pandas", "pandas_no_normal") if m in interp_frames]
            if "pandas_no_normal" not in present:
                skipped["normal_ablation"] = "needs the pandas_no_normal model and named motions"
            else:
                rows = {m: [{"cosd": M.normal_cosine_distance(x, g, F), "normal_angle": M.normal_angle(x, g, F),
                             "rms_over_diag": M.rms_over_diag(_centroid_aligned(x, g), g)}
                            for x, g in interp_frames[m]] for m in present}
                emit("normal_ablation", rows, {m: ["in-between"] * len(rows[m]) for m in present})

    settings_out = {
        "data": {"path": str(getattr(ds, "path", "")), "fingerprint": ds.fingerprint, "family": family,
                 "n_shapes": int(len(ds.V)), "n_vertices": int(n), "n_faces": int(len(F)),
                 "sources": [int(x) for x in ds.sources], "seed": ds.meta.get("seed"), "n_test": len(test),
                 "motions": sorted({m for k, _ in identities for m in ds.sequences_of(k)}),
                 "n_partials": sum(len(ds.partials_of(k)) for k, _ in identities),
                 "n_scans": sum(len(ds.scans_of(k)) for k, _ in identities)},
        "evaluation": asdict(s),
        "arap_handles": handle_count(n, s.handle_fraction),
        "experiments": experiments,
        "checkpoints": ck_info,
        "baselines": baselines,
        "skipped": skipped,
    }
    return Evaluation(records, details, settings_out, timing, examples if keep_examples else {})


def _finish(progress: bool, exp: str, timing: dict, t_start: float) -> None:
    timing.setdefault(exp, {})["wall"] = time.perf_counter() - t_start
    if progress:
        print(f"evaluate: {exp} done in {timing[exp]['wall']:.1f} s", flush=True)


# ------------------------------------------------------------------------------------- CLI


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``evaluate`` subcommand to an argparse ``sub``-parsers object."""
    p = sub.add_parser(
        "evaluate", help="score a checkpoint, its companions and the baselines on a dataset with ground truth",
        description="Score PaNDaS, its ablations, the NJF-style model and the baselines (linear, Jacobian "
                    "interpolation, ARAP) against the dataset's ground truth; write a flat JSON list of "
                    "method/experiment/metric/value records.")
    p.add_argument("--ckpt", required=True,
                   help="the PaNDaS checkpoint (file or shipped name; a shipped name also brings the family's "
                        "shipped NJF-style model and ablations)")
    p.add_argument("--data", required=True, help="dataset folder (e.g. from `python -m data_synth make`)")
    p.add_argument("--json", required=True, type=Path, help="where to write the results")
    p.add_argument("--experiments", nargs="+", choices=EXPERIMENTS, default=None, help="default: all")
    p.add_argument("--methods", nargs="+", default=None,
                   help=f"only these methods (from {', '.join(LEARNED + BASELINE_METHODS + REFERENCES)})")
    p.add_argument("--with", dest="extra", action="append", default=[], metavar="METHOD=CKPT",
                   help="another learned model to score, e.g. --with njf=runs/njf.pt (repeatable)")
    p.add_argument("--no-companions", action="store_true", help="do not add the shipped companions of a name")
    p.add_argument("--samples", type=int, default=None, help="surface samples per mesh for CD and HD (default 10000)")
    p.add_argument("--arap-iters", type=int, default=None, help="ARAP iterations per frame (default 50)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run_cli)
    return p


def run_cli(args: argparse.Namespace) -> int:
    """The ``evaluate`` command. Returns the exit status."""
    from .checkpoint import resolve_checkpoint

    if args.threads > 0:
        import torch

        torch.set_num_threads(args.threads)
    models = {"pandas": resolve_checkpoint(args.ckpt)}
    missing = {}
    if not args.no_companions:
        found, missing = companion_checkpoints(args.ckpt)
        models.update(found)
    for spec in args.extra:
        method, sep, ck = spec.partition("=")
        if not sep or method not in LEARNED:
            raise ValueError(f"--with takes METHOD=CKPT with METHOD one of {list(LEARNED)}, got {spec!r}")
        models[method] = resolve_checkpoint(ck)
        missing.pop(method, None)
    s = EvalSettings.for_environment()
    if args.samples is not None:
        s.n_samples = int(args.samples)
    if args.arap_iters is not None:
        s.arap_iters = int(args.arap_iters)
    t0 = time.perf_counter()
    ev = evaluate(models, args.data, args.experiments, args.methods, s, progress=not args.quiet)
    doc = ev.to_json()
    doc["settings"]["missing_companions"] = missing
    doc["settings"]["command"] = {"ckpt": str(args.ckpt), "data": str(args.data), "experiments": args.experiments,
                                  "methods": args.methods, "with": args.extra}
    doc["timing"]["total_seconds"] = round(time.perf_counter() - t0, 2)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(doc, indent=1) + "\n")
    if not args.quiet:
        print(f"wrote {len(doc['results'])} records to {args.json} in {doc['timing']['total_seconds']:.0f} s"
              + (f" (shipped companions missing: {', '.join(missing.values())})" if missing else ""))
    return 0
