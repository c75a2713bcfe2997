"""The experiments on the dataset's registered ground truth: one function each, registered in run
order (see :mod:`pandas_nb.evaluate` for what each measures).

Every learned model decodes on the source S of the item (the rest pose of its identity) through
the context's shared :class:`~pandas_nb.evaluate.context.Learned` decoders. The in-between frames
of the named motions are decoded once (:func:`in_between_frames`) and scored by two experiments,
``interpolation`` and ``normal_ablation``, whichever runs first.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import metrics as M
from ..baselines import ARAPInterpolation, BaselineInterpolator, farthest_point_samples, handle_count
from ..masks import mask_from_parts, vertex_to_face_mask
from ..poisson import untouched_vertices
from .context import Context, Outcome, centroid_aligned, experiment

__all__ = ["motion_segments", "keyframe_segments", "remeshes", "Segment", "motion_problems", "in_between_frames", "reconstruction",
           "interpolation", "local", "local_binary", "scan", "remesh_code", "normal_ablation"]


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


# ----------------------------------------------------------------------- in-between frames


@dataclass(frozen=True)
class Segment:
    """One interpolation problem: the run of frames ``a .. b`` of a named motion of identity ``k``
    (source ``src``); its inner frames are scored at ``t = (k - a) / (b - a)``."""

    k: int
    src: int
    motion: str
    a: int
    b: int

    def times(self) -> np.ndarray:
        """(b - a - 1,) the times of the inner frames."""
        return (np.arange(self.a + 1, self.b) - self.a) / (self.b - self.a)


def keyframe_segments(keyframes) -> list[tuple[int, int]]:
    """Runs ``(a, b)`` between consecutive keyframe frames; a run without an inner frame is dropped.

    >>> keyframe_segments([0, 3, 5, 6, 8])
    [(0, 3), (3, 5), (6, 8)]
    """
    k = [int(x) for x in keyframes]
    return [(a, b) for a, b in zip(k[:-1], k[1:]) if b - a >= 2]


def motion_problems(ctx: Context) -> list[Segment]:
    """Every segment of every named motion (the motions: at most ``max_items``), in order: from
    one keyframe to the next where the dataset lists the keyframes (staggered paths, which bend in
    between), else every linear run of the parameters (:func:`motion_segments`)."""
    ds = ctx.ds
    runs = ctx.take((k, src, motion, params[motion], keys.get(motion))
                    for k, src in ctx.identities
                    for params, keys in [(ds.sequence_params_of(k), ds.sequence_keyframes_of(k))]
                    for motion in sorted(params))
    return [Segment(k, src, motion, a, b) for k, src, motion, params, keys in runs
            for a, b in (keyframe_segments(keys) if keys is not None else motion_segments(params))]


def _frames(ctx: Context, seg: Segment) -> np.ndarray:
    return ctx.ds.sequences_of(seg.k)[seg.motion]


def in_between_frames(ctx: Context, name: str, seg: Segment, experiment_name: str) -> np.ndarray:
    """(len(seg.times()), n, 3) decodes of learned model ``name`` at the inner frames of ``seg``:
    ``(1 - t) z_A + t z_B`` on the source. Computed once per model and segment (kept in
    ``ctx.in_between``; the time counts for ``experiment_name``, the first to ask)."""
    key = (name, seg)
    if key not in ctx.in_between:
        t0 = time.perf_counter()
        frames, ts = _frames(ctx, seg), seg.times()
        L = ctx.learned(seg.src)[name]
        za, zb = L.codes([(frames[seg.a], ctx.F), (frames[seg.b], ctx.F)])
        ctx.in_between[key] = L.decode((1 - ts)[:, None] * za + ts[:, None] * zb)
        ctx.clock(experiment_name, name, t0)
    return ctx.in_between[key]


# ------------------------------------------------------------------------------ experiments


@experiment("reconstruction")
def reconstruction(ctx: Context) -> Outcome:
    """The test poses, decoded from their codes; ARAP from sparse handles."""
    if not ctx.test:
        return Outcome.skip("the dataset has no test split")
    ds, F, out = ctx.ds, ctx.F, Outcome()
    for i in ctx.test:
        src = int(ds.source_of[i])
        S, T, key = ds.V[src], ds.V[i], ("pose", i)
        preds = {}
        for name, L in ctx.learned(src).items():
            t0 = time.perf_counter()
            preds[name] = L.decode(L.codes([(T, F)]))[0]
            ctx.clock("reconstruction", name, t0)
        if "arap" in ctx.baselines:
            t0 = time.perf_counter()
            preds["arap"] = BaselineInterpolator("arap", S, T, F, **ctx.arap_options).frame(1.0)
            ctx.clock("reconstruction", "arap", t0)
        if ctx.wants("identity"):
            preds["identity"] = S
        for name, X in preds.items():
            out.add(name, ctx.scorer.registered(X, T, surface_key=key), ctx.tag("test", ds.identity_of(i)))
        if out.example is None:
            out.example = {"target": T, "methods": preds}
    return out


@experiment("interpolation")
def interpolation(ctx: Context) -> Outcome:
    """Every in-between frame of every named motion against the generator's frames."""
    if not any(ctx.ds.sequences_of(k) for k, _ in ctx.identities):
        return Outcome.skip("the dataset has no named motions")
    F, out = ctx.F, Outcome()
    for seg in motion_problems(ctx):
        S, frames, ts = ctx.ds.V[seg.src], _frames(ctx, seg), seg.times()
        gts = frames[seg.a + 1:seg.b]
        sub = ctx.tag(seg.motion, seg.k)
        preds = {name: in_between_frames(ctx, name, seg, "interpolation") for name in ctx.models}
        for base in ctx.baselines:
            t0 = time.perf_counter()
            preds[base] = BaselineInterpolator(base, frames[seg.a], frames[seg.b], F, **ctx.arap_options).frames(ts)
            ctx.clock("interpolation", base, t0)
        for name, X in preds.items():
            out.extend(name, (ctx.scorer.registered(x, g, source=S) for x, g in zip(X, gts)), sub)
        if ctx.wants("ground_truth"):
            out.extend("ground_truth", ({"edge_distortion": M.edge_length_distortion(g, S, F),
                                         "area_distortion": M.area_distortion(g, S, F)} for g in gts), sub)
        if out.example is None:
            out.example = {"motion": seg.motion, "segment": (seg.a, seg.b), "t": ts, "ground_truth": gts,
                           "start": frames[seg.a], "end": frames[seg.b], "methods": preds}
    return out


def _local(ctx: Context, binary: bool, experiment_name: str) -> Outcome:
    ds, F, out = ctx.ds, ctx.F, Outcome()
    partials = ctx.take((k, src, item) for k, src in ctx.identities for item in ds.partials_of(k))
    if not partials:
        return Outcome.skip("the dataset has no ground-truth partial poses")
    if binary and ds.labels is None:
        return Outcome.skip("the dataset has no part labels for the binary masks")
    for k, src, item in partials:
        S, GT = ds.V[src], item["V"]
        T = item["target"] if item.get("target") is not None else ds.V[int(item["pose_index"])]
        if binary:
            mask = mask_from_parts(F, ds.labels, list(item.get("affected_parts") or item["parts"]),
                                   part_names=ds.part_names, rule="min")
        else:
            mask = vertex_to_face_mask(F, np.clip(item["mask"], 0.0, 1.0), rule="mean")
        inside = ~untouched_vertices(F, mask > 0, ctx.n)
        sub = ctx.tag("+".join(item.get("parts") or [item["name"]]), k)
        preds = {}
        for name, L in ctx.learned(src).items():
            t0 = time.perf_counter()
            preds[name] = L.decode(L.codes([(T, F)]), mask=mask)[0]
            ctx.clock(experiment_name, name, t0)
        for base in ctx.baselines:
            t0 = time.perf_counter()
            preds[base] = BaselineInterpolator(base, S, T, F, mask=mask, **ctx.arap_options).frame(1.0)
            ctx.clock(experiment_name, base, t0)
        if ctx.wants("identity"):
            preds["identity"] = S
        for name, X in preds.items():
            r = ctx.scorer.registered(X, GT)
            if name != "identity":
                r["locality"] = M.locality(X, S, inside)
            out.add(name, r, sub)
        if out.example is None:
            out.example = {"item": item["name"], "mask": mask, "target": T, "ground_truth": GT, "methods": preds}
    return out


@experiment("local")
def local(ctx: Context) -> Outcome:
    """The dataset's ground-truth partial poses, under the soft mask of the moved parts (their
    skinning weight carried to faces)."""
    return _local(ctx, binary=False, experiment_name="local")


@experiment("local_binary")
def local_binary(ctx: Context) -> Outcome:
    """The dataset's ground-truth partial poses, under the binary mask of the moved parts (the
    faces whose three vertices are labelled with one of them: what a user paints)."""
    return _local(ctx, binary=True, experiment_name="local_binary")


@experiment("scan")
def scan(ctx: Context) -> Outcome:
    """The dataset's scans, aligned back with their stored map, as targets; CD and HD to the truth."""
    import igl

    ds, F, s, out = ctx.ds, ctx.F, ctx.settings, Outcome()
    scans = ctx.take((k, src, sc) for k, src in ctx.identities for sc in ds.scans_of(k))
    if not scans:
        return Outcome.skip("the dataset has no scans")
    for k, src, sc in scans:
        S = ds.V[src]
        Vs, Fs = sc.aligned(), sc.F
        GT = ds.V[sc.pose_index]
        key = ("pose", sc.pose_index)
        preds = {}
        for name, L in ctx.learned(src).items():
            t0 = time.perf_counter()
            preds[name] = L.decode(L.codes([(Vs, Fs)]))[0]
            ctx.clock("scan", name, t0)
        if "arap" in ctx.baselines:
            t0 = time.perf_counter()
            b = farthest_point_samples(S, handle_count(ctx.n, s.handle_fraction))
            landmarks = igl.point_mesh_squared_distance(GT[b], Vs, Fs)[2]
            preds["arap"] = ARAPInterpolation(S, F, b, landmarks, s.arap_iters)(1.0, s.arap_steps)
            ctx.clock("scan", "arap", t0)
        if ctx.wants("identity"):
            preds["identity"] = S
        for name, X in preds.items():
            out.add(name, ctx.scorer.registered(X, GT, surface_key=key), ctx.tag("scan", k))
        if ctx.wants("input"):
            diag = M.bounding_box_diagonal(GT)
            own = M.SurfaceSampling(Vs, Fs, s.n_samples, s.sample_seed + 1)
            gs = ctx.scorer.sampling(key, GT)
            out.add("input", {"chamfer_as_solved": M.chamfer(Vs, Fs, GT, F, samples_a=own, samples_b=gs) / diag,
                              "hausdorff_as_solved": M.hausdorff(Vs, Fs, GT, F, samples_a=own, samples_b=gs) / diag},
                    ctx.tag("scan", k))
        if out.example is None:
            out.example = {"scan": (Vs, Fs), "ground_truth": GT, "methods": preds}
    return out


@experiment("remesh_code")
def remesh_code(ctx: Context) -> Outcome:
    """Code change from remeshing a test pose over the code change between test poses."""
    ds, F = ctx.ds, ctx.F
    groups: dict = {}
    for i in ctx.test:
        groups.setdefault(int(ds.source_of[i]), []).append(i)
    groups = {src: poses for src, poses in groups.items() if len(poses) >= 2}
    if not ctx.models:
        return Outcome.skip("no learned model to encode with")
    if not groups:
        return Outcome.skip("needs at least two test poses of one source")
    scan_of = {sc.pose_index: sc for k, _ in ctx.identities for sc in ds.scans_of(k)}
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
    out = Outcome()
    first = next(iter(groups.values()))[0]
    out.example = {"pose": first, "remeshes": meshes[first], "methods": {}}
    for src, poses in groups.items():
        for name, L in ctx.learned(src).items():
            t0 = time.perf_counter()
            Z = L.codes([(ds.V[i], F) for i in poses])
            D = np.linalg.norm(Z[:, None] - Z[None], axis=-1)
            pose_dist = D.sum(1) / (len(poses) - 1)
            for a, i in enumerate(poses):
                kinds = list(meshes[i])
                Zr = L.codes([meshes[i][kind] for kind in kinds])
                for kind, z, x in zip(kinds, Zr, L.decode(Zr)):
                    out.add(name, {"code_ratio": float(np.linalg.norm(z - Z[a]) / pose_dist[a]),
                                   "rms_over_diag": M.rms_over_diag(centroid_aligned(x, ds.V[i]), ds.V[i])}, kind)
                    if i == first:
                        out.example["methods"].setdefault(name, {})[kind] = x
            ctx.clock("remesh_code", name, t0)
    return out


@experiment("normal_ablation")
def normal_ablation(ctx: Context) -> Outcome:
    """Normals of the in-between frames of ``pandas`` and ``pandas_no_normal``."""
    present = [m for m in ("pandas", "pandas_no_normal") if m in ctx.models]
    segments = motion_problems(ctx)
    if "pandas_no_normal" not in present or not segments:
        return Outcome.skip("needs the pandas_no_normal model and named motions")
    F, out = ctx.F, Outcome()
    for m in present:
        for seg in segments:
            gts = _frames(ctx, seg)[seg.a + 1:seg.b]
            X = in_between_frames(ctx, m, seg, "normal_ablation")
            out.extend(m, ({"cosd": M.normal_cosine_distance(x, g, F), "normal_angle": M.normal_angle(x, g, F),
                            "rms_over_diag": M.rms_over_diag(centroid_aligned(x, g), g)} for x, g in zip(X, gts)),
                       "in-between")
    return out
