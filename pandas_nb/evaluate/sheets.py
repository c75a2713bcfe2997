"""Score sheets: the nested dicts of errors that training stores in its metrics and the checkpoint
table (``docs/metrics.json``) records, computed with :mod:`pandas_nb.metrics`.

- :func:`evaluate_reconstruction`: held-out poses decoded from their codes with translation given
  (each target's component means), batched on the model's device: training's validation and test.
- :func:`evaluate_full_resolution`: a model trained on a coarse mesh, the same poses decoded on the
  coarse mesh and on the full one (:mod:`pandas_nb.coarse`).
- :func:`partial_pose_scores`: the ground-truth partial poses under their masks, item by item.
- :func:`ict_mouth_brows_mix`: an ICT face model's mix of one expression's mouth with another's
  brows, against the exact (blendshape) mix, per region.

The experiments ``full_resolution`` and ``partial_poses`` (:mod:`pandas_nb.evaluate.resolution`)
turn the same numbers into records.

>>> rms_summary([0.1, 0.3, 0.2])["rms_over_diag_median"]
0.2
"""

from __future__ import annotations

import os

import numpy as np
import torch

from .. import metrics as M
from ..sampler import ContextBank

__all__ = ["rms_summary", "evaluate_reconstruction", "full_resolution_errors", "full_resolution_sheet",
           "evaluate_full_resolution", "partial_pose_scores", "ict_mouth_brows_mix"]


def _dataset(data):
    if isinstance(data, (str, os.PathLike)):
        from ..dataset import load_dataset

        return load_dataset(data)
    return data


def rms_summary(errors) -> dict:
    """``{"rms_over_diag_mean", "rms_over_diag_median", "rms_over_diag_max"}`` of per-item errors."""
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 1 or len(e) == 0:
        raise ValueError(f"rms_summary: needs a non-empty 1-d array of errors, got shape {e.shape}")
    return {"rms_over_diag_mean": float(e.mean()), "rms_over_diag_median": float(np.median(e)),
            "rms_over_diag_max": float(e.max())}


def _scores(rms, sq) -> dict:
    return {"n": int(len(rms)), **rms_summary(rms), "mse": float(np.mean(sq))}


@torch.no_grad()
def evaluate_reconstruction(model, data, indices, batch_size: int = 8, progress: bool = False,
                            cache_dir=None) -> dict:
    """Holistic reconstruction of ``data``'s poses ``indices`` from their codes.

    Each pose T is encoded, decoded from its own source (its identity's rest pose,
    ``data.source_of``; the dataset's source when it has one) with T's component means
    (translation given), and compared with T. Returns ``{"n", "rms_over_diag_mean",
    "rms_over_diag_median", "rms_over_diag_max", "mse"}`` (RMS vertex error over T's bounding-box
    diagonal, :func:`pandas_nb.metrics.rms_over_diag`; mse: the mean over vertices of the squared
    distance, raw units), and ``"per_identity"`` (identity number as a string -> the same scores)
    when the poses belong to several identities; an empty ``indices`` gives ``{"n": 0}``.

    Args:
        model: a model of :data:`pandas_nb.checkpoint.MODEL_KINDS`.
        data: a dataset folder or :class:`pandas_nb.dataset.Dataset`.
        indices: pose indices; batch_size: targets decoded per batch; progress: tqdm bars;
        cache_dir: operator cache folder.
    """
    ds = _dataset(data)
    indices = [int(i) for i in indices]
    if not indices:
        return {"n": 0}
    was_training = model.training
    model.eval()
    bank = ContextBank(model, ds, indices, progress, cache_dir)
    rms, sq, who = {}, {}, {}
    for grp in bank.groups:
        keys = [int(k) for k in grp.keys]
        for a in range(0, len(keys), batch_size):
            idx = keys[a:a + batch_size]
            ctxs, _, centroids, _, _ = bank.batch(grp.source, idx)
            X, _ = model.reconstruct(grp.source, ctxs, centroids)
            X = X.cpu().numpy()
            for k, i in enumerate(idx):
                rms[i], sq[i], who[i] = M.rms_over_diag(X[k], ds.V[i]), M.mse(X[k], ds.V[i]), grp.identity
    model.train(was_training)
    out = _scores([rms[i] for i in indices], [sq[i] for i in indices])
    identities = sorted(set(who.values()))
    if len(identities) > 1:
        out["per_identity"] = {str(k): _scores([rms[i] for i in indices if who[i] == k],
                                               [sq[i] for i in indices if who[i] == k])
                               for k in identities}
    return out


# ------------------------------------------------------------------------- coarse training


@torch.no_grad()
def full_resolution_errors(model, data, indices, cache_dir=None) -> dict:
    """Per pose of ``indices``, the errors that :func:`evaluate_full_resolution` summarises:
    ``{"coarse", "full", "identity", "identity_coarse"}`` ((len(indices),) float64 arrays of RMS
    over the diagonal) and ``"local_features_at"``.

    Raises:
        ValueError: the model encodes the dataset's meshes as they are (nothing is coarse).
    """
    ds = _dataset(data)
    was_training = model.training
    model.eval()
    S = ds.V[ds.source_index]
    ctx_S = model.prepare(S, ds.F, cache_dir=cache_dir)
    R = model.coarse_map(ctx_S)
    if R is None:
        raise ValueError(f"evaluate_full_resolution: the model encodes meshes of {len(ds.F)} faces as they are "
                         f"(config.encode_faces = {model.config.encode_faces}); nothing is coarse")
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
        errs["coarse"].append(M.rms_over_diag(Xc.cpu().numpy(), Tc))
        errs["full"].append(M.rms_over_diag(X.cpu().numpy(), T))
        errs["identity"].append(M.rms_over_diag(S, T, align="centroid"))
        errs["identity_coarse"].append(M.rms_over_diag(R.V_c, Tc, align="centroid"))
    model.train(was_training)
    return {**{k: np.asarray(v, np.float64) for k, v in errs.items()},
            "local_features_at": model.config.local_features_at}


def full_resolution_sheet(errors: dict, rows=None) -> dict:
    """The sheet of :func:`evaluate_full_resolution` from :func:`full_resolution_errors`, over the
    positions ``rows`` of its arrays (default all)."""
    sel = np.arange(len(errors["full"])) if rows is None else np.asarray(rows, np.int64)
    coarse, full = rms_summary(errors["coarse"][sel]), rms_summary(errors["full"][sel])
    return {"n": int(len(sel)), "coarse": coarse, "full": full,
            "ratio_full_over_coarse": full["rms_over_diag_mean"] / coarse["rms_over_diag_mean"],
            "identity_rms_over_diag_mean": float(np.mean(errors["identity"][sel])),
            "identity_coarse_rms_over_diag_mean": float(np.mean(errors["identity_coarse"][sel])),
            "local_features_at": errors["local_features_at"]}


def evaluate_full_resolution(model, data, indices, cache_dir=None) -> dict:
    """Held-out reconstruction of a coarse-trained model, on the coarse mesh and on the full one.

    Each pose ``T`` of ``indices`` is carried to the coarse mesh, encoded there, and decoded (with
    ``T``'s component means: translation given, as in training) twice: on the coarse source against
    ``R.to_coarse(T)`` (the error training sees), and on the full-resolution source against
    ``T`` itself (what a user gets), with ``u`` computed as ``config.local_features_at`` says.
    Both are RMS vertex errors over the bounding-box diagonal of the pose they are compared with.

    Args:
        model: a PaNDaS model with ``config.encode_faces`` below the dataset's face count.
        data: the full-resolution dataset (folder or :class:`~pandas_nb.dataset.Dataset`).
        indices: pose indices; cache_dir: operator cache folder.

    Returns:
        ``{"n", "coarse": {"rms_over_diag_mean", "rms_over_diag_median", "rms_over_diag_max"},
        "full": {...}, "ratio_full_over_coarse", "identity_rms_over_diag_mean",
        "identity_coarse_rms_over_diag_mean", "local_features_at"}``; ``identity`` is the source
        moved to each pose's vertex mean (the error of a model that does nothing), on either mesh.

    Raises:
        ValueError: the model encodes the dataset's meshes as they are (nothing is coarse).
    """
    return full_resolution_sheet(full_resolution_errors(model, data, indices, cache_dir))


# --------------------------------------------------------------------------- partial poses


@torch.no_grad()
def partial_pose_scores(model, data, items=None, rule: str = "mean", identity: int = 0) -> dict:
    """Ground-truth partial poses against PaNDaS under their masks, on the dataset's own mesh.

    For each partial item of ``identity`` (``data.partials_of(identity)``: a partial pose ``P``,
    its full target ``T`` and the per-vertex mask ``w`` of the part that moves), the code of ``T``
    is decoded on the identity's source under the face mask ``vertex_to_face_mask(w, rule)``
    (:class:`~pandas_nb.interpolate.Interpolator`, translation: the untouched vertices keep their
    source mean) and compared with ``P``. All lengths are over the bounding-box diagonal of the
    source. The code is the model's ``z(T) - z(S)``; for a model that encodes on a coarse mesh,
    ``T`` is carried there directly (what :meth:`~pandas_nb.nn.model.PaNDaS.encoding_context`
    does, without the operators of the full-resolution ``T``).

    Args:
        model: a PaNDaS model. data: a dataset with partial poses. items: indices into
            ``data.partials_of(identity)`` (default all). rule: see
            :func:`pandas_nb.masks.vertex_to_face_mask`. identity: whose partial poses (default 0).

    Returns:
        ``{"n", "items": [...], "mean": {...}, "max": {...}, "by_side": {...}}``; per item (and
        their mean and max): ``rms_over_diag`` against ``P``; ``rms_over_diag_inside`` /
        ``_outside`` over the vertices a masked face touches and over the others (the *untouched*
        vertices); ``outside_displacement_mean`` and ``_max``: how far the untouched vertices moved
        from the source (:func:`pandas_nb.metrics.displacement_outside`); ``locality``: mean
        displacement outside over mean displacement inside (:func:`pandas_nb.metrics.locality`);
        ``full_rms_over_diag``: the unmasked decode of ``T`` against ``T``, and
        ``target_motion_rms_over_diag``: ``T`` against the source; ``full_rms_over_diag_centered``
        and ``target_motion_rms_over_diag_centered``: the same with each shape's vertex mean moved
        onto ``T``'s (translation given: their ratio is the decode's error over doing nothing, with
        no placement in it);
        ``partial_motion_rms_over_diag``: ``P`` against the source (the error of doing nothing);
        ``vertex_blend_rms_over_diag``: the baseline ``S + w (T - S)`` (the vertex mask applied to
        the true displacement) against ``P``. ``by_side``: the means over the items of each
        ``side`` the items name (``"L"``, ``"R"``; empty when none does).

    Raises:
        ValueError: the identity has no partial poses.
    """
    from ..interpolate import Interpolator
    from ..masks import vertex_to_face_mask
    from ..poisson import untouched_vertices

    ds = _dataset(data)
    partials = ds.partials_of(identity)
    if not partials:
        raise ValueError("partial_pose_scores: the dataset has no partial poses")
    items = range(len(partials)) if items is None else [int(i) for i in items]
    S, F = ds.V[int(ds.sources[identity])], ds.F
    diag = M.bounding_box_diagonal(S)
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
        moved = M.displacement_outside(X, S, F, mask)
        some = bool(out.any())
        rows.append({
            "item": it["name"], "pair": it.get("pair"), "side": it.get("side"),
            "rms_over_diag": M.rms_over_diag(X, P, diag=diag),
            "rms_over_diag_inside": M.rms_over_diag(X[~out], P[~out], diag=diag),
            "rms_over_diag_outside": M.rms_over_diag(X[out], P[out], diag=diag) if some else 0.0,
            "outside_displacement_mean": moved["mean_outside"] if some else 0.0,
            "outside_displacement_max": moved["max_outside"] if some else 0.0,
            "locality": M.locality(X, S, ~out) if some else 0.0,
            "full_rms_over_diag": M.rms_over_diag(X_full, T, diag=diag),
            "target_motion_rms_over_diag": M.rms_over_diag(T, S, diag=diag),
            "full_rms_over_diag_centered": M.rms_over_diag(X_full, T, align="centroid", diag=diag),
            "target_motion_rms_over_diag_centered": M.rms_over_diag(S, T, align="centroid", diag=diag),
            "partial_motion_rms_over_diag": M.rms_over_diag(P, S, diag=diag),
            "vertex_blend_rms_over_diag": M.rms_over_diag(S + w[:, None] * (T - S), P, diag=diag),
            "n_outside": int(out.sum()),
        })
    keys = [k for k, v in rows[0].items() if isinstance(v, float)]
    sides = sorted({r["side"] for r in rows if r["side"]})
    return {"n": len(rows), "items": rows, "mean": {k: float(np.mean([r[k] for r in rows])) for k in keys},
            "max": {k: float(np.max([r[k] for r in rows])) for k in keys},
            "by_side": {s: {k: float(np.mean([r[k] for r in rows if r["side"] == s])) for k in keys} for s in sides}}


#: the two expressions of :func:`ict_mouth_brows_mix`: the smile gives the mouth, the surprise (the
#: four ``brow*Up`` and both ``eyeWide``) the brows; the exact mix is the smile plus the brows
ICT_SMILE = {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0}
ICT_BROWS = {f"brow{k}Up_{s}": 1.0 for k in ("Inner", "Outer") for s in "LR"}


def ict_mouth_brows_mix(model, face=None, ctx=None) -> dict:
    """The mouth of the smile and the brows of the surprise on one ICT face, by a model.

    The two codes are mixed (:func:`pandas_nb.interpolate.mix_codes`) on the ICT gallery's
    ``mouth`` and ``brows`` regions and decoded on the neutral face. The exact mix is the
    blendshape sum of the smile and the four brow raises (the surprise's ``eyeWide`` is not in it:
    the eyes are in neither region).

    Args:
        model: a PaNDaS model of the ICT face (the shipped ``ict_face`` or one trained like it).
        face: :func:`pandas_nb.data.load_ict_face` (default: loaded).
        ctx: ``model.prepare(neutral, faces)`` when the caller has it.

    Returns:
        ``{"mix": (n, 3), "exact": (n, 3), "masks": {"mouth", "brows"}: per-face masks,
        "errors": {"all" | "mouth" | "brows": (model's RMS to the exact mix, the neutral face's)}}``,
        the errors over the neutral's bounding-box diagonal on the region's vertices.
    """
    from ..data import load_ict_face
    from ..gallery import load_gallery
    from ..interpolate import Interpolator, encode, mix_codes
    from ..mesh import bounding_box_diagonal

    face = load_ict_face() if face is None else face
    S, F = face.neutral, face.faces
    A = face.expression(ICT_SMILE)
    B = face.expression({**ICT_BROWS, "eyeWide_L": 1.0, "eyeWide_R": 1.0})
    exact = face.expression({**ICT_SMILE, **ICT_BROWS})
    gallery = load_gallery("ict_face")
    regions = dict(zip(gallery.region_names, gallery.regions))
    masks = {name: np.asarray(regions[name], dtype=float) for name in ("mouth", "brows")}
    ctx = model.prepare(S, F) if ctx is None else ctx
    codes = encode(model, ctx, [(A, F), (B, F)])
    X = Interpolator(model, ctx, code=mix_codes(codes, np.stack([masks["mouth"], masks["brows"]]))).frame(1.0)
    diag = bounding_box_diagonal(S)
    regions_v = {"all": slice(None), **{name: np.unique(F[m > 0.5]) for name, m in masks.items()}}
    errors = {name: tuple(M.rms_over_diag(P[idx], exact[idx], diag=diag) for P in (X, S))
              for name, idx in regions_v.items()}
    return {"mix": X, "exact": exact, "masks": masks, "errors": errors}
