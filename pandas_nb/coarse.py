r"""Train coarse, decode fine: PaNDaS on a large mesh.

A training step costs about linearly in the number of faces, so a source of 18k faces (the ICT
face) trains several times slower than one of 2k. :func:`train_coarse` trains at a coarse
resolution and ships a model that is applied on the full mesh:

1. the source is decimated once (:func:`pandas_nb.resolution.coarse_map`), and every pose of the
   dataset is carried to the coarse mesh by the same barycentric map (:func:`coarse_dataset`);
2. PaNDaS trains there as on any dataset (:func:`pandas_nb.train.train`), with
   ``config.encode_faces`` set to the coarse face count;
3. at inference the model keeps that resolution for its global encoder only: a target of the
   source's connectivity is carried to the coarse mesh by the same map, a mesh of another
   connectivity (a scan) is decimated to the same face count, and ``u = g(S)`` and the Poisson solve
   run on the full-resolution source (:meth:`pandas_nb.nn.model.PaNDaS.encoding_context`). Nothing
   changes for the caller: :class:`~pandas_nb.interpolate.Interpolator`, the CLI and the demo use
   the model as any other. ``config.local_features_at = "coarse"`` computes ``u`` on the coarse
   source instead, each fine face taking the features of the coarse face it lies on.

:func:`evaluate_full_resolution` measures whether that transfer holds: the same held-out poses
decoded on the coarse mesh (against the poses carried there) and on the full mesh (against the
poses themselves). :func:`partial_pose_scores` decodes a full target's code under a one-sided mask
on the full mesh and compares it with the ground-truth partial pose.

The default rule (:func:`default_encode_faces`): a source above :data:`COARSE_ABOVE` faces trains
at :data:`COARSE_FACES` faces. A step's time grows about linearly with the faces (0.15 CPU s at
2000 faces, 0.29 at 4000, 0.45 at 6000 and 1.66 at 18460, a batch of 4 on one core with the
``cpu-fast`` preset, ``benchmarks/bench_coarse.py``), so a mesh of 6000 faces is about the largest
that trains in minutes on two cores; 2000 faces keeps the poses of the ICT face to 0.075% of its
diagonal (RMS error of a pose carried to the coarse mesh and back, against 0.64% for the poses'
own motion). ``docs/large_meshes.md`` has the measurements.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from .config import PaNDaSConfig, TrainConfig
from .dataset import Dataset
from .mesh import bounding_box_diagonal
from .resolution import ResolutionMap, coarse_map

__all__ = ["COARSE_ABOVE", "COARSE_FACES", "default_encode_faces", "coarse_dataset", "train_coarse",
           "evaluate_full_resolution", "partial_pose_scores", "checkpoint_scores"]

#: sources with more faces than this train at a coarse resolution by default
COARSE_ABOVE = 6000
#: the face count of that coarse resolution
COARSE_FACES = 2000


def default_encode_faces(n_faces: int) -> int:
    """The coarse face count a source of ``n_faces`` faces trains at by default: :data:`COARSE_FACES`
    above :data:`COARSE_ABOVE` faces, else 0 (full resolution).

    >>> default_encode_faces(18460), default_encode_faces(5000)
    (2000, 0)
    """
    return COARSE_FACES if int(n_faces) > COARSE_ABOVE else 0


def coarse_dataset(ds, R: ResolutionMap) -> Dataset:
    """The dataset ``ds`` carried to the coarse mesh of ``R`` (poses ``R.to_coarse(V)``).

    Splits, sources, identities, pose parameters and the family are kept; part labels go to the
    coarse vertices from the fine vertex of largest barycentric weight. Sequences, partial poses,
    scans and remeshed variants are not carried (they are read from the fine dataset). The result
    keeps ``ds``'s ``path`` and ``fingerprint``: it is a function of ``ds`` and of the model's
    ``encode_faces`` and ``decimation``, which the checkpoint stores.

    Raises:
        ValueError: ``R`` was made for another connectivity than ``ds.F``.
    """
    if R.F.shape != ds.F.shape or not np.array_equal(R.F, ds.F):
        raise ValueError(f"coarse_dataset: the map was made for a mesh of {len(R.F)} faces that is not the "
                         f"dataset's connectivity ({len(ds.F)} faces)")
    V = R.to_coarse(ds.V)
    labels = None
    if ds.labels is not None:
        labels = np.asarray(ds.labels)[np.asarray(R.down.argmax(axis=1)).ravel()]
    meta = {k: ds.meta[k] for k in ("sources", "holdout_identities", "part_names", "dof_names", "seed")
            if k in ds.meta}
    meta["coarse"] = {"faces": R.faces, "method": R.method, "fine_faces": int(len(ds.F)),
                      "fine_vertices": int(ds.V.shape[1])}
    extra = {}
    if "sources" in ds.meta:
        extra["source_of"] = np.asarray(ds.source_of, np.int32)
        if ds.identity_index is not None:
            extra["identity_index"] = np.asarray(ds.identity_index, np.int32)
    out = Dataset.from_arrays(V, R.F_c, splits=ds.meta["splits"], source_index=ds.source_index, family=ds.family,
                              labels=labels, params=ds.params, meta_extra=meta, extra_arrays=extra or None)
    out.path, out.fingerprint = ds.path, ds.fingerprint
    return out


def _load(data):
    if isinstance(data, Dataset):
        return data
    from .dataset import load_dataset

    return load_dataset(data)


def train_coarse(data, out=None, model_config: PaNDaSConfig | None = None, train_config: TrainConfig | None = None,
                 encode_faces: int | None = None, resume=None, progress: bool = True, cache_dir=None,
                 stop_after: int | None = None, max_eval_shapes: int | None = None):
    """Train PaNDaS on ``data``, at a coarse resolution when its source is large.

    Args:
        data: a dataset folder or :class:`~pandas_nb.dataset.Dataset` (shared connectivity).
        out, train_config, resume, progress, cache_dir, stop_after: as in :func:`pandas_nb.train.train`.
        model_config: architecture (default ``PaNDaSConfig.preset("cpu-fast")``); its
            ``decimation`` is the rule used.
        encode_faces: the coarse face count. ``None``: the model config's ``encode_faces`` if set,
            else :func:`default_encode_faces` of the source; 0: full resolution. With ``resume`` the
            checkpoint's value is used.
        max_eval_shapes: test poses of the full-resolution evaluation (the first ones; ``None``: all).

    Returns:
        :class:`pandas_nb.train.TrainResult`. When the training was coarse, its metrics (and the
        checkpoint's) get ``"full_resolution"``: :func:`evaluate_full_resolution` of the test
        split (rank 0 only; the other ranks of a distributed run return without it).
    """
    from .checkpoint import read_checkpoint
    from .train import _dist, train

    ds = _load(data)
    cfg = model_config or PaNDaSConfig.preset("cpu-fast")
    if resume is not None:
        cfg = read_checkpoint(resume)["model_config"]
        k = cfg.resolution.encode_faces
    elif encode_faces is not None:
        k = int(encode_faces)
    else:
        k = cfg.resolution.encode_faces or default_encode_faces(len(ds.F))
    if k == 0 or len(ds.F) <= k:
        if resume is None and cfg.resolution.encode_faces != 0:
            cfg = dataclasses.replace(cfg, encode_faces=0)
        return train(ds, out, None if resume is not None else cfg, train_config, resume=resume, progress=progress,
                     cache_dir=cache_dir, stop_after=stop_after)
    t0 = time.perf_counter()
    R = coarse_map(ds.V[ds.source_index], ds.F, k, cfg.resolution.decimation)
    cds = coarse_dataset(ds, R)
    seconds = time.perf_counter() - t0
    if resume is None:
        cfg = dataclasses.replace(cfg, encode_faces=k)
    result = train(cds, out, None if resume is not None else cfg, train_config, resume=resume, progress=progress,
                   cache_dir=cache_dir, stop_after=stop_after)
    if _dist()[0] != 0:
        return result
    test = [int(i) for i in ds.split("test")][:max_eval_shapes] if "test" in ds.meta["splits"] else []
    full = {"coarse_faces": int(len(R.F_c)), "coarse_vertices": int(len(R.V_c)), "fine_faces": int(len(ds.F)),
            "fine_vertices": int(ds.V.shape[1]), "decimation": R.method,
            "decimation_seconds": round(seconds, 2)}
    if test:
        full["test"] = evaluate_full_resolution(result.model, ds, test, cache_dir=cache_dir)
    result.metrics["full_resolution"] = full
    if result.checkpoint is not None:
        _update_metrics(result.checkpoint, {"full_resolution": full})
    return result


def _update_metrics(path, extra: dict) -> None:
    """Add ``extra`` to the ``metrics`` entry of a checkpoint file, keeping everything else."""
    import json
    import os
    from pathlib import Path

    path = Path(path)
    raw = torch.load(path, map_location="cpu", weights_only=True)
    raw["metrics"] = json.dumps({**json.loads(raw["metrics"]), **extra})
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(raw, tmp)
    os.replace(tmp, path)


def _rms_over_diag(X: np.ndarray, T: np.ndarray) -> float:
    return float(np.sqrt(((X - T) ** 2).sum(-1).mean()) / bounding_box_diagonal(T))


@torch.no_grad()
def evaluate_full_resolution(model, data, indices, cache_dir=None) -> dict:
    """Held-out reconstruction of a coarse-trained model, on the coarse mesh and on the full one.

    Each pose ``T`` of ``indices`` is carried to the coarse mesh, encoded there, and decoded (with
    ``T``'s vertex mean: translation given, as in training) twice: on the coarse source against
    ``R.to_coarse(T)`` (the error training sees), and on the full-resolution source against
    ``T`` itself (what a user gets), with ``u`` computed as ``config.local_features_at`` says.
    Both are RMS vertex errors over the bounding-box diagonal of the pose they are compared with.

    Args:
        model: a PaNDaS model with ``config.encode_faces`` below the dataset's face count.
        data: the full-resolution dataset (folder or :class:`~pandas_nb.dataset.Dataset`).
        indices: pose indices.

    Returns:
        ``{"n", "coarse": {"rms_over_diag_mean", "rms_over_diag_median", "rms_over_diag_max"},
        "full": {...}, "ratio_full_over_coarse", "identity_rms_over_diag_mean",
        "identity_coarse_rms_over_diag_mean", "local_features_at"}``; ``identity`` is the source
        moved to each pose's vertex mean (the error of a model that does nothing), on either mesh.
    """
    ds = _load(data)
    was_training = model.training
    model.eval()
    S = ds.V[ds.source_index]
    ctx_S = model.prepare(S, ds.F, cache_dir=cache_dir)
    R = model.coarse_map(ctx_S)
    if R is None:
        raise ValueError(f"evaluate_full_resolution: the model encodes meshes of {len(ds.F)} faces as they are "
                         f"(config.resolution.encode_faces = {model.config.resolution.encode_faces}); nothing is coarse")
    ctx_Sc = model.encoding_context(ctx_S)
    u_full = model.local_features(ctx_S)
    u_coarse = model.local_features(ctx_Sc)
    z_S = model.shape_code(ctx_Sc)
    errs = {"coarse": [], "full": [], "identity": [], "identity_coarse": []}
    for i in indices:
        T = ds.V[int(i)]
        Tc = R.to_coarse(T)
        z = model.shape_code(model.prepare(Tc, R.F_c, cache_dir=cache_dir)) - z_S
        Xc, _ = model.decode(ctx_Sc, z, u=u_coarse, centroids=ctx_Sc.component_centroids(torch.as_tensor(Tc)))
        X, _ = model.decode(ctx_S, z, u=u_full, centroids=ctx_S.component_centroids(torch.as_tensor(T)))
        errs["coarse"].append(_rms_over_diag(Xc.cpu().numpy(), Tc))
        errs["full"].append(_rms_over_diag(X.cpu().numpy(), T))
        errs["identity"].append(_rms_over_diag(S - S.mean(0) + T.mean(0), T))
        errs["identity_coarse"].append(_rms_over_diag(R.V_c - R.V_c.mean(0) + Tc.mean(0), Tc))
    model.train(was_training)

    def summary(e):
        e = np.asarray(e)
        return {"rms_over_diag_mean": float(e.mean()), "rms_over_diag_median": float(np.median(e)),
                "rms_over_diag_max": float(e.max())}

    coarse, full = summary(errs["coarse"]), summary(errs["full"])
    return {"n": len(errs["full"]), "coarse": coarse, "full": full,
            "ratio_full_over_coarse": full["rms_over_diag_mean"] / coarse["rms_over_diag_mean"],
            "identity_rms_over_diag_mean": float(np.mean(errs["identity"])),
            "identity_coarse_rms_over_diag_mean": float(np.mean(errs["identity_coarse"])),
            "local_features_at": model.config.resolution.local_features_at}


@torch.no_grad()
def partial_pose_scores(model, data, items=None, rule: str = "mean") -> dict:
    """Ground-truth partial poses against PaNDaS under their masks, on the dataset's own mesh.

    For each partial item (``data.partials``: a partial pose ``P``, its full target ``T`` and the
    per-vertex mask ``w`` of the part that moves), the code of ``T`` is decoded on the source under
    the face mask ``vertex_to_face_mask(w, rule)`` (:class:`~pandas_nb.interpolate.Interpolator`,
    translation: the untouched vertices keep their source mean) and compared with ``P``. All
    lengths are over the bounding-box diagonal of the source. The code is the model's
    ``z(T) - z(S)``; for a model that encodes on a coarse mesh, ``T`` is carried there directly
    (what :meth:`~pandas_nb.nn.model.PaNDaS.encoding_context` does, without the operators of the
    full-resolution ``T``).

    Args:
        model: a PaNDaS model. data: a dataset with partial poses. items: indices into
            ``data.partials`` (default all). rule: see :func:`pandas_nb.masks.vertex_to_face_mask`.

    Returns:
        ``{"n", "items": [...], "mean": {...}, "max": {...}}``; per item (and their mean and max): ``rms_over_diag``
        against ``P``; ``rms_over_diag_inside`` / ``_outside`` over the vertices a masked face
        touches and over the others (the *untouched* vertices); ``outside_displacement_mean`` and
        ``_max``: how far the untouched vertices moved from the source; ``locality``: mean
        displacement outside over mean displacement inside; ``full_rms_over_diag``: the unmasked
        decode of ``T`` against ``T``, and ``target_motion_rms_over_diag``: ``T`` against the source;
        ``partial_motion_rms_over_diag``: ``P`` against the source (the error of doing nothing);
        ``vertex_blend_rms_over_diag``: the baseline
        ``S + w (T - S)`` (the vertex mask applied to the true displacement) against ``P``.
    """
    from .interpolate import Interpolator
    from .masks import vertex_to_face_mask
    from .poisson import untouched_vertices

    ds = _load(data)
    partials = ds.partials
    if not partials:
        raise ValueError("partial_pose_scores: the dataset has no partial poses")
    items = range(len(partials)) if items is None else [int(i) for i in items]
    S, F = ds.V[ds.source_index], ds.F
    diag = bounding_box_diagonal(S)
    ctx_S = model.prepare(S, F)
    R = model.coarse_map(ctx_S)
    z_S = model.shape_code(ctx_S)
    rows, cache = [], {}
    for k in items:
        it = partials[k]
        j = int(it["pose_index"])
        if j not in cache:
            ctx_T = model.prepare(ds.V[j], F) if R is None else model.prepare(R.to_coarse(ds.V[j]), R.F_c)
            ip = Interpolator(model, ctx_S, code=model.shape_code(ctx_T) - z_S)
            cache[j] = (ip, ip.frame(1.0))
        ip, X_full = cache[j]
        T, P, w = ds.V[j], it["V"], np.clip(it["mask"], 0.0, 1.0)
        mask = vertex_to_face_mask(F, w, rule=rule)
        X = ip.frame(1.0, mask=mask)
        out = untouched_vertices(F, mask > 0, len(S))
        d = np.linalg.norm(X - S, axis=1)
        err = np.linalg.norm(X - P, axis=1)
        blend = S + w[:, None] * (T - S)
        rows.append({
            "item": it["name"], "pair": it.get("pair"), "side": it.get("side"),
            "rms_over_diag": float(np.sqrt((err ** 2).mean()) / diag),
            "rms_over_diag_inside": float(np.sqrt((err[~out] ** 2).mean()) / diag),
            "rms_over_diag_outside": float(np.sqrt((err[out] ** 2).mean()) / diag) if out.any() else 0.0,
            "outside_displacement_mean": float(d[out].mean() / diag) if out.any() else 0.0,
            "outside_displacement_max": float(d[out].max() / diag) if out.any() else 0.0,
            "locality": float(d[out].mean() / d[~out].mean()) if out.any() else 0.0,
            "full_rms_over_diag": _rms_over_diag(X_full, T) * bounding_box_diagonal(T) / diag,
            "target_motion_rms_over_diag": float(np.sqrt(((T - S) ** 2).sum(-1).mean()) / diag),
            "partial_motion_rms_over_diag": float(np.sqrt(((P - S) ** 2).sum(-1).mean()) / diag),
            "vertex_blend_rms_over_diag": float(np.sqrt(((blend - P) ** 2).sum(-1).mean()) / diag),
            "n_outside": int(out.sum()),
        })
    keys = [k for k, v in rows[0].items() if isinstance(v, float)]
    return {"n": len(rows), "items": rows, "mean": {k: float(np.mean([r[k] for r in rows])) for k in keys},
            "max": {k: float(np.max([r[k] for r in rows])) for k in keys}}


def checkpoint_scores(model, data, cache_dir=None) -> dict:
    """Every number a coarse-trained checkpoint reports, on the full-resolution dataset ``data``.

    Returns:
        dict with ``"test"`` and ``"test_coarse"`` (held-out RMS/diag over the whole test split,
        decoded on the full mesh and on the coarse one, see :func:`evaluate_full_resolution`),
        ``"full_resolution"`` (the same split into ``"random_poses"`` and the dataset's
        ``"symmetric_targets"`` (``generator.symmetric_targets``, when it has them), and
        ``"coarse_features"``: the random poses with ``u`` computed on the coarse mesh), and
        ``"partials"`` (:func:`partial_pose_scores`, with the means per side), when the dataset has
        partial poses.
    """
    ds = _load(data)
    test = [int(i) for i in ds.split("test")]
    sym = sorted(set(int(j) for j in ds.meta.get("generator", {}).get("symmetric_targets", {}).values()) & set(test))
    rand = [i for i in test if i not in set(sym)]
    ev = lambda idx: evaluate_full_resolution(model, ds, idx, cache_dir=cache_dir)  # noqa: E731
    whole = ev(test)
    full = {"random_poses": ev(rand) if sym else whole}
    if sym:
        full["symmetric_targets"] = ev(sym)
    kept = model.config.resolution.local_features_at
    model.config.resolution.local_features_at = "coarse" if kept == "fine" else "fine"
    try:
        full[f"{model.config.resolution.local_features_at}_features"] = ev(rand)
    finally:
        model.config.resolution.local_features_at = kept
    out = {"test": {"n": whole["n"], **whole["full"]}, "test_coarse": {"n": whole["n"], **whole["coarse"]},
           "full_resolution": full}
    if ds.partials:
        p = partial_pose_scores(model, ds)
        sides = sorted({r["side"] for r in p["items"] if r["side"]})
        p["by_side"] = {s: {k: float(np.mean([r[k] for r in p["items"] if r["side"] == s])) for k in p["mean"]}
                        for s in sides}
        out["partials"] = p
    return out
