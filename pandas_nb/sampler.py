r"""What a training step draws from: the mesh contexts of a dataset's poses, grouped by source, and
the seeded draws of a step.

A :class:`ContextBank` prepares the :class:`~pandas_nb.nn.context.SourceContext` of every pose it is
given once (operators cached on disk by :mod:`pandas_nb.operators`; under DDP the processes share
that work, :func:`prepare_shared`) and groups the poses by their source (``Dataset.source_of``):
one :class:`Group` per identity, each with its own source context and Poisson factorisation.
Optional groups and encodings on other triangulations come from the dataset's ``remeshed/``
variants (:mod:`pandas_nb.augment`, :attr:`~pandas_nb.config.TrainConfig.remeshed_sources` and
:attr:`~pandas_nb.config.TrainConfig.augment_faces`).

:meth:`ContextBank.draw` picks the group and the targets of one step from a generator seeded by
``(seed, rank, step)`` (:func:`step_generator`), so a resumed run draws what an uninterrupted one
would have; with one group it draws exactly what a single-source run draws.
:func:`spread` picks the validation shapes evenly over the identities.

>>> g = step_generator(0, 0, 5)
>>> bool(torch.equal(torch.randperm(6, generator=g), torch.randperm(6, generator=step_generator(0, 0, 5))))
True
>>> spread(range(6), {i: i // 3 for i in range(6)}, 4)
[0, 1, 3, 4]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .config import TrainConfig
from .distributed import barrier, rank_and_world

__all__ = ["Group", "ContextBank", "prepare_shared", "step_generator", "spread", "identity_of_source"]


def step_generator(seed: int, rank: int, step: int) -> torch.Generator:
    """The torch generator of step ``step`` on process ``rank`` of a run seeded by ``seed``."""
    g = torch.Generator()
    g.manual_seed((seed * 1_000_003 + rank * 7_919 + step * 104_729) % (2**63 - 1))
    return g


def identity_of_source(ds) -> dict:
    """source index -> identity number (its position in ``ds.sources``)."""
    return {int(s): i for i, s in enumerate(ds.sources)}


def spread(indices, identity, cap: int) -> list[int]:
    """At most ``cap`` of ``indices``, taken in turn from each identity (the first ones of each), in
    the order of ``indices``: with one identity, the first ``cap``.

    Args:
        indices: shape indices; identity: dict index -> identity; cap: how many to keep.
    """
    indices = [int(i) for i in indices]
    if len(indices) <= cap:
        return indices
    queues: dict = {}
    for i in indices:
        queues.setdefault(identity[i], []).append(i)
    chosen, depth = set(), 0
    while len(chosen) < cap:
        for q in queues.values():
            if depth < len(q) and len(chosen) < cap:
                chosen.add(q[depth])
        depth += 1
    return [i for i in indices if i in chosen]


def prepare_shared(model, meshes, cache_dir=None, progress: bool = False, desc: str = "operators",
                   shared: bool = False) -> list:
    """Mesh contexts of ``meshes`` (list of (V, F)). With ``shared`` under DDP with a disk cache,
    each process first computes its share of the operators (filling the cache), then every process
    reads them all; every process must then make the same call."""
    from tqdm.auto import tqdm

    rank, world = rank_and_world()
    if shared and world > 1 and cache_dir is not False:
        for V, F in tqdm(meshes[rank::world], desc=desc, disable=not progress, leave=False):
            model.prepare(V, F, cache_dir=cache_dir)
        barrier()
        return [model.prepare(V, F, cache_dir=cache_dir) for V, F in meshes]
    return [model.prepare(V, F, cache_dir=cache_dir)
            for V, F in tqdm(meshes, desc=desc, disable=not progress, leave=False)]


@dataclass
class Group:
    """One training source and the targets decoded from it (keys into :attr:`ContextBank.ctx`)."""

    name: str
    identity: int
    source: object
    keys: np.ndarray
    source_index: int = -1  # the source's dataset index (-1: a remeshed source)


class ContextBank:
    """Mesh contexts of a dataset's poses, prepared once, grouped by source.

    Registered shapes are keyed by their dataset index; targets carried onto a remeshed source
    (:attr:`~pandas_nb.config.TrainConfig.remeshed_sources`) get keys from ``len(ds.V)`` on.
    ``enc[key]`` lists the scan-like encodings of a target
    (:attr:`~pandas_nb.config.TrainConfig.augment_faces`).

    Args:
        model: prepares the contexts (``model.prepare``).
        ds: the dataset; indices: the poses (each grouped with its source, which is prepared too).
        progress: tqdm bars; cache_dir: operator cache folder.
        tc: the training settings that ask for remeshed sources and scan-like encodings (``None``:
            the registered poses only).
        shared: every process of a DDP run builds this bank and shares the operators' work
            (:func:`prepare_shared`); ``False`` (one process alone, e.g. rank 0's validation).
    """

    def __init__(self, model, ds, indices, progress: bool = False, cache_dir=None, tc: TrainConfig | None = None,
                 shared: bool = False):
        self.model, self.ds = model, ds
        indices = [int(i) for i in dict.fromkeys(int(i) for i in indices)]
        source_of, ident = np.asarray(ds.source_of, np.int64), identity_of_source(ds)
        sources = list(dict.fromkeys(int(source_of[i]) for i in indices))
        keys = sources + [i for i in indices if i not in set(sources)]
        self.shared = shared
        ctxs = prepare_shared(model, [(ds.V[i], ds.F) for i in keys], cache_dir, progress, "operators", shared)
        self.ctx = dict(zip(keys, ctxs))
        self.groups = [
            Group(f"identity {ident.get(s, s)}", ident.get(s, s), self.ctx[s],
                  np.array([i for i in indices if source_of[i] == s], np.int64), s)
            for s in sources]
        self.enc: dict = {}
        self._jac: dict = {}
        self._weights: dict = {}
        self._source_of_key = {int(k): g.source for g in self.groups for k in g.keys}
        if tc is not None and (tc.remeshed_sources or (tc.augment_faces and tc.augment_fraction > 0)):
            self._add_variants(tc, cache_dir, progress)

    def _variant(self, s: int, faces: int, holes: int = 0, hole_radius: float = 0.04, noise: float = 0.0):
        """The :class:`~pandas_nb.augment.Triangulation` of source ``s`` from ``remeshed/faces_<faces>``."""
        from .augment import Triangulation

        rem = getattr(self.ds, "remeshed", None) or {}
        if faces not in rem:
            raise ValueError(f"train: the dataset has no remeshed variant with {faces} faces "
                             f"(available: {sorted(rem)}; make one with data_synth make --remeshed-faces)")
        R = rem[faces]
        rows = np.flatnonzero(R.pose_index == s)
        if len(rows) == 0:
            raise ValueError(f"train: remeshed/faces_{faces} has no row for the rest pose {s}")
        return Triangulation.from_mesh(self.ds.V[s], self.ds.F, R.V[rows[0]], R.F, holes=holes,
                                       hole_radius=hole_radius, noise=noise, name=f"{faces} faces")

    def _add_variants(self, tc: TrainConfig, cache_dir, progress: bool):
        ds, N = self.ds, len(self.ds.V)
        registered = list(self.groups)
        meshes, plan = [], []  # plan: (kind, group or key, key) per mesh, in order
        next_key = N
        for g in registered:
            s = g.source_index
            poses = [int(k) for k in g.keys if int(k) != s]
            for c in tc.remeshed_sources:
                T = self._variant(s, c)
                chosen = poses[: tc.remeshed_poses]
                meshes.append(T.pose(ds.V[s], ds.F))
                plan.append(("source", (g, c), None))
                for i in chosen:
                    meshes.append(T.pose(ds.V[i], ds.F))
                    plan.append(("target", (g, c), next_key))
                    next_key += 1
            if tc.augment_fraction > 0:
                for v, c in enumerate(tc.augment_faces):
                    T = self._variant(s, c, tc.augment_holes, tc.augment_hole_radius, tc.augment_noise)
                    for i in poses[: tc.augment_poses]:
                        meshes.append(T.pose(ds.V[i], ds.F, seed=[tc.seed, i, v]))
                        plan.append(("encoding", None, i))
        ctxs = prepare_shared(self.model, meshes, cache_dir, progress, "remeshed operators", self.shared)
        new_groups: dict = {}
        for (kind, where, key), ctx in zip(plan, ctxs):
            if kind == "source":
                g, c = where
                new_groups[(g.name, c)] = Group(f"{g.name} at {c} faces", g.identity, ctx, [])
            elif kind == "target":
                g, c = where
                grp = new_groups[(g.name, c)]
                grp.keys.append(key)
                self.ctx[key] = ctx
                self._source_of_key[key] = grp.source
            else:
                self.enc.setdefault(key, []).append(ctx)
        for grp in new_groups.values():
            grp.keys = np.array(grp.keys, np.int64)
            if len(grp.keys):
                self.groups.append(grp)

    @property
    def n_targets(self) -> int:
        """Targets over all groups."""
        return int(sum(len(g.keys) for g in self.groups))

    def draw(self, g: torch.Generator, batch_size: int, augment_fraction: float = 0.0):
        """The group and target keys of one step, drawn from ``g``; with one group exactly the draws
        of a single-source run. A group is chosen with probability proportional to its number of
        targets; then ``batch_size`` distinct targets of it (with replacement when it has fewer).
        Returns ``(group, keys, encodings)``; ``encodings`` is None or one entry per key (None: the
        target itself)."""
        grp = self.groups[0]
        if len(self.groups) > 1:
            k = int(torch.randint(self.n_targets, (1,), generator=g))
            sizes = np.cumsum([len(x.keys) for x in self.groups])
            grp = self.groups[int(np.searchsorted(sizes, k, side="right"))]
        idx = grp.keys
        if batch_size <= len(idx):
            pick = idx[torch.randperm(len(idx), generator=g)[:batch_size].numpy()]
        else:
            pick = idx[torch.randint(len(idx), (batch_size,), generator=g).numpy()]
        enc = None
        if augment_fraction > 0 and self.enc:
            u = torch.rand(len(pick), generator=g).tolist()
            v = torch.randint(1 << 30, (len(pick),), generator=g).tolist()
            enc = [self.enc[int(i)][v[b] % len(self.enc[int(i)])] if int(i) in self.enc and u[b] < augment_fraction
                   else None for b, i in enumerate(pick)]
            if all(e is None for e in enc):
                enc = None
        return grp, pick, enc

    def motion_weights(self, grp: Group, floor: float) -> torch.Tensor:
        """(n,) vertex weights of the source of ``grp`` from the motion of its training targets
        (:func:`pandas_nb.losses.motion_weights`), computed once per group."""
        from .losses import motion_weights

        key = (grp.name, float(floor))
        if key not in self._weights:
            targets = torch.stack([self.ctx[int(k)].verts for k in grp.keys])
            self._weights[key] = motion_weights(grp.source.verts, targets, floor).to(grp.source.face_areas.dtype)
        return self._weights[key]

    def jacobians(self, i: int) -> torch.Tensor:
        """(m, 3, 3) exact Jacobians of the map source -> target ``i`` (model dtype), computed once."""
        if i not in self._jac:
            S = self._source_of_key[i]
            J = S.solver.jacobians(self.ctx[i].V)
            self._jac[i] = torch.as_tensor(J, dtype=S.face_areas.dtype, device=S.verts.device)
        return self._jac[i]

    def batch(self, source, idx, with_jacobians: bool = False):
        """The stacked tensors of targets ``idx`` decoded from ``source``: ``(contexts, targets
        (B, n, 3), component centroids (B, C, 3), face normals (B, m, 3), exact Jacobians (B, m, 3, 3)
        or None)``."""
        ctxs = [self.ctx[int(i)] for i in idx]
        targets = torch.stack([c.verts for c in ctxs])
        normals = torch.stack([c.face_normals for c in ctxs])
        centroids = source.component_centroids(targets)
        J = torch.stack([self.jacobians(int(i)) for i in idx]) if with_jacobians else None
        return ctxs, targets, centroids, normals, J
