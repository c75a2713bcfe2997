"""Registered shape collections on disk: the pandas-nb dataset folder.

A dataset is a folder with

- ``dataset.json``: ``{"format": "pandas-nb-dataset", "version": 1, "family", "source_index",
  "splits": {"train": [...], "val": [...], "test": [...]}, "part_names", "dof_names",
  "generator": {...}, "seed", "sequences": {...}, "partials": {...}, "scans": [...]}``;
- ``shapes.npz``: ``V (N, n, 3) float32`` poses with shared connectivity ``F (m, 3) int32``,
  optional ``labels (n,) int32`` (part of every vertex), ``params (N, P) float32`` (pose
  parameters), ``weights (n, J) float32`` (skinning weights);
- ``sequences/NAME.npz`` (``V (K, n, 3)``, ``params (K, P)``, ``t (K,)``), one per named motion;
  its entry in ``dataset.json["sequences"]`` may list the motion's ``keyframes`` (frame indices,
  first and last included) when the path between them is not a straight line;
- ``partials/partials.npz`` (``V (K, n, 3)``, ``params (K, P)``, ``mask (K, n)``, and optionally
  ``target (K, n, 3)``, the full pose the partial pose was taken from), described row by row in
  ``dataset.json["partials"]["items"]``;
- ``scans/scan_XXX.ply``: meshes with their own connectivity, each described in
  ``dataset.json["scans"]`` by its file, the pose index it came from and the rigid map
  ``x_scan = R x + t`` applied to it (so ``R^T (x_scan - t)`` is back in the dataset's frame).

Several sources (one rest pose per identity, all in the shared connectivity) are described by

- ``shapes.npz``: ``source_of (N,) int32``, the index in ``V`` of the rest pose of every shape's
  identity (a rest pose is its own source), ``identity_index (N,) int32`` and ``identity (N, I)
  float32`` (the identity parameters named in ``generator.identity_names``);
- ``dataset.json``: ``"sources"``, the rest-pose index of every identity (identity order;
  ``source_index`` is ``sources[0]``), ``"holdout_identities"`` (identities that are only in the
  split ``"test_identities"``), and ``"identities"``, one entry per identity with its ``source``,
  ``identity`` parameters, ``holdout`` flag and its own ``sequences``, ``partials`` and ``scans``
  (identity 0's are also the top-level ones; other identities' files are named
  ``sequences/NAME_idI.npz``, ``partials/partials_idI.npz``, ``scans/scan_idI_XXX.ply``), each item
  naming its ``source``;
- ``remeshed/faces_C.npz`` (listed in ``dataset.json["remeshed"]``): the identities meshed again
  with about C faces (own ``F (m', 3)``, ``labels (n',)``), posed with the parameters of the
  dataset shapes ``pose_index (R,)``: ``V (R, n', 3)``, ``params (R, P)``, ``identity_index (R,)``.

A dataset without these fields has one source, ``source_index``.

A folder of ``.obj``/``.ply``/``.off`` files with shared connectivity is a dataset too: one
source (the first file, or one chosen by name) or several named in a ``sources.json`` manifest,
with val/test splits drawn with a seed and an explicit clean-up option (see :func:`load_dataset`).


:func:`save_dataset` writes ``dataset.json`` and ``shapes.npz`` (``data_synth`` adds the
sequences, partials and scans); :meth:`Dataset.from_arrays` builds the same dataset in memory.
All ``.npz`` files are written by :func:`save_npz`, which is byte-deterministic (fixed zip entry
dates and order), so the same generator seed gives the same bytes. Scans are written by
:func:`pandas_nb.mesh.write_ply` (deterministic too).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .mesh import MESH_SUFFIXES, degenerate_faces, load_mesh, same_connectivity, validate_mesh

__all__ = ["FORMAT", "VERSION", "save_npz", "array_fingerprint", "Scan", "Remeshed", "Dataset",
           "save_dataset", "load_dataset"]

FORMAT = "pandas-nb-dataset"
VERSION = 1


def save_npz(path, arrays):
    """Write ``arrays`` (dict name -> numpy array) as a deterministic ``.npz``.

    Entries are written in sorted name order with a fixed 1980-01-01 timestamp and deflate
    compression, so equal arrays give equal bytes. Object arrays are refused (no pickles).
    """
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in sorted(arrays):
            a = np.ascontiguousarray(arrays[name])
            if a.dtype == object:
                raise ValueError(f"array {name!r} has dtype object; only numeric arrays can be saved")
            buf = io.BytesIO()
            np.lib.format.write_array(buf, a, allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, buf.getvalue())


def _load_npz(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def array_fingerprint(arrays):
    """sha256 hex digest of named arrays: for each name in sorted order, the name, dtype, shape and bytes."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass
class Scan:
    """A scan: its own mesh ``V (k,3) float64``, ``F (l,3) int64``, the dataset pose it came from,
    and the rigid map ``x_scan = rotation @ x + translation`` applied to it."""

    V: np.ndarray
    F: np.ndarray
    pose_index: int
    rotation: np.ndarray
    translation: np.ndarray
    info: dict = field(default_factory=dict)

    def aligned(self):
        """(k, 3) scan vertices mapped back into the dataset frame: ``R^T (x - t)``."""
        return (self.V - self.translation) @ self.rotation


@dataclass
class Remeshed:
    """The dataset's identities meshed with another connectivity and posed with the same parameters.

    Attributes:
        faces_requested: the face count asked of the mesher. V: (R, k, 3) float64 posed vertices.
        F: (l, 3) int64 triangles. pose_index: (R,) int64 index in the dataset's ``V`` of the same
        pose on the dataset's connectivity. identity_index: (R,) int64. params: (R, P) float64 or None.
        labels: (k,) int64 part labels or None. source_row: (R,) int64 row of the rest pose of
        each row's identity (a rest row is its own source row).
    """

    faces_requested: int
    V: np.ndarray
    F: np.ndarray
    pose_index: np.ndarray
    identity_index: np.ndarray
    params: np.ndarray = None
    labels: np.ndarray = None
    source_row: np.ndarray = None


@dataclass
class Dataset:
    """A loaded dataset (see the module docstring for the format).

    Attributes:
        V: (N, n, 3) float64 shapes. F: (m, 3) int64 shared triangles.
        source_index: index of the source (rest) shape. meta: the parsed ``dataset.json``.
        labels: (n,) int64 or None. weights: (n, J) float64 or None. params: (N, P) float64 or None.
        part_names: list of J names (possibly empty). fingerprint: sha256 hex of ``shapes.npz`` content.
        source_of: (N,) int64 index of the rest pose (source) of every shape's identity (all
            ``source_index`` in a single-source dataset). identity_index: (N,) int64 or None.
    """

    path: str
    V: np.ndarray
    F: np.ndarray
    source_index: int
    meta: dict
    labels: np.ndarray = None
    weights: np.ndarray = None
    params: np.ndarray = None
    fingerprint: str = ""
    source_of: np.ndarray = None
    identity_index: np.ndarray = None
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if self.source_of is None:
            self.source_of = np.full(len(self.V), int(self.source_index), np.int64)

    @property
    def family(self):
        return self.meta.get("family")

    @property
    def part_names(self):
        return list(self.meta.get("part_names", []))

    @property
    def dof_names(self):
        return list(self.meta.get("dof_names", []))

    @property
    def source(self):
        """(n, 3) float64 source shape ``V[source_index]``."""
        return self.V[self.source_index]

    def split(self, name):
        """(k,) int64 indices of split ``name`` ("train", "val", "test")."""
        splits = self.meta["splits"]
        if name not in splits:
            raise ValueError(f"unknown split {name!r}; available: {sorted(splits)}")
        return np.asarray(splits[name], np.int64)

    @property
    def sequences(self):
        """dict name -> (K, n, 3) float64 ground-truth motion frames (frame 0 = rest) of identity 0."""
        return self.sequences_of(0)

    @property
    def sequence_params(self):
        """dict name -> (K, P) float64 pose parameters of every sequence frame of identity 0."""
        return self.sequence_params_of(0)

    @property
    def partials(self):
        """list of dicts: ``name``, ``parts``, ``affected_parts``, ``pose_index`` (the full target in V),
        ``V (n,3)`` the partial pose, ``params (P,)``, ``mask (n,)`` weight on the affected parts,
        ``target (n, 3)`` the full pose it was taken from, or None in datasets that do not store it
        (then the target is ``V[pose_index]``) (identity 0's; see :meth:`partials_of`)."""
        return self.partials_of(0)

    @property
    def scans(self):
        """list of :class:`Scan` (own connectivity, pose index, rigid map) of identity 0."""
        return self.scans_of(0)

    @property
    def sources(self):
        """(S,) int64 index in ``V`` of the rest pose of every identity, in identity order (``[source_index]``
        when the dataset has one source)."""
        return np.asarray(self.meta.get("sources", [self.source_index]), np.int64)

    @property
    def n_identities(self):
        """Number of identities (= sources), held-out ones included."""
        return len(self.sources)

    @property
    def holdout_identities(self):
        """list of int: identities whose shapes are only in the split ``"test_identities"``."""
        return [int(i) for i in self.meta.get("holdout_identities", [])]

    def split_sources(self, name):
        """(k,) int64 sorted sources of the shapes of split ``name``: the sources to factor for it."""
        return np.unique(self.source_of[self.split(name)])

    def identity_of(self, index):
        """Identity (0..n_identities-1) of shape ``index``."""
        s = int(self.source_of[int(index)])
        return int(np.flatnonzero(self.sources == s)[0])

    def _identity_entry(self, identity):
        i = int(identity)
        if not 0 <= i < self.n_identities:
            raise ValueError(f"identity {identity!r} outside [0, {self.n_identities})")
        if "identities" in self.meta:
            return self.meta["identities"][i]
        return self.meta

    def sequences_of(self, identity):
        """dict name -> (K, n, 3) float64 ground-truth motion frames of ``identity`` (frame 0 = its rest pose)."""
        key = ("sequences", int(identity))
        if key not in self._cache:
            ent = self._identity_entry(identity).get("sequences", {})
            self._cache[key] = {name: _load_npz(os.path.join(self.path, e["file"]))["V"].astype(np.float64)
                                for name, e in sorted(ent.items())}
        return self._cache[key]

    def sequence_params_of(self, identity):
        """dict name -> (K, P) float64 pose parameters of the sequence frames of ``identity``."""
        ent = self._identity_entry(identity).get("sequences", {})
        return {name: _load_npz(os.path.join(self.path, e["file"]))["params"].astype(np.float64)
                for name, e in sorted(ent.items())}

    def sequence_keyframes_of(self, identity):
        """dict name -> list of keyframe frame indices of the sequences of ``identity`` that list
        them (staggered motions, whose paths bend between keyframes); others are not in the dict."""
        ent = self._identity_entry(identity).get("sequences", {})
        return {name: [int(k) for k in e["keyframes"]] for name, e in sorted(ent.items()) if "keyframes" in e}

    def partials_of(self, identity):
        """The partial poses of ``identity`` (same dicts as :attr:`partials`; their ``pose_index`` is
        a pose of that identity)."""
        key = ("partials", int(identity))
        if key not in self._cache:
            self._cache[key] = _load_partials(self.path, self._identity_entry(identity).get("partials") or {})
        return self._cache[key]

    def scans_of(self, identity):
        """list of :class:`Scan` of poses of ``identity``."""
        key = ("scans", int(identity))
        if key not in self._cache:
            self._cache[key] = _load_scans(self.path, self._identity_entry(identity).get("scans", []))
        return self._cache[key]

    @property
    def remeshed(self):
        """dict requested face count -> :class:`Remeshed` (empty when the dataset has none)."""
        if "remeshed" not in self._cache:
            out = {}
            for ent in self.meta.get("remeshed", []):
                f = os.path.join(self.path, ent["file"])
                z = _load_npz(f)
                pose_index = z["pose_index"].astype(np.int64)
                if len(pose_index) and (pose_index.min() < 0 or pose_index.max() >= len(self.V)):
                    raise ValueError(f"{f}: pose_index outside [0, {len(self.V)})")
                src = self.source_of[pose_index]
                row = {int(p): r for r, p in enumerate(pose_index)}
                missing = sorted(set(src.tolist()) - set(row))
                if missing:
                    raise ValueError(f"{f}: no row for the rest poses {missing} of its identities")
                out[int(ent["faces_requested"])] = Remeshed(
                    faces_requested=int(ent["faces_requested"]), V=z["V"].astype(np.float64), F=z["F"].astype(np.int64),
                    pose_index=pose_index, identity_index=z["identity_index"].astype(np.int64),
                    params=z["params"].astype(np.float64) if "params" in z else None,
                    labels=z["labels"].astype(np.int64) if "labels" in z else None,
                    source_row=np.array([row[int(s)] for s in src], np.int64))
            self._cache["remeshed"] = out
        return self._cache["remeshed"]

    def __len__(self):
        return len(self.V)

    @classmethod
    def from_arrays(cls, V, F, splits=None, source_index=0, family=None, labels=None, params=None, weights=None,
                    meta_extra=None, extra_arrays=None):
        """A dataset in memory, equal to ``load_dataset(save_dataset(out, ...))`` with the same arguments.

        Values are rounded to the precision of the folder format (float32 coordinates, int32
        faces), so both have the same arrays and the same ``fingerprint``; ``path`` is ``""``.
        Arguments as in :func:`save_dataset`; ``splits`` defaults to every shape in ``"train"``.
        """
        if splits is None:
            splits = {"train": list(range(len(V))), "val": [], "test": []}
        meta, z = _dataset_parts(V, F, splits, source_index, family, labels, params, weights, meta_extra, extra_arrays)
        return _dataset_from("", meta, z)


def _load_partials(path, ent):
    out = []
    if ent.get("items"):
        z = _load_npz(os.path.join(path, ent["file"]))
        for it in ent["items"]:
            r = it["row"]
            d = dict(it)
            d.update(V=z["V"][r].astype(np.float64), params=z["params"][r].astype(np.float64),
                     mask=z["mask"][r].astype(np.float64),
                     target=z["target"][r].astype(np.float64) if "target" in z else None)
            out.append(d)
    return out


def _load_scans(path, entries):
    out = []
    for it in entries:
        V, F = load_mesh(os.path.join(path, it["file"]), validate=False)
        out.append(Scan(V, F, int(it["pose_index"]), np.asarray(it["rotation"], float),
                        np.asarray(it["translation"], float), dict(it)))
    return out


def _check_sources(js, npz, meta, z, N):
    """(source_of (N,) int64 or None, identity_index or None) after checking them against ``meta``;
    ``js`` and ``npz`` name ``dataset.json`` and ``shapes.npz`` in the messages."""
    src = int(meta.get("source_index", 0))
    sources = np.asarray(meta.get("sources", [src]), np.int64)
    if sources.ndim != 1 or len(sources) == 0 or sources.min() < 0 or sources.max() >= N:
        raise ValueError(f"{js}: sources {sources.tolist()} must be a non-empty list of indices in [0, {N})")
    if sources[0] != src:
        raise ValueError(f"{js}: source_index {src} must be the first of sources {sources.tolist()}")
    if "source_of" not in z:
        if len(sources) > 1:
            raise ValueError(f"{npz}: dataset.json lists {len(sources)} sources but shapes.npz has no source_of")
        # an older multi-identity dataset: identities without rest poses, all posed from one source
        return None, z["identity_index"].astype(np.int64) if "identity_index" in z else None
    so = z["source_of"].astype(np.int64)
    if so.shape != (N,):
        raise ValueError(f"{npz}: source_of shape {so.shape} != ({N},)")
    if not np.isin(so, sources).all():
        bad = int(np.flatnonzero(~np.isin(so, sources))[0])
        raise ValueError(f"{npz}: source_of[{bad}] = {so[bad]} is not one of the sources {sources.tolist()}")
    if not (so[sources] == sources).all():
        raise ValueError(f"{npz}: every source must be its own source (source_of[s] == s)")
    ii = None
    if "identity_index" in z:
        ii = z["identity_index"].astype(np.int64)
        if ii.shape != (N,) or ii.min() < 0 or ii.max() >= len(sources) or not (sources[ii] == so).all():
            raise ValueError(f"{npz}: identity_index disagrees with source_of and the sources {sources.tolist()}")
    return so, ii


def _dataset_parts(V, F, splits, source_index, family, labels, params, weights, meta_extra, extra_arrays):
    """``dataset.json``'s dict and ``shapes.npz``'s arrays (stored dtypes), checked."""
    z = {"V": np.asarray(V, np.float32), "F": np.asarray(F, np.int32)}
    for name, a, dtype in (("labels", labels, np.int32), ("params", params, np.float32), ("weights", weights, np.float32)):
        if a is not None:
            z[name] = np.asarray(a, dtype)
    for name, a in (extra_arrays or {}).items():
        if name in z:
            raise ValueError(f"save_dataset: extra array {name!r} would replace a standard one")
        z[name] = np.asarray(a)
    _check_arrays(z, "save_dataset")
    N = len(z["V"])
    if not 0 <= int(source_index) < N:
        raise ValueError(f"save_dataset: source_index {source_index} outside [0, {N})")
    if not isinstance(splits, dict):
        raise ValueError(f"save_dataset: splits must be a dict name -> indices, got {type(splits).__name__}")
    out_splits = {}
    for name, idx in splits.items():
        idx = np.asarray(idx).reshape(-1)
        if idx.size and (not np.issubdtype(idx.dtype, np.integer) or idx.min() < 0 or idx.max() >= N):
            raise ValueError(f"save_dataset: split {name!r} must hold shape indices in [0, {N}), got {idx.tolist()[:8]}")
        out_splits[str(name)] = [int(i) for i in idx]
    meta = {"format": FORMAT, "version": VERSION, "family": family, "source_index": int(source_index),
            "splits": out_splits, "part_names": []}
    taken = sorted(set(meta_extra or {}) & {"format", "version", "family", "source_index", "splits"})
    if taken:
        raise ValueError(f"save_dataset: meta_extra may not set {taken} (they are arguments)")
    meta.update(meta_extra or {})
    _check_sources("save_dataset", "save_dataset", meta, z, N)
    return meta, z


def _check_arrays(z, where):
    """Shapes and index ranges of ``shapes.npz``'s arrays; ValueError naming ``where``."""
    for k in ("V", "F"):
        if k not in z:
            raise ValueError(f"{where}: missing array {k!r}")
    V, F = z["V"], z["F"]
    if V.ndim != 3 or V.shape[2] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"{where}: expected V (N,n,3) and F (m,3), got {V.shape} and {F.shape}")
    n = V.shape[1]
    if F.min() < 0 or F.max() >= n:
        raise ValueError(f"{where}: face indices outside [0, {n})")
    if "labels" in z and z["labels"].shape != (n,):
        raise ValueError(f"{where}: labels shape {z['labels'].shape} != ({n},)")
    if "weights" in z and z["weights"].shape[0] != n:
        raise ValueError(f"{where}: weights have {z['weights'].shape[0]} rows, expected {n}")
    if "params" in z and z["params"].shape[0] != len(V):
        raise ValueError(f"{where}: params have {z['params'].shape[0]} rows, expected {len(V)}")


def _dataset_from(path, meta, z):
    """The :class:`Dataset` of a parsed ``dataset.json`` and the arrays of ``shapes.npz``."""
    where = (os.path.join(path, "dataset.json"), os.path.join(path, "shapes.npz")) if path else ("dataset", "dataset")
    source_of, identity_index = _check_sources(*where, meta, z, len(z["V"]))
    return Dataset(
        path=path, V=z["V"].astype(np.float64), F=z["F"].astype(np.int64), source_index=int(meta.get("source_index", 0)),
        meta=meta,
        labels=z["labels"].astype(np.int64) if "labels" in z else None,
        weights=z["weights"].astype(np.float64) if "weights" in z else None,
        params=z["params"].astype(np.float64) if "params" in z else None,
        fingerprint=array_fingerprint(z), source_of=source_of, identity_index=identity_index,
    )


def save_dataset(out, V, F, splits, source_index=0, family=None, labels=None, params=None, weights=None,
                 meta_extra=None, extra_arrays=None):
    """Write ``dataset.json`` and ``shapes.npz`` of a dataset folder (byte-deterministic).

    Args:
        out: folder (created).
        V: (N, n, 3) poses with shared connectivity, stored float32. F: (m, 3) faces, stored int32.
        splits: dict split name -> shape indices (``"train"``, ``"val"``, ``"test"``).
        source_index: the source (rest) shape.
        family: shape family name or None.
        labels: optional (n,) part of every vertex (int32); params: optional (N, P) pose
            parameters (float32); weights: optional (n, J) skinning weights (float32).
        meta_extra: more ``dataset.json`` entries (e.g. ``part_names``, ``seed``, ``generator``,
            ``sequences``, ``partials``, ``scans``); the arguments' own keys are refused.
        extra_arrays: more ``shapes.npz`` arrays, stored as given. Several sources are
            ``meta_extra["sources"]`` with ``extra_arrays["source_of"]`` (and optionally
            ``"identity_index"``), checked as :func:`load_dataset` checks them.

    Returns:
        ``pathlib.Path`` of the folder. Raises ``ValueError`` for inconsistent arrays, splits or sources.
    """
    meta, z = _dataset_parts(V, F, splits, source_index, family, labels, params, weights, meta_extra, extra_arrays)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_npz(out / "shapes.npz", z)
    with open(out / "dataset.json", "w") as fh:
        json.dump(meta, fh, indent=1, sort_keys=True)
        fh.write("\n")
    return out


def load_dataset(path, val_fraction=None, test_fraction=None, split_seed=None, source_name=None, clean=False):
    """Load a dataset folder (``dataset.json`` + ``shapes.npz``) or a folder of meshes.

    A **mesh folder** holds ``.obj``/``.ply``/``.off`` files with one connectivity (same faces,
    same order), read in file-name order. Its source is the first file, or the file named
    ``source_name``. Several sources (identities) are named by a manifest ``sources.json`` in
    the folder::

        {"sources": {"alice_rest.obj": ["alice_*.obj"], "bob_rest.obj": ["bob_*.obj"]},
         "held_out": ["bob_rest.obj"]}

    Each key is a source file, each value the files or ``fnmatch`` patterns of its poses; every
    mesh file must belong to exactly one source, and the sources ``held_out`` (optional) go
    entirely to the split ``"test_identities"``. The splits are drawn per source with
    ``split_seed``: ``val_fraction`` and ``test_fraction`` of its meshes (rounded, at least one
    each from 5 meshes on) go to ``"val"`` and ``"test"``, the rest (the source always) to
    ``"train"``. Every mesh is validated (:func:`pandas_nb.mesh.validate_mesh`); ``clean=True``
    first drops, from every mesh alike, the faces that are degenerate in any of them and the
    vertices no face uses then (``meta["cleaned"]`` records what went). Defaults for a mesh
    folder: ``val_fraction = test_fraction = 0.1``, ``split_seed = 0``.

    Args:
        path: folder.
        val_fraction, test_fraction, split_seed, source_name, clean: mesh folders only (a dataset
            folder has its own splits and source; passing them for one is a ``ValueError``).

    Returns:
        :class:`Dataset` with float64 ``V (N,n,3)`` and int64 ``F (m,3)``.

    Raises:
        ValueError: missing folder, unknown format/version, inconsistent arrays; for a mesh
            folder, naming the file: an empty folder, a folder of one mesh, meshes with different
            connectivity, a mesh that fails validation, an unknown source name, a bad manifest.
    """
    path = os.fspath(path)
    if not os.path.isdir(path):
        raise ValueError(f"dataset path {path!r} is not a folder")
    js = os.path.join(path, "dataset.json")
    folder_options = {"val_fraction": val_fraction, "test_fraction": test_fraction, "split_seed": split_seed,
                      "source_name": source_name}
    if not os.path.exists(js):
        given = {k: v for k, v in folder_options.items() if v is not None}
        return _load_mesh_folder(path, **{"val_fraction": 0.1, "test_fraction": 0.1, "split_seed": 0, **given},
                                 clean=bool(clean))
    set_options = sorted(k for k, v in folder_options.items() if v is not None) + (["clean"] if clean else [])
    if set_options:
        raise ValueError(f"{path}: {', '.join(set_options)} apply to mesh folders; this dataset folder has its own "
                         "splits and sources (dataset.json)")
    with open(js) as f:
        meta = json.load(f)
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise ValueError(f"{js}: expected format {FORMAT!r} version {VERSION}, got {meta.get('format')!r} {meta.get('version')!r}")
    npz = os.path.join(path, "shapes.npz")
    if not os.path.exists(npz):
        raise ValueError(f"{path}: dataset.json present but shapes.npz missing")
    z = _load_npz(npz)
    _check_arrays(z, npz)
    src = int(meta.get("source_index", 0))
    if not 0 <= src < len(z["V"]):
        raise ValueError(f"{js}: source_index {src} outside [0, {len(z['V'])})")
    return _dataset_from(path, meta, z)


#: the manifest that names several sources in a mesh folder (see :func:`load_dataset`)
SOURCES_MANIFEST = "sources.json"


def _fraction(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not 0 <= v < 1:
        raise ValueError(f"{name} must be a number in [0, 1), got {v!r}")
    return float(v)


def _held_count(fraction, n):
    """Shapes of a group of ``n`` held out for a ``fraction``: rounded, at least 1 from 5 shapes on."""
    k = int(round(fraction * n))
    return max(k, 1) if fraction > 0 and n >= 5 else k


def _read_manifest(path, files):
    """(source files in identity order, {file: source file}, held-out source files) of ``sources.json``."""
    import fnmatch

    mf = os.path.join(path, SOURCES_MANIFEST)
    try:
        with open(mf) as fh:
            man = json.load(fh)
    except json.JSONDecodeError as err:
        raise ValueError(f"{mf}: not valid JSON ({err})") from err
    groups, held = (man.get("sources"), man.get("held_out", [])) if isinstance(man, dict) else (None, None)
    if (not isinstance(groups, dict) or not groups or not all(isinstance(p, list) for p in groups.values())
            or not isinstance(held, list) or set(man) - {"sources", "held_out"}):
        raise ValueError(f"{mf}: expected {{\"sources\": {{\"SOURCE FILE\": [\"FILE OR PATTERN\", ...], ...}}, "
                         f"\"held_out\": [\"SOURCE FILE\", ...]}} (held_out optional)")
    for s in list(groups) + held:
        if s not in files:
            raise ValueError(f"{mf}: source {s!r} is not a mesh file of {path}")
    for s in held:
        if s not in groups:
            raise ValueError(f"{mf}: held_out names {s!r}, which is not one of the sources")
    if len(held) >= len(groups):
        raise ValueError(f"{mf}: every source is held out; at least one must be trained on")
    owner = {s: s for s in groups}
    for f in files:
        if f in owner:
            continue
        hits = [s for s, pats in groups.items() if any(fnmatch.fnmatchcase(f, p) for p in pats)]
        if len(hits) > 1:
            raise ValueError(f"{mf}: {f} matches the shapes of several sources ({', '.join(hits)})")
        if not hits:
            raise ValueError(f"{mf}: {f} matches no source's shapes; list it (or a pattern) under one source")
        owner[f] = hits[0]
    return list(groups), owner, held


def _load_mesh_folder(path, val_fraction=0.1, test_fraction=0.1, split_seed=0, source_name=None, clean=False):
    """A :class:`Dataset` of a folder of meshes with shared connectivity (see :func:`load_dataset`)."""
    val_fraction = _fraction("val_fraction", val_fraction)
    test_fraction = _fraction("test_fraction", test_fraction)
    if val_fraction + test_fraction >= 1:
        raise ValueError(f"val_fraction + test_fraction must be < 1, got {val_fraction} + {test_fraction}")
    files = sorted(f for f in os.listdir(path) if os.path.splitext(f)[1].lower() in MESH_SUFFIXES)
    if not files:
        raise ValueError(f"{path}: empty folder: no dataset.json and no {'/'.join(MESH_SUFFIXES)} mesh files")
    if len(files) == 1:
        raise ValueError(f"{path}: a folder of one mesh ({files[0]}); training needs the source and at least one "
                         "other pose of it with the same connectivity")
    if os.path.exists(os.path.join(path, SOURCES_MANIFEST)):
        if source_name is not None:
            raise ValueError(f"{path}: source_name {source_name!r} given, but {SOURCES_MANIFEST} names the sources")
        sources, owner, held = _read_manifest(path, files)
    else:
        src = files[0] if source_name is None else os.path.basename(os.fspath(source_name))
        if src not in files:
            raise ValueError(f"{path}: no mesh file named {source_name!r} for the source "
                             f"(files: {', '.join(files[:8])}{' ...' if len(files) > 8 else ''})")
        sources, owner, held = [src], {f: src for f in files}, []
    Vs, F0 = [], None
    for f in files:
        V, F = load_mesh(os.path.join(path, f), validate=False)
        if F0 is None:
            F0 = F
        elif not same_connectivity(F, F0):
            raise ValueError(f"{path}/{f}: connectivity differs from {files[0]} (all meshes must share F)")
        elif len(V) != len(Vs[0]):
            raise ValueError(f"{path}/{f}: {len(V)} vertices, {files[0]} has {len(Vs[0])}")
        Vs.append(V)
    V, F = np.stack(Vs), F0
    cleaned = None
    if clean:
        drop = np.zeros(len(F), bool)
        for x in V:
            drop |= degenerate_faces(x, F)
        if drop.all():
            raise ValueError(f"{path}: clean: every face is degenerate in some mesh")
        F = F[~drop]
        kept = np.unique(F)
        remap = np.full(V.shape[1], -1, np.int64)
        remap[kept] = np.arange(len(kept))
        cleaned = {"dropped_faces": int(drop.sum()), "dropped_vertices": int(V.shape[1] - len(kept)),
                   "kept_vertices": kept.tolist() if len(kept) < V.shape[1] else None}
        V, F = V[:, kept], remap[F]
    for f, x in zip(files, V):
        try:
            validate_mesh(x, F, name=f"{path}/{f}")
        except ValueError as err:
            hint = (" (pass --clean, or clean=True, to drop them from every mesh of the folder alike)"
                    if "clean_mesh" in str(err) and not clean else
                    " (--clean drops only degenerate faces and unreferenced vertices; repair this mesh)" if clean else "")
            raise ValueError(f"{err}{hint}") from None
    index = {f: i for i, f in enumerate(files)}
    source_rows = [index[s] for s in sources]
    source_of = np.array([index[owner[f]] for f in files], np.int64)
    rng = np.random.default_rng(split_seed)
    splits = {"train": [], "val": [], "test": []}
    for s in sources:
        members = [i for i in range(len(files)) if source_of[i] == index[s]]
        if s in held:
            splits.setdefault("test_identities", []).extend(members)
            continue
        poses = np.array([i for i in members if i != index[s]], np.int64)[rng.permutation(len(members) - 1)]
        n_val, n_test = _held_count(val_fraction, len(members)), _held_count(test_fraction, len(members))
        if len(poses) - n_val - n_test < 1 and (n_val or n_test):
            raise ValueError(f"{path}: source {s} has {len(members)} meshes, too few to hold out "
                             f"{n_val} for val and {n_test} for test and train on the rest")
        splits["val"] += poses[:n_val].tolist()
        splits["test"] += poses[n_val:n_val + n_test].tolist()
        splits["train"] += [index[s]] + poses[n_val + n_test:].tolist()
    splits = {k: sorted(v) for k, v in splits.items()}
    meta = {"format": FORMAT, "version": VERSION, "family": None, "source_index": source_rows[0], "files": files,
            "splits": splits, "part_names": [], "val_fraction": val_fraction, "test_fraction": test_fraction,
            "split_seed": int(split_seed)}
    arrays = {"V": V, "F": F}
    identity_index = None
    if len(sources) > 1:
        meta.update(sources=source_rows, source_files=sources,
                    holdout_identities=[k for k, s in enumerate(sources) if s in held])
        identity_index = np.array([sources.index(owner[f]) for f in files], np.int64)
        arrays["source_of"] = source_of
    if cleaned is not None:
        meta["cleaned"] = cleaned
    return Dataset(path=path, V=V, F=F, source_index=source_rows[0], meta=meta,
                   fingerprint=array_fingerprint(arrays), source_of=source_of, identity_index=identity_index)
