r"""The correspondence-free track: every method gets the source mesh and a scan-like target in its
own frame, and nothing else (the paper's setting).

A target is a registered pose ``X`` of the dataset carried onto another mesh of the same rest
surface (the dataset's ``remeshed/faces_C`` variant of the identity, an independent meshing at
another density: :class:`pandas_nb.augment.Triangulation`), with Gaussian noise, holes and a
random rigid map drawn from the item's seed (:data:`SCAN_CORRUPTION`). The corruption differs
from every one used in training (:data:`TRAINING_CORRUPTION`).

Every method then sees the same input, the source ``S`` and the target ``(V_T, F_T)``:

* all of them: the target rigidly aligned onto the source by the project's trimmed ICP
  (:func:`pandas_nb.align.rigid_align`, principal-axes starts); the learned models (PaNDaS, its
  ablations, the NJF-style model) encode that aligned target with their own encoders;
* the baselines that need correspondences get them from a practitioner's pipeline: the source
  registered non-rigidly onto the aligned target (trimesh's ``registration.nricp_sumner``,
  :func:`register`), then ``linear``, ``jacobian_interp`` and ``arap`` (or local ARAP under a
  mask) toward that registered target ``R``. The reference ``registration`` is ``R`` itself
  (what linear and Jacobian interpolation return at ``t = 1``). No landmark comes from the
  ground truth.

Scores are against the ground truth on the source's connectivity: RMS/diag as solved (where each
method put it: the primary number) and translation-removed, CD and HD to the ground-truth surface,
cosd.

>>> sorted(SCAN_CORRUPTION)
['hole_radius', 'holes', 'max_angle', 'max_shift', 'noise']
"""

from __future__ import annotations

import time
import zlib

import numpy as np

from .. import metrics as M
from ..align import rigid_align
from ..augment import Triangulation
from ..baselines import BaselineInterpolator
from ..masks import mask_from_parts
from ..mesh import random_rigid
from ..poisson import untouched_vertices
from .context import SCAN_CORRUPTION, Context, Outcome, experiment

__all__ = ["SCAN_CORRUPTION", "TRAINING_CORRUPTION", "FreeTarget", "register", "free_targets", "item_seed",
           "binary_part_mask", "scan_reconstruction", "scan_interpolation", "scan_local"]

# SCAN_CORRUPTION (from .context): Gaussian noise (std, share of the diagonal), holes (count,
# geodesic radius as a share of the diagonal), rigid misalignment (rotation angle up to
# ``max_angle`` degrees about a random axis, translation up to ``max_shift`` of the diagonal)
#: what training saw (for the record): the hand's augmentation (:class:`pandas_nb.config.TrainConfig`
#: ``augment_noise``, ``augment_holes``, ``augment_hole_radius`` on the 1250- and 2500-face variants)
#: and data_synth's scans (:func:`data_synth.scan`: twice the template's faces, up to 20 degrees and
#: 0.05 of the diagonal)
TRAINING_CORRUPTION = {"noise": 0.002, "holes": 2, "hole_radius": 0.04, "max_angle": 20.0, "max_shift": 0.05}


def item_seed(*parts) -> int:
    """A deterministic seed of an item's integer ``parts``."""
    return int(np.random.SeedSequence([abs(int(p)) for p in parts]).generate_state(1)[0])


class FreeTarget:
    """One correspondence-free target: the corrupted mesh in its own frame, aligned by ICP.

    Attributes:
        V, F: the target in its own frame (k, 3) float64, (l, 3) int64.
        aligned: (k, 3) the target after :func:`pandas_nb.align.rigid_align` onto the source.
        alignment: the :class:`~pandas_nb.align.RigidAlignment`.
    """

    def __init__(self, tri: Triangulation, X, F_reg, S, seed: int, corruption: dict):
        rng = np.random.default_rng(seed)
        Y, G = tri.pose(X, F_reg, seed=seed)
        R, t = random_rigid(rng, corruption["max_angle"], corruption["max_shift"] * M.bounding_box_diagonal(Y))
        self.V, self.F = Y @ R.T + t, G
        self.alignment = rigid_align(self.V, self.F, S, F_reg)
        self.aligned = self.alignment.apply(self.V)


def register(V_S, F, V_T, F_T) -> np.ndarray:
    """(n, 3) the source ``(V_S, F)`` registered non-rigidly onto the target ``(V_T, F_T)`` with
    trimesh's ``registration.nricp_sumner`` (its default schedule; closest points from scipy's
    KD-tree on the target's vertices, ``use_faces=False``, so that no spatial-index package is
    needed): a result in correspondence with the source."""
    import trimesh
    from trimesh.registration import nricp_sumner

    src = trimesh.Trimesh(np.asarray(V_S, np.float64), np.asarray(F, np.int64), process=False)
    tgt = trimesh.Trimesh(np.asarray(V_T, np.float64), np.asarray(F_T, np.int64), process=False)
    return np.asarray(nricp_sumner(src, tgt, use_faces=False), np.float64)


def binary_part_mask(F, labels, part_names, parts) -> np.ndarray:
    """(m,) float64 0/1 mask of the faces whose three vertices lie in the named ``parts`` (what a
    user paints on the part labels)."""
    return mask_from_parts(F, labels, list(parts), part_names=part_names, rule="min")


def free_targets(ctx: Context):
    """identity k -> :class:`~pandas_nb.augment.Triangulation` of its remeshed variant (the one
    with ``settings.scan_faces`` faces, default the dataset's first), or ``None`` with the reason
    when the dataset has no variant."""
    rem = ctx.ds.remeshed
    if not rem:
        return None, ("the dataset has no remeshed/ variant to build scan-like targets on "
                      "(make it with data_synth make --remeshed-faces C)")
    faces = ctx.settings.scan_faces or sorted(rem)[0]
    if faces not in rem:
        return None, f"no remeshed variant with {faces} faces (available: {sorted(rem)})"
    if "free_tri" not in ctx.cache:
        r, c = rem[faces], ctx.settings.scan_corruption
        tris = {}
        for k, src in ctx.identities:
            row = int(np.flatnonzero(r.pose_index == src)[0])
            tris[k] = Triangulation.from_mesh(ctx.ds.V[src], ctx.F, r.V[row], r.F, holes=c["holes"],
                                              hole_radius=c["hole_radius"], noise=c["noise"], name=f"faces_{faces}")
        ctx.cache["free_tri"] = tris
    return ctx.cache["free_tri"], None


def _target(ctx: Context, k: int, src: int, pose, X=None, start=None) -> FreeTarget:
    """The target of dataset pose ``pose`` of identity ``k`` (or of the frame ``X``, ``pose`` then
    a tuple of integers naming it), aligned onto ``start = (name, V)`` (default the identity's
    rest pose); one per key, its corruption drawn from the key."""
    key = ("free_target", k, pose, None if start is None else start[0])
    if key not in ctx.cache:
        tris, _ = free_targets(ctx)
        X = ctx.ds.V[pose] if X is None else X
        S = ctx.ds.V[src] if start is None else start[1]
        seed = item_seed(ctx.settings.sample_seed, k, *(pose if isinstance(pose, tuple) else (pose,)))
        ctx.cache[key] = FreeTarget(tris[k], X, ctx.F, S, seed, ctx.settings.scan_corruption)
    return ctx.cache[key]


def _registered(ctx: Context, key, V_S, target: FreeTarget, experiment_name: str) -> np.ndarray:
    ck = ("free_registration", key)
    if ck not in ctx.cache:
        t0 = time.perf_counter()
        ctx.cache[ck] = register(V_S, ctx.F, target.aligned, target.F)
        ctx.clock(experiment_name, "registration", t0)
    return ctx.cache[ck]


def _free_test_items(ctx: Context) -> list:
    ds = ctx.ds
    rows = [int(i) for i in ds.split("test")] if "test" in ds.meta.get("splits", {}) else []
    if "test_identities" in ds.meta.get("splits", {}):
        rows += [int(i) for i in ds.split("test_identities")]
    per = {}
    for i in rows:
        per.setdefault(ds.identity_of(i), []).append(i)
    # an identity's rest pose is its source: decoding or registering it onto itself is exact by
    # construction for ``identity`` and says nothing about a method, so it is not an item
    return [(k, src, i) for k, src in ctx.identities for i in ctx.take([j for j in per.get(k, []) if j != src])]


@experiment("scan_reconstruction", track="free")
def scan_reconstruction(ctx: Context) -> Outcome:
    """Test poses of every identity as scan-like targets in their own frame; each method's result
    against the pose."""
    tris, why = free_targets(ctx)
    if tris is None:
        return Outcome.skip(why)
    items = _free_test_items(ctx)
    if not items:
        return Outcome.skip("the dataset has no test poses")
    ds, F, out = ctx.ds, ctx.F, Outcome()
    for k, src, i in items:
        S, GT, key = ds.V[src], ds.V[i], ("pose", i)
        tg = _target(ctx, k, src, i)
        preds = {}
        for name, L in ctx.learned(src).items():
            t0 = time.perf_counter()
            preds[name] = L.decode(L.codes([(tg.aligned, tg.F)]))[0]
            ctx.clock("scan_reconstruction", name, t0)
        R = _registered(ctx, ("rest", k, i), S, tg, "scan_reconstruction")
        if ctx.wants("registration"):
            preds["registration"] = R
        if "arap" in ctx.baselines:
            t0 = time.perf_counter()
            preds["arap"] = BaselineInterpolator("arap", S, R, F, **ctx.arap_options).frame(1.0)
            ctx.clock("scan_reconstruction", "arap", t0)
        if ctx.wants("identity"):
            preds["identity"] = S
        sub = ctx.tag("test", k)
        for name, X in preds.items():
            out.add(name, ctx.scorer.registered(X, GT, surface_key=key), sub)
        if ctx.wants("input"):
            out.add("input", _input_scores(ctx, tg, GT, key), sub)
        if out.example is None:
            out.example = {"scan": (tg.V, tg.F), "aligned": tg.aligned, "ground_truth": GT, "methods": preds}
    return out


def _input_scores(ctx: Context, tg: FreeTarget, GT, key) -> dict:
    s = ctx.settings
    diag = M.bounding_box_diagonal(GT)
    own = M.SurfaceSampling(tg.aligned, tg.F, s.n_samples, s.sample_seed + 1)
    gs = ctx.scorer.sampling(key, GT)
    return {"chamfer_as_solved": M.chamfer(tg.aligned, tg.F, GT, ctx.F, samples_a=own, samples_b=gs) / diag,
            "hausdorff_as_solved": M.hausdorff(tg.aligned, tg.F, GT, ctx.F, samples_a=own, samples_b=gs) / diag}


@experiment("scan_interpolation", track="free")
def scan_interpolation(ctx: Context) -> Outcome:
    """Every segment ``a .. b`` of every named motion (see
    :func:`~pandas_nb.evaluate.experiments.motion_problems`): from frame ``a`` (the source mesh of the
    problem) toward a scan-like target of frame ``b``; the inner frames against the generator's."""
    from .experiments import motion_problems

    tris, why = free_targets(ctx)
    if tris is None:
        return Outcome.skip(why)
    if not any(ctx.ds.sequences_of(k) for k, _ in ctx.identities):
        return Outcome.skip("the dataset has no named motions")
    F, out = ctx.F, Outcome()
    for seg in motion_problems(ctx):
        S, frames, ts = ctx.ds.V[seg.src], ctx.ds.sequences_of(seg.k)[seg.motion], seg.times()
        A, gts = frames[seg.a], frames[seg.a + 1:seg.b]
        frame_key = (zlib.crc32(seg.motion.encode()), seg.b)
        tg = _target(ctx, seg.k, seg.src, frame_key, X=frames[seg.b], start=((seg.motion, seg.a), A))
        preds = {}
        for name, L in ctx.learned(seg.src).items():
            t0 = time.perf_counter()
            za, zb = L.codes([(A, F), (tg.aligned, tg.F)])
            preds[name] = L.decode((1 - ts)[:, None] * za + ts[:, None] * zb)
            ctx.clock("scan_interpolation", name, t0)
        R = _registered(ctx, ("motion", seg), A, tg, "scan_interpolation")
        for base in ctx.baselines:
            t0 = time.perf_counter()
            preds[base] = BaselineInterpolator(base, A, R, F, **ctx.arap_options).frames(ts)
            ctx.clock("scan_interpolation", base, t0)
        sub = ctx.tag(seg.motion, seg.k)
        for name, X in preds.items():
            out.extend(name, (ctx.scorer.registered(x, g, source=S) for x, g in zip(X, gts)), sub)
        if out.example is None:
            out.example = {"motion": seg.motion, "segment": (seg.a, seg.b), "t": ts, "ground_truth": gts,
                           "start": A, "scan": (tg.V, tg.F), "methods": preds}
    return out


@experiment("scan_local", track="free")
def scan_local(ctx: Context) -> Outcome:
    """The dataset's partial poses: a masked edit toward a scan-like target of the full pose, under
    the binary mask of the named parts, against the partial pose."""
    tris, why = free_targets(ctx)
    if tris is None:
        return Outcome.skip(why)
    ds, F, out = ctx.ds, ctx.F, Outcome()
    partials = ctx.take((k, src, item) for k, src in ctx.identities for item in ds.partials_of(k))
    if not partials:
        return Outcome.skip("the dataset has no ground-truth partial poses")
    if ds.labels is None:
        return Outcome.skip("the dataset has no part labels for the binary masks")
    for k, src, item in partials:
        pose = int(item["pose_index"])
        S, GT = ds.V[src], item["V"]
        mask = binary_part_mask(F, ds.labels, ds.part_names, item.get("affected_parts") or item["parts"])
        inside = ~untouched_vertices(F, mask > 0, ctx.n)
        if item.get("target") is None:
            tg, reg_key = _target(ctx, k, src, pose), ("rest", k, pose)
        else:  # the full pose with the parts' ancestors at rest: one target per item
            tg = _target(ctx, k, src, (pose, int(item["row"])), X=item["target"])
            reg_key = ("rest", k, pose, int(item["row"]))
        preds = {}
        for name, L in ctx.learned(src).items():
            t0 = time.perf_counter()
            preds[name] = L.decode(L.codes([(tg.aligned, tg.F)]), mask=mask)[0]
            ctx.clock("scan_local", name, t0)
        R = _registered(ctx, reg_key, S, tg, "scan_local")
        for base in ctx.baselines:
            t0 = time.perf_counter()
            preds[base] = BaselineInterpolator(base, S, R, F, mask=mask, **ctx.arap_options).frame(1.0)
            ctx.clock("scan_local", base, t0)
        if ctx.wants("identity"):
            preds["identity"] = S
        sub = ctx.tag("+".join(item.get("parts") or [item["name"]]), k)
        for name, X in preds.items():
            r = ctx.scorer.registered(X, GT, surface_key=("partial", k, item["name"]))
            if name != "identity":
                r["locality"] = M.locality(X, S, inside)
            out.add(name, r, sub)
        if out.example is None:
            out.example = {"item": item["name"], "mask": mask, "scan": (tg.V, tg.F), "ground_truth": GT,
                           "methods": preds}
    return out

