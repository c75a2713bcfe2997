"""Writing a generated dataset folder (format: :mod:`pandas_nb.dataset`).

:func:`make_dataset` takes the family, the number of shapes, the seed and the folder, and what
else the folder holds as :class:`DatasetOptions` (identities, motions, scans, partial poses,
remeshed copies), given as keywords or as one object::

    make_dataset("hand", 40, 0, out, identities=3, n_scans=0)
    make_dataset("hand", 40, 0, out, DatasetOptions(identities=3, n_scans=0))
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace

import numpy as np
from tqdm.auto import tqdm

from pandas_nb.dataset import save_dataset, save_npz
from pandas_nb.mesh import write_ply

from .api import (FAMILIES, default_faces, keyframe_frames, make_template, motion_keyframes, partial_pose,
                  sample_poses, sequence, with_identity)
from .families import IDENTITY_RANGES, sample_identity
from .ict import ICT_FAMILY, make_ict_dataset
from .scan import scan
from .splits import check_int, check_split_size, split_indices

__all__ = ["DatasetOptions", "PARTIAL_GROUPS", "make_dataset"]

# the part groups whose partial poses are stored with every dataset
PARTIAL_GROUPS = {
    "hand": ["index", "thumb", "fingers"],
    "body": ["left_arm", "right_leg", "upper_body"],
    "face": ["jaw", "mouth_left", "brows"],
}


@dataclass(frozen=True)
class DatasetOptions:
    """What a generated dataset holds besides its ``n`` shapes (see :func:`make_dataset`).

    Attributes:
        faces: template face count (None: the family's).
        identity: identity of identity 0's template (dict, None: the family's default).
        identities: number of training identities K (>= 1), each with its rest pose as a source.
        holdout_identities: number H of held-out identities (>= 0).
        holdout_poses: random poses per held-out identity (>= 1; None: as many as identity 0 has
            in test).
        frames: frames per named motion (>= 2); on the default (staggered) data a motion gets the
            fewest frames from ``frames`` on that put each of its keyframes on a frame
            (:func:`data_synth.api.keyframe_frames`).
        n_scans: scans of the first test poses of each identity (>= 0).
        n_partial_targets: test poses of each identity whose partial poses are stored (>= 0).
        remeshed_faces: face counts of the remeshed copies (each >= 4, distinct, none the dataset's own).
        rigid: the rigid control family, the data as it was before soft tissue (byte for byte): no soft
            tissue, straight motions (see :mod:`data_synth.tissue`), and partial poses taken from the
            test pose itself (its parts' ancestors not put at rest, no ``target`` stored).

    Raises:
        ValueError: a count that is not an integer in its range, or repeated remeshed counts.
    """

    faces: int | None = None
    identity: dict | None = None
    identities: int = 1
    holdout_identities: int = 0
    holdout_poses: int | None = None
    frames: int = 9
    n_scans: int = 4
    n_partial_targets: int = 2
    remeshed_faces: tuple = ()
    rigid: bool = False

    def __post_init__(self):
        set_ = object.__setattr__
        if not isinstance(self.rigid, (bool, np.bool_)):
            raise ValueError(f"rigid must be True or False, got {self.rigid!r}")
        for name, low in (("identities", 1), ("holdout_identities", 0), ("frames", 2), ("n_scans", 0),
                          ("n_partial_targets", 0)):
            set_(self, name, check_int(name, getattr(self, name), low))
        if self.holdout_poses is not None:
            set_(self, "holdout_poses", check_int("holdout_poses", self.holdout_poses, 1))
        remeshed = tuple(check_int("remeshed face count", c, 4) for c in self.remeshed_faces)
        if len(set(remeshed)) != len(remeshed):
            raise ValueError(f"remeshed face counts repeat: {list(remeshed)}")
        set_(self, "remeshed_faces", remeshed)

    def changed(self):
        """Names of the fields that differ from their defaults, sorted."""
        default = DatasetOptions()
        return sorted(f.name for f in fields(self) if getattr(self, f.name) != getattr(default, f.name))


@dataclass(frozen=True)
class _Output:
    """Where and how a dataset is written: the folder, the seed, the options, progress bars."""

    out: str
    seed: int
    options: DatasetOptions
    progress: bool


def _identity_file(path, i):
    """``sequences/fist.npz`` -> ``sequences/fist_id3.npz`` for identity ``i > 0`` (identity 0 keeps the name)."""
    if i == 0:
        return path
    stem, ext = os.path.splitext(path)
    return f"{stem}_id{i}{ext}"


def _scan_seed(seed, i, k):
    """Seed of scan ``k`` of identity ``i`` (identity 0: ``seed * 1000 + k`` as in single-identity datasets)."""
    return int(seed) * 1000 + int(k) + 10**9 * int(i)


def _write_identity_extras(to, T, i, params, targets, tag):
    """Sequences, partial poses (of the first ``n_partial_targets`` of ``targets``) and scans (of the
    first ``n_scans``) of identity ``i`` (template ``T``) into :class:`_Output` ``to``; returns their
    metadata.

    ``tag`` is a dict added to every entry (``{"source": s}`` in multi-source datasets, else empty).
    """
    out, frames, family = to.out, to.options.frames, T.family
    seqs = {}
    for name in sorted(T.motions):
        # staggered paths bend between keyframes: put every keyframe on a frame, and say where
        n_frames = keyframe_frames(T, name, frames) if T.stagger else frames
        P, S = sequence(T, name, n_frames)
        f = _identity_file(f"sequences/{name}.npz", i)
        save_npz(os.path.join(out, f), {"V": S.astype(np.float32), "params": P.astype(np.float32),
                                        "t": np.linspace(0, 1, n_frames).astype(np.float32)})
        seqs[name] = {"file": f, "frames": int(n_frames), **tag}
        if T.stagger:
            seqs[name]["keyframes"] = motion_keyframes(T, n_frames)[name]
    items, PV, PP, PM, PT = [], [], [], [], []
    # the local target: pose j with the group's ancestors at rest, so that the masked region moves the
    # same way in the target and in the partial pose (its ground truth); the rigid control family
    # keeps its data as it was: the partial pose of pose j itself
    legacy = to.options.rigid
    for j in targets[:to.options.n_partial_targets]:
        for g in PARTIAL_GROUPS[family]:
            ancestors = T.ancestor_parts(g)
            full = params[j] if legacy or not ancestors else np.where(T.dof_mask(ancestors), 0.0, params[j])
            q, X, m = partial_pose(T, full, g)
            items.append({"name": f"{g}_pose{j}", "parts": [g], "affected_parts": [T.part_names[a] for a in T.affected_parts(g)],
                          "pose_index": int(j), "row": len(items), **tag})
            if not legacy:
                items[-1]["ancestors_at_rest"] = [T.part_names[a] for a in ancestors]
                PT.append(T.pose(full))
            PV.append(X)
            PP.append(q)
            PM.append(m)
    partials = {"file": _identity_file("partials/partials.npz", i), "items": items}
    if items:
        arrays = {"V": np.array(PV, np.float32), "params": np.array(PP, np.float32), "mask": np.array(PM, np.float32)}
        if PT:
            arrays["target"] = np.array(PT, np.float32)
        save_npz(os.path.join(out, partials["file"]), arrays)
    scans = []
    desc = f"{family} scans" + (f" (identity {i})" if i else "")
    for k, j in enumerate(tqdm(targets[:to.options.n_scans], desc=desc, disable=not to.progress)):
        sc = scan(T, params[j], seed=_scan_seed(to.seed, i, k))
        f = f"scans/scan_{k:03d}.ply" if i == 0 else f"scans/scan_id{i}_{k:03d}.ply"
        write_ply(os.path.join(out, f), sc.V, sc.F)
        scans.append({"file": f, "pose_index": int(j), "rotation": sc.rotation.tolist(), "translation": sc.translation.tolist(),
                      "n_vertices": int(len(sc.V)), "n_faces": int(len(sc.F)), **sc.info, **tag})
    return seqs, partials, scans


def _write_remeshed(out, remeshed, templates, rows_of, params, progress):
    """``remeshed/faces_C.npz`` for every face count C of ``remeshed`` (dict C -> identity 0's template
    meshed again with about C faces by :func:`data_synth.make_template`).

    Every other identity is that mesh re-shaped by :func:`data_synth.with_identity`, as the
    dataset's own identities are made from its template, so one file has one connectivity. Each
    identity ``i`` is posed with the parameters of the dataset shapes ``rows_of[i]`` (its rest pose first).

    Returns:
        list of metadata dicts, one per count.
    """
    entries = []
    for c, R0 in tqdm(remeshed.items(), desc="remeshed", disable=not progress):
        Vs, pose_index, ident = [], [], []
        for i, U in enumerate(templates):
            R = R0 if i == 0 else with_identity(R0, U.identity)
            rows = np.asarray(rows_of[i], np.int64)
            Vs.append(R.pose(params[rows]))
            pose_index.append(rows)
            ident.append(np.full(len(rows), i))
        pose_index = np.concatenate(pose_index)
        f = f"remeshed/faces_{int(c)}.npz"
        save_npz(os.path.join(out, f), {
            "V": np.concatenate(Vs).astype(np.float32), "F": R0.F.astype(np.int32), "labels": R0.labels.astype(np.int32),
            "params": params[pose_index].astype(np.float32), "pose_index": pose_index.astype(np.int32),
            "identity_index": np.concatenate(ident).astype(np.int32),
        })
        entries.append({"file": f, "faces_requested": int(c), "faces": int(len(R0.F)), "vertices": int(len(R0.V)),
                        "rows": int(len(pose_index))})
    return entries


def _sample_shapes(T, n, seed, options, progress):
    """The identities and shapes of a dataset (see :func:`make_dataset`), K = ``options.identities``,
    H = ``options.holdout_identities``.

    Returns:
        templates (K + H :class:`Template`), V (N, n, 3) float64, params (N, P) float64 (float32
        values), identity_index (N,) int64, sources (list of K + H int), splits (dict), M (poses per
        held-out identity, 0 without any).
    """
    family = T.family
    K, H, holdout_poses = options.identities, options.holdout_identities, options.holdout_poses
    rng = np.random.default_rng(seed)
    templates = [T] + [with_identity(T, sample_identity(family, rng)) for _ in range(K - 1)]
    idn_index = np.zeros(n, np.int64)
    if K > 1:
        idn_index[:K] = np.arange(K)
        idn_index[K:] = rng.permutation(np.arange(n - K) % K)
    splits = split_indices(n, rng, idn_index, sources=range(K))
    sources, M, hrng = list(range(K)), 0, None
    if H:
        hrng = np.random.default_rng([seed, 1])
        M = int(holdout_poses) if holdout_poses is not None else int(sum(idn_index[j] == 0 for j in splits["test"]))
        templates += [with_identity(T, sample_identity(family, hrng)) for _ in range(H)]
        sources += [n + h * (M + 1) for h in range(H)]
        idn_index = np.concatenate([idn_index, np.repeat(np.arange(K, K + H), M + 1)])
        splits["test_identities"] = list(range(n, len(idn_index)))
    params = np.zeros((len(idn_index), T.n_params))
    V = np.zeros((len(idn_index),) + T.V.shape)
    chunk = 50
    with tqdm(total=len(V) - len(sources), desc=f"{family} poses", disable=not progress) as bar:
        for k, U in enumerate(templates):
            V[sources[k]] = U.V
            idx = np.flatnonzero(idn_index == k)
            idx = idx[idx != sources[k]]
            r = rng if k < K else hrng
            for s in range(0, len(idx), chunk):
                sel = idx[s : s + chunk]
                # the stored (float32) values are the truth
                params[sel] = sample_poses(U, len(sel), r).astype(np.float32).astype(np.float64)
                V[sel] = U.pose(params[sel])
                bar.update(len(sel))
    return templates, V, params, idn_index, sources, splits, M


def make_dataset(family, n, seed, out, options=None, *, progress=True, **fields):
    """Generate a dataset folder.

    With one identity, shape 0 is the rest pose (the source) and shapes 1..n-1 are random poses
    (:func:`data_synth.sample_poses`). Also written: every named motion with ``frames`` frames,
    partial poses of the first ``n_partial_targets`` test poses for the family's
    :data:`PARTIAL_GROUPS`, and scans (:func:`data_synth.scan`) of the first ``n_scans`` test
    poses (fewer when the test split is smaller).

    With ``identities = K > 1`` there are K sources: identity 0 is the template's, K - 1 more are
    drawn with :func:`data_synth.sample_identity` and built with :func:`data_synth.with_identity`
    (same connectivity). Shapes ``0..K-1`` are their rest poses, all in train; the other ``n - K``
    shapes are random poses, spread evenly over the identities, each posed on its own identity;
    every identity has about 10% of its shapes in val and in test. Each identity gets its own
    sequences, partial poses (of its own test poses) and scans.

    ``holdout_identities = H`` adds H more identities (drawn from a separate random stream, so the
    first ``n`` shapes do not change) with their rest pose and ``holdout_poses`` random poses each,
    appended after shape ``n - 1``; they are only in the split ``"test_identities"``.
    ``remeshed_faces`` writes every identity meshed again at each of these face counts, posed with
    the parameters of its rest pose and its test poses (see :func:`_write_remeshed`).

    Everything is a function of the arguments except ``progress``: same arguments, same bytes. With
    one identity and no held-out identities, the files are those of the single-source format.

    Args:
        family: "hand", "body", "face", or "ict_face" (see :func:`data_synth.ict.make_ict_dataset`;
            it takes only ``n``, ``seed``, ``out``, ``progress``). n: number of shapes (>= 3 per identity).
        seed: int >= 0. out: output folder (created; existing generator files are overwritten).
        options: a :class:`DatasetOptions` (default: its defaults).
        progress: show progress bars.
        **fields: fields of :class:`DatasetOptions` (``faces``, ``identity``, ``identities``,
            ``holdout_identities``, ``holdout_poses``, ``frames``, ``n_scans``,
            ``n_partial_targets``, ``remeshed_faces``); they override those of ``options``.

    Returns:
        str, the output folder.
    """
    opts = DatasetOptions(**fields) if options is None else replace(options, **fields)
    if family not in FAMILIES + (ICT_FAMILY,):
        raise ValueError(f"unknown family {family!r}; choose one of {FAMILIES + (ICT_FAMILY,)}")
    if family == ICT_FAMILY:
        bad = opts.changed()
        if bad:
            raise ValueError(f"family 'ict_face' is the fixed ICT FaceKit mesh with blendshape poses; {', '.join(bad)} "
                             "do not apply to it")
        return make_ict_dataset(n, seed, out, progress=progress)
    n = check_int("n", n, 0)
    seed = check_int("seed", seed, 0)
    K, H, faces, remeshed_faces = opts.identities, opts.holdout_identities, opts.faces, list(opts.remeshed_faces)
    check_split_size(n, K)
    T = make_template(family, faces=faces, identity=opts.identity, rigid=opts.rigid)
    own_faces = default_faces(family) if faces is None else int(faces)
    if own_faces in remeshed_faces:
        raise ValueError(f"remeshed face counts must differ from the dataset's own ({own_faces}), got {remeshed_faces}")
    remeshed = {c: make_template(family, faces=c, identity=T.identity, rigid=opts.rigid) for c in remeshed_faces}
    multi = K > 1 or H > 0
    templates, V, params, idn_index, sources, splits, M = _sample_shapes(T, n, seed, opts, progress)
    os.makedirs(out, exist_ok=True)
    for sub in ("sequences", "partials", "scans") + (("remeshed",) if remeshed_faces else ()):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    per_identity, test_rows = [], []
    for i, U in enumerate(templates):
        own = splits["test"] if i < K else splits["test_identities"]
        targets = [j for j in own if idn_index[j] == i and j != sources[i]]
        test_rows.append([sources[i]] + targets)
        tag = {"source": sources[i]} if multi else {}
        seqs, partials, scans = _write_identity_extras(_Output(out, seed, opts, progress), U, i, params, targets, tag)
        per_identity.append({"index": i, "source": sources[i], "identity": U.identity, "holdout": i >= K,
                             "sequences": seqs, "partials": partials, "scans": scans})
    generator = {"name": "data_synth", "faces": int(len(T.F)), "vertices": int(len(T.V)), "n": int(n),
                 "frames": int(opts.frames), "identity": T.identity, "limits": T.limits.tolist(),
                 "parents": T.parents.tolist(), "part_groups": T.part_groups,
                 "identities": int(K), "identity_names": sorted(IDENTITY_RANGES[family])}
    if not opts.rigid:  # a rigid dataset's files stay those of the generator before soft tissue
        generator.update(soft_tissue=T.tissue is not None, stagger=float(T.stagger))
    meta = {
        "seed": int(seed), "part_names": T.part_names, "dof_names": T.dof_names, "generator": generator,
        "sequences": per_identity[0]["sequences"], "partials": per_identity[0]["partials"],
        "scans": per_identity[0]["scans"],
    }
    extra = {}
    if multi:
        names = sorted(IDENTITY_RANGES[family])
        extra = {"identity": np.array([[U.identity[k] for k in names] for U in templates], np.float32)[idn_index],
                 "identity_index": idn_index.astype(np.int32), "source_of": np.asarray(sources, np.int32)[idn_index]}
        generator.update(holdout_identities=int(H), holdout_poses=int(M))
        meta.update(sources=sources, holdout_identities=list(range(K, K + H)), identities=per_identity)
    if remeshed_faces:
        generator["remeshed_faces"] = remeshed_faces
        meta["remeshed"] = _write_remeshed(out, remeshed, templates, test_rows, params, progress)
    save_dataset(out, V, T.F, splits, source_index=0, family=family, labels=T.labels, params=params,
                 weights=T.weights, meta_extra=meta, extra_arrays=extra)
    return out
