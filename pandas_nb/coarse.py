r"""Train coarse, decode fine: PaNDaS on a large mesh.

A training step costs about linearly in the number of faces, so a source of 18k faces (the ICT
face) trains several times slower than one of 2k. A model whose ``config.encode_faces`` is below
its source's face count trains at that coarse resolution and is applied on the full mesh:

1. the source is decimated once (:func:`pandas_nb.resolution.coarse_map`), and every pose of the
   dataset is carried to the coarse mesh by the same barycentric map (:func:`coarse_dataset`,
   :func:`at_encoder_resolution`: the step of :func:`pandas_nb.train.train` that does it);
2. PaNDaS trains there as on any dataset, with ``config.encode_faces`` the coarse face count;
3. at inference the model keeps that resolution for its global encoder only: a target of the
   source's connectivity is carried to the coarse mesh by the same map, a mesh of another
   connectivity (a scan) is decimated to the same face count, and ``u = g(S)`` and the Poisson solve
   run on the full-resolution source (:meth:`pandas_nb.nn.model.PaNDaS.encoding_context`). Nothing
   changes for the caller: :class:`~pandas_nb.interpolate.Interpolator`, the CLI and the demo use
   the model as any other. ``config.local_features_at = "coarse"`` computes ``u`` on the coarse
   source instead, each fine face taking the features of the coarse face it lies on.

:func:`pandas_nb.evaluate.evaluate_full_resolution` measures whether that transfer holds (the same
held-out poses decoded on the coarse mesh and on the full mesh; training stores it in its metrics
as ``"full_resolution"``), and :func:`pandas_nb.evaluate.partial_pose_scores` decodes a full
target's code under a one-sided mask on the full mesh against the ground-truth partial pose.

The default rule of ``python -m pandas_nb train`` (:func:`default_encode_faces`,
:func:`encoder_resolution`): a source above :data:`COARSE_ABOVE` faces trains at
:data:`COARSE_FACES` faces; ``docs/large_meshes.md`` has the measurements behind it.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .config import PaNDaSConfig
from .dataset import Dataset
from .mesh import same_connectivity
from .resolution import ResolutionMap, coarse_map

__all__ = ["COARSE_ABOVE", "COARSE_FACES", "default_encode_faces", "encoder_resolution", "coarse_dataset",
           "at_encoder_resolution"]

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


def encoder_resolution(model_config, n_faces: int, requested: int | None = None):
    """``model_config`` with the encoder resolution a source of ``n_faces`` faces trains at.

    ``requested`` (``--encode-faces``) sets it; 0 is full resolution. ``None``: the config's own
    ``encode_faces`` when set, else :func:`default_encode_faces`. A config of another model kind
    than PaNDaS is returned as it is.

    >>> encoder_resolution(PaNDaSConfig(), 18460).encode_faces, encoder_resolution(PaNDaSConfig(), 18460, 0).encode_faces
    (2000, 0)

    Raises:
        ValueError: a requested count that is neither 0 nor an integer of at least 4.
    """
    if not isinstance(model_config, PaNDaSConfig):
        return model_config
    if requested is not None and (isinstance(requested, bool) or not isinstance(requested, (int, np.integer))
                                  or not (requested == 0 or requested >= 4)):
        raise ValueError(f"--encode-faces: the coarse faces must be an integer >= 4 (0: full resolution), "
                         f"got {requested!r}")
    k = int(requested) if requested is not None else model_config.resolution.encode_faces or default_encode_faces(n_faces)
    return dataclasses.replace(model_config, encode_faces=k)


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
    if not same_connectivity(R.F, ds.F):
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


def at_encoder_resolution(ds, model_config) -> tuple:
    """The dataset a model trains on and the config it is saved with: the step of
    :func:`pandas_nb.train.train` that trains coarse.

    A PaNDaS config whose ``encode_faces`` is below the source's face count gets ``ds`` carried
    to the decimation of its source to that many faces (rule ``decimation``, :func:`coarse_dataset`);
    one whose ``encode_faces`` is not below it trains on ``ds`` and is saved with
    ``encode_faces = 0`` (full resolution); any other config trains on ``ds`` as it is.

    Returns:
        ``(dataset, model_config, coarse)``: ``coarse`` is None at full resolution, else
        ``{"coarse_faces", "coarse_vertices", "fine_faces", "fine_vertices", "decimation",
        "decimation_seconds"}``.
    """
    if not isinstance(model_config, PaNDaSConfig) or model_config.resolution.encode_faces == 0:
        return ds, model_config, None
    k = model_config.resolution.encode_faces
    if len(ds.F) <= k:
        return ds, dataclasses.replace(model_config, encode_faces=0), None
    t0 = time.perf_counter()
    R = coarse_map(ds.V[ds.source_index], ds.F, k, model_config.resolution.decimation)
    cds = coarse_dataset(ds, R)
    info = {"coarse_faces": int(len(R.F_c)), "coarse_vertices": int(len(R.V_c)), "fine_faces": int(len(ds.F)),
            "fine_vertices": int(ds.V.shape[1]), "decimation": R.method,
            "decimation_seconds": round(time.perf_counter() - t0, 2)}
    return cds, model_config, info
