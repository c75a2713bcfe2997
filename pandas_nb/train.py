r"""Training PaNDaS: the loop, validation, distributed data parallel, the ``train`` CLI.

One step draws one source and ``batch_size`` targets of it from the train split (all share the
source's connectivity, so they share its Poisson factorisation and local features ``u``),
reconstructs every target from its code and minimises :func:`pandas_nb.losses.pandas_loss`.
A dataset with several sources (identities, ``Dataset.source_of``) has one group of targets per
source, each with its own :class:`~pandas_nb.nn.context.SourceContext`; a step picks a group with
probability proportional to its number of training targets. Optional groups and encodings on
other triangulations come from the dataset's ``remeshed/`` variants (:mod:`pandas_nb.augment`,
:attr:`TrainConfig.remeshed_sources` and :attr:`TrainConfig.augment_faces`).
The Poisson solve gets each target's component means, so translation is given, not learned
(:mod:`pandas_nb.losses`). Operators of every mesh are precomputed once (and cached on disk by
:mod:`pandas_nb.operators`; under DDP the ranks share that work).

Validation and the final metrics decode every pose from its own source and report the error per
identity (``"per_identity"``); ``metrics["test_identities"]`` scores the identities that the
dataset holds out (split ``test_identities``), each decoded from its own rest pose, which the model
never saw. The rest poses themselves are left out of every score (a source decodes to itself).

Reproducibility: the weights are initialised from ``seed``; the source and targets of step ``t``
on rank ``r`` are drawn from a generator seeded by ``(seed, r, t)``, so a resumed run draws what
an uninterrupted one would have, and the same seed and data give the same weights on CPU. A
single-source dataset draws exactly what it drew before several sources existed.

Distributed: run the same command under ``torchrun --nproc_per_node N``; each process draws its
own targets, gradients are averaged by ``DistributedDataParallel`` (gloo on CPU, nccl on CUDA), and
rank 0 validates, shows progress and writes checkpoints; at the end the replicas are compared
(``metrics["replica_max_abs_diff"]``, 0 when DDP kept them equal).

Threads: on a CPU shared with other work, two OpenMP threads per process can be several times
slower than one (threads spin-wait for each other); use ``--threads 1`` and, for two cores,
``torchrun --nproc_per_node 2``.

Checkpoints are written and read by :mod:`pandas_nb.checkpoint` (this module re-exports
``save_checkpoint``, ``read_checkpoint`` and ``load_checkpoint``); the configurations live in
:mod:`pandas_nb.config` (re-exported here: ``TrainConfig``, ``PaNDaSConfig``, ``PRESETS``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn

from .checkpoint import (CHECKPOINT_FORMAT, build_model, config_kind, load_checkpoint, model_from_checkpoint,
                         read_checkpoint, save_checkpoint)
from .config import PRESETS, PaNDaSConfig, TrainConfig
from .losses import pandas_loss
from .mesh import bounding_box_diagonal
from .nn.model import PaNDaS

__all__ = [
    "TrainConfig",
    "TrainResult",
    "train",
    "evaluate_reconstruction",
    "save_checkpoint",
    "read_checkpoint",
    "load_checkpoint",
    "cli_main",
    "report",
    "CHECKPOINT_FORMAT",
]

@dataclass
class TrainResult:
    """What :func:`train` returns: the model (eval mode), metrics, loss curves, where it was saved."""

    model: PaNDaS
    metrics: dict
    curves: dict
    checkpoint: Path | None


# ---------------------------------------------------------------------------------- helpers


def _as_dataset(data):
    if isinstance(data, (str, os.PathLike)):
        from .dataset import load_dataset

        return load_dataset(data)
    for attr in ("V", "F", "source_index", "split", "fingerprint"):
        if not hasattr(data, attr):
            raise ValueError(f"train: data must be a dataset folder or a Dataset (missing attribute {attr!r})")
    return data


def _dist() -> tuple[int, int]:
    """(rank, world_size) of the default process group, (0, 1) when not distributed."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _split(ds, name: str) -> np.ndarray:
    try:
        idx = np.asarray(ds.split(name), dtype=np.int64)
    except (KeyError, ValueError):
        return np.zeros(0, dtype=np.int64)
    return idx


def _step_generator(seed: int, rank: int, step: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed((seed * 1_000_003 + rank * 7_919 + step * 104_729) % (2**63 - 1))
    return g


def _sources_of(ds) -> np.ndarray:
    """(N,) int64 index of every shape's source (``Dataset.source_of``: all ``source_index`` for a
    single-source dataset)."""
    return np.asarray(ds.source_of, np.int64)


def _identity_of_source(ds) -> dict:
    """source index -> identity number (its position in ``ds.sources``)."""
    return {int(s): i for i, s in enumerate(ds.sources)}


def _spread(indices, identity, cap: int) -> list[int]:
    """At most ``cap`` of ``indices``, taken in turn from each identity (the first ones of each), in
    the order of ``indices``: with one identity, the first ``cap``."""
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


def _codes_of(model, ctxs) -> torch.Tensor:
    """(B, r) ``z(T)`` of meshes of any connectivities: one batched encoder pass per connectivity."""
    groups: list[list[int]] = []
    for b, c in enumerate(ctxs):
        for g in groups:
            ref = ctxs[g[0]]
            if ref.F.shape == c.F.shape and len(ref.V) == len(c.V) and np.array_equal(ref.F, c.F):
                g.append(b)
                break
        else:
            groups.append([b])
    out = [None] * len(ctxs)
    for g in groups:
        Z = model.shape_codes([ctxs[b] for b in g])
        for k, b in enumerate(g):
            out[b] = Z[k]
    return torch.stack(out)


class _ReconstructionLoss(nn.Module):
    """``forward(ctx_S, ctx_Ts, targets (B,n,3), centroids (B,C,3), normals (B,m,3), J_target, ctx_codes)
    -> (loss, parts)``.

    ``ctx_codes`` (optional): the meshes to encode instead of ``ctx_Ts`` (e.g. scan-like versions
    of the targets, of another connectivity); the loss stays on ``targets``. A module so that
    DistributedDataParallel can wrap it (its forward is what DDP hooks)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, ctx_S, ctx_Ts, targets, centroids, normals, J_target=None, ctx_codes=None):
        if ctx_codes is None:
            X, J = self.model.reconstruct(ctx_S, ctx_Ts, centroids)
        else:
            codes = _codes_of(self.model, [ctx_S, *ctx_codes])
            X, J = self.model.decode_batch(ctx_S, codes[1:] - codes[:1], self.model.local_features(ctx_S), centroids,
                                           nonfinite="nan")
        cfg = self.model.config
        return pandas_loss(X, targets, J, ctx_S.edges, normals, cfg.loss.lambda_n, cfg.arch.coord_scale,
                           cfg.loss.lambda_j, J_target, ctx_S.face_normals)


@dataclass
class _Group:
    """One training source and the targets decoded from it (keys into :attr:`_Bank.ctx`)."""

    name: str
    identity: int
    source: object
    keys: np.ndarray
    source_index: int = -1  # the source's dataset index (-1: a remeshed source)


def _prepare_shared(model, meshes, cache_dir, rank: int, world: int, progress: bool, desc: str) -> list:
    """Mesh contexts of ``meshes`` (list of (V, F)). Under DDP with a disk cache each rank first
    computes its share of the operators (filling the cache), then every rank reads them all."""
    from tqdm.auto import tqdm

    if world > 1 and cache_dir is not False:
        for V, F in tqdm(meshes[rank::world], desc=desc, disable=not progress, leave=False):
            model.prepare(V, F, cache_dir=cache_dir)
        dist.barrier()
        return [model.prepare(V, F, cache_dir=cache_dir) for V, F in meshes]
    return [model.prepare(V, F, cache_dir=cache_dir)
            for V, F in tqdm(meshes, desc=desc, disable=not progress, leave=False)]


class _Bank:
    """Mesh contexts of the dataset's poses, prepared once, grouped by source.

    Registered shapes are keyed by their dataset index; targets carried onto a remeshed source
    (:attr:`TrainConfig.remeshed_sources`) get keys from ``len(ds.V)`` on. ``enc[key]`` lists the
    scan-like encodings of a target (:attr:`TrainConfig.augment_faces`)."""

    def __init__(self, model, ds, indices, progress: bool, cache_dir=None, tc: TrainConfig | None = None,
                 rank: int = 0, world: int = 1):
        self.model, self.ds = model, ds
        indices = [int(i) for i in dict.fromkeys(int(i) for i in indices)]
        source_of, ident = _sources_of(ds), _identity_of_source(ds)
        sources = list(dict.fromkeys(int(source_of[i]) for i in indices))
        keys = sources + [i for i in indices if i not in set(sources)]
        ctxs = _prepare_shared(model, [(ds.V[i], ds.F) for i in keys], cache_dir, rank, world, progress, "operators")
        self.ctx = dict(zip(keys, ctxs))
        self.groups = [
            _Group(f"identity {ident.get(s, s)}", ident.get(s, s), self.ctx[s],
                   np.array([i for i in indices if source_of[i] == s], np.int64), s)
            for s in sources]
        self.enc: dict = {}
        self._jac: dict = {}
        self._source_of_key = {int(k): g.source for g in self.groups for k in g.keys}
        if tc is not None and (tc.remeshed_sources or (tc.augment_faces and tc.augment_fraction > 0)):
            self._add_variants(tc, cache_dir, rank, world, progress)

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

    def _add_variants(self, tc: TrainConfig, cache_dir, rank: int, world: int, progress: bool):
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
        ctxs = _prepare_shared(self.model, meshes, cache_dir, rank, world, progress, "remeshed operators")
        new_groups: dict = {}
        for (kind, where, key), ctx in zip(plan, ctxs):
            if kind == "source":
                g, c = where
                new_groups[(g.name, c)] = _Group(f"{g.name} at {c} faces", g.identity, ctx, [])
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

    def jacobians(self, i: int) -> torch.Tensor:
        """(m, 3, 3) exact Jacobians of the map source -> target ``i`` (model dtype), computed once."""
        if i not in self._jac:
            S = self._source_of_key[i]
            J = S.solver.jacobians(self.ctx[i].V)
            self._jac[i] = torch.as_tensor(J, dtype=S.face_areas.dtype, device=S.verts.device)
        return self._jac[i]

    def batch(self, source, idx, with_jacobians: bool = False):
        ctxs = [self.ctx[int(i)] for i in idx]
        targets = torch.stack([c.verts for c in ctxs])
        normals = torch.stack([c.face_normals for c in ctxs])
        centroids = source.component_centroids(targets)
        J = torch.stack([self.jacobians(int(i)) for i in idx]) if with_jacobians else None
        return ctxs, targets, centroids, normals, J


def _scores(rms: np.ndarray, sq: np.ndarray) -> dict:
    return {"n": int(len(rms)), "rms_over_diag_mean": float(rms.mean()), "rms_over_diag_median": float(np.median(rms)),
            "rms_over_diag_max": float(rms.max()), "mse": float(sq.mean())}


@torch.no_grad()
def evaluate_reconstruction(model, data, indices, batch_size: int = 8, progress: bool = False,
                            cache_dir=None) -> dict:
    """Holistic reconstruction of ``data``'s poses ``indices`` from their codes.

    Each pose T is encoded, decoded from its own source (its identity's rest pose,
    ``data.source_of``; the dataset's source when it has one) with T's component means
    (translation given), and compared with T. Returns ``{"n", "rms_over_diag_mean",
    "rms_over_diag_median", "rms_over_diag_max", "mse"}`` (RMS vertex error over T's bounding-box
    diagonal; mse: the mean over vertices of the squared distance, raw units), and ``"per_identity"`` (identity number as a string ->
    the same scores) when the poses belong to several identities; an empty ``indices`` gives
    ``{"n": 0}``.
    """
    ds = _as_dataset(data)
    indices = [int(i) for i in indices]
    if not indices:
        return {"n": 0}
    was_training = model.training
    model.eval()
    bank = _Bank(model, ds, indices, progress, cache_dir)
    rms, sq, who = {}, {}, {}
    for grp in bank.groups:
        keys = [int(k) for k in grp.keys]
        for a in range(0, len(keys), batch_size):
            idx = keys[a:a + batch_size]
            ctxs, targets, centroids, _, _ = bank.batch(grp.source, idx)
            X, _ = model.reconstruct(grp.source, ctxs, centroids)
            diag = torch.tensor([c.bbox_diagonal for c in ctxs], dtype=X.dtype, device=X.device)
            r = (((X - targets) ** 2).sum(-1).mean(-1).sqrt() / diag).cpu().numpy()
            e = ((X - targets) ** 2).sum(-1).mean(-1).cpu().numpy()
            for k, i in enumerate(idx):
                rms[i], sq[i], who[i] = float(r[k]), float(e[k]), grp.identity
    model.train(was_training)
    out = _scores(np.array([rms[i] for i in indices]), np.array([sq[i] for i in indices]))
    identities = sorted(set(who.values()))
    if len(identities) > 1:
        out["per_identity"] = {str(k): _scores(np.array([rms[i] for i in indices if who[i] == k]),
                                               np.array([sq[i] for i in indices if who[i] == k]))
                               for k in identities}
    return out


# -------------------------------------------------------------------------------- training


def _held_out(ds, name: str) -> np.ndarray:
    """Split ``name`` without the sources (a rest pose decoded from itself is exact by construction)."""
    sources = set(_sources_of(ds).tolist())
    return np.array([i for i in _split(ds, name) if int(i) not in sources], np.int64)


def train(data, out=None, model_config=None, train_config: TrainConfig | None = None,
          resume=None, progress: bool = True, cache_dir=None, stop_after: int | None = None) -> TrainResult:
    """Train PaNDaS (or another :data:`~pandas_nb.checkpoint.MODEL_KINDS` model) on a dataset.

    Args:
        data: a dataset folder or :class:`pandas_nb.dataset.Dataset`. Targets come from ``train``,
            each decoded from its own source (``data.source_of``: its identity's rest pose), the
            validation from ``val``, the final held-out metrics from ``test`` and, when the dataset
            has one, ``test_identities`` (identities never trained on, each decoded from its own
            rest pose).
        out: checkpoint path, written at every validation and at the end (rank 0); ``None``: no file.
        model_config: architecture (default ``PaNDaSConfig.preset("cpu-fast")``); the config of
            another model kind trains that kind (:func:`pandas_nb.checkpoint.build_model`).
        train_config: optimisation and sampling (default :class:`TrainConfig`).
        resume: a checkpoint to continue from (same data and model config, else ``ValueError``);
            training continues up to ``train_config.steps``. A checkpoint without optimiser state
            (the shipped ones) continues with a fresh AdamW (``metrics["resumed_fresh_optimizer"]``).
        progress: tqdm bars (rank 0 only).
        cache_dir: operator cache folder (see :func:`pandas_nb.operators.diffusion_operators`).
        stop_after: stop after this many steps (of the ``train_config.steps`` schedule) and save, as
            an interrupted run would; ``resume`` then continues exactly (training in chunks).
    Returns:
        :class:`TrainResult`. Raises ``FloatingPointError`` naming the step if the loss is not finite.
    """
    from tqdm.auto import tqdm


    ds = _as_dataset(data)
    tc = train_config or TrainConfig()
    rank, world = _dist()
    device = torch.device(tc.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("train: device 'cuda' requested but torch sees no CUDA device")
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", rank)) % torch.cuda.device_count())
    train_idx, val_idx, test_idx = _split(ds, "train"), _held_out(ds, "val"), _held_out(ds, "test")
    unseen_idx = _held_out(ds, "test_identities")
    if len(train_idx) == 0:
        raise ValueError("train: the dataset has an empty 'train' split")

    start, opt_state = 0, None
    curves = {"step": [], "loss": [], "mse": [], "normal": [], "jacobian": [], "lr": [], "val_step": [],
              "val_rms_over_diag": []}
    fresh_optimizer = False
    if resume is not None:
        ck = read_checkpoint(resume)
        fp = ck["data"].get("fingerprint")
        if fp != ds.fingerprint:
            raise ValueError(f"resume: {ck['path']} was trained on data {fp}, this dataset is {ds.fingerprint}")
        given = model_config
        if given is not None and tc.normalize_scale:  # the stored config has the data's scale filled in
            given = dataclasses.replace(given, coord_scale=ck["model_config"].arch.coord_scale)
        if given is not None and given != ck["model_config"]:
            raise ValueError(f"resume: model config differs from the checkpoint's ({ck['model_config']})")
        cfg = ck["model_config"]
        torch.manual_seed(tc.seed)
        model = model_from_checkpoint(ck)
        start, curves, opt_state = int(ck["step"]), ck["curves"], ck.get("optimizer") or None
        fresh_optimizer = opt_state is None and start > 0
    else:
        cfg = PaNDaSConfig.preset("cpu-fast") if model_config is None else model_config
        if tc.normalize_scale:
            cfg = dataclasses.replace(cfg, coord_scale=float(bounding_box_diagonal(ds.V[ds.source_index])))
        torch.manual_seed(tc.seed)
        model = build_model(cfg, config_kind(cfg))
    if tc.augment_faces and tc.augment_fraction > 0 and not model.has_global_code:
        raise ValueError(f"train: scan-like target encodings (augment_faces) need a model with a global code "
                         f"(has_global_code); {type(model).__name__} has none")
    model.to(device).train()
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    if opt_state:
        opt.load_state_dict(opt_state)
    if fresh_optimizer and rank == 0 and progress:
        tqdm.write(f"resume: {ck['path']} holds no optimizer state (a shipped checkpoint); AdamW starts afresh")

    # operators: with a disk cache, the ranks share the work (see _prepare_shared)
    bank = _Bank(model, ds, train_idx, progress and rank == 0, cache_dir, tc, rank, world)

    loss_module: nn.Module = _ReconstructionLoss(model)
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        loss_module = DDP(loss_module, device_ids=[device.index] if device.type == "cuda" else None)

    data_info = {"fingerprint": ds.fingerprint, "path": str(getattr(ds, "path", "")), "family": getattr(ds, "family", None),
                 "n_shapes": int(len(ds.V)), "source_index": int(ds.source_index),
                 "n_sources": int(len(set(_sources_of(ds)[train_idx].tolist()))),
                 "n_train": int(len(train_idx)), "n_val": int(len(val_idx)), "n_test": int(len(test_idx)),
                 "n_test_identities": int(len(unseen_idx)), "training_groups": [g.name for g in bank.groups]}
    metrics: dict = {}
    if fresh_optimizer:
        metrics["resumed_fresh_optimizer"] = True
    t0 = time.perf_counter()
    val_rms = float("nan")
    identity = {int(i): _identity_of_source(ds).get(int(s), int(s)) for i, s in enumerate(_sources_of(ds))}
    val_pick = _spread(val_idx, identity, tc.max_val_shapes)

    def validate(step, save=True):
        nonlocal val_rms
        if rank == 0 and len(val_pick):
            m = evaluate_reconstruction(model, ds, val_pick, tc.batch_size, cache_dir=cache_dir)
            val_rms = m["rms_over_diag_mean"]
            if not curves["val_step"] or curves["val_step"][-1] != step:
                curves["val_step"].append(step)
                curves["val_rms_over_diag"].append(val_rms)
            metrics["val"] = m
        if save and rank == 0 and out is not None:
            metrics["train_seconds"] = metrics.get("train_seconds_before", 0.0) + time.perf_counter() - t0
            save_checkpoint(out, model, tc, data_info, metrics, curves, opt, step)

    if resume is not None:
        metrics.update(ck["metrics"])
        metrics["train_seconds_before"] = metrics.get("train_seconds", 0.0)
    elif rank == 0:
        validate(0, save=False)  # the untrained model: the bar shows a number from the first step
    end = tc.steps if stop_after is None else min(tc.steps, int(stop_after))
    steps = range(start, end)
    # with a time budget the number of steps is not known: an iterator makes tqdm show count and rate
    bar = tqdm(iter(steps) if tc.time_budget > 0 else steps, desc="train", disable=not (progress and rank == 0),
               initial=start, total=None if tc.time_budget > 0 else tc.steps)
    budget_used = 0.0  # fraction of tc.time_budget spent, as rank 0 measured it (all ranks agree)
    augment = tc.augment_fraction if tc.augment_faces else 0.0
    t_loop = time.perf_counter()
    for step in bar:
        if tc.time_budget > 0 and budget_used >= 1.0:
            end = step
            break
        lr = tc.lr_at(step, budget_used if tc.time_budget > 0 else None)
        for group in opt.param_groups:
            group["lr"] = lr
        grp, pick, enc = bank.draw(_step_generator(tc.seed, rank, step), tc.batch_size, augment)
        ctxs, targets, centroids, normals, J_target = bank.batch(grp.source, pick, with_jacobians=cfg.loss.lambda_j > 0)
        codes = None if enc is None else [c if e is None else e for c, e in zip(ctxs, enc)]
        loss, parts = loss_module(grp.source, ctxs, targets, centroids, normals, J_target, codes)
        used = (time.perf_counter() - t_loop) / tc.time_budget if tc.time_budget > 0 and rank == 0 else 0.0
        logged = torch.stack([loss.detach().to(torch.float64), parts["mse"].to(torch.float64),
                              parts["normal"].to(torch.float64), parts["jacobian"].to(torch.float64),
                              torch.tensor(used * world, dtype=torch.float64, device=loss.device)])
        if world > 1:
            dist.all_reduce(logged)
        logged /= world
        budget_used = float(logged[4])
        logged = logged[:4]
        if not bool(torch.isfinite(logged).all()):
            raise FloatingPointError(
                f"training stopped: the loss is not finite (NaN or inf) at step {step} "
                f"(lr {lr:.3g}); lower the learning rate or check the data")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if tc.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
        opt.step()
        lv, mv, nv, jv = (float(x) for x in logged)
        curves["step"].append(step)
        curves["loss"].append(lv)
        curves["mse"].append(mv)
        curves["normal"].append(nv)
        curves.setdefault("jacobian", []).append(jv)
        curves["lr"].append(lr)
        if rank == 0:
            bar.set_postfix(loss=f"{lv:.3g}", val=f"{val_rms:.4f}" if len(val_pick) else "none")
        if (step + 1) % tc.val_every == 0 and step + 1 < end:
            validate(step + 1)
    bar.close()
    metrics["steps"] = end
    metrics["world_size"] = world
    if world > 1:  # DDP keeps replicas equal; check it (cheap) and record the largest difference
        flat = torch.cat([p.detach().reshape(-1).to(torch.float64) for p in model.parameters()])
        gathered = [torch.empty_like(flat) for _ in range(world)]
        dist.all_gather(gathered, flat)
        metrics["replica_max_abs_diff"] = max(float((g - gathered[0]).abs().max()) for g in gathered)
    metrics["train_seconds"] = metrics.pop("train_seconds_before", 0.0) + time.perf_counter() - t0
    if rank == 0 and len(test_idx):
        metrics["test"] = evaluate_reconstruction(model, ds, test_idx, tc.batch_size, cache_dir=cache_dir)
    if rank == 0 and len(unseen_idx):
        metrics["test_identities"] = m = evaluate_reconstruction(model, ds, unseen_idx, tc.batch_size, cache_dir=cache_dir)
        if "test" in metrics:
            metrics["test_identities_over_test"] = m["rms_over_diag_mean"] / metrics["test"]["rms_over_diag_mean"]
    if rank == 0 and len(val_pick):
        validate(end, save=False)
    saved = None
    if rank == 0 and out is not None:
        saved = save_checkpoint(out, model, tc, data_info, metrics, curves, opt, end)
    if world > 1:
        dist.barrier()  # every rank leaves together, after rank 0's evaluation and save
    model.eval()
    return TrainResult(model, metrics, curves, saved)


# ------------------------------------------------------------------------------------- CLI


_EPILOG = """\
mesh folders: --data may be a folder of .obj/.ply/.off files with one connectivity. The source is
the first file in name order, or --source-name FILE. Several sources (identities) are named by a
manifest sources.json in the folder:
  {"sources": {"alice_rest.obj": ["alice_*.obj"], "bob_rest.obj": ["bob_*.obj"]},
   "held_out": ["bob_rest.obj"]}
(each source file with the files or fnmatch patterns of its poses; every mesh belongs to exactly one
source; held_out sources, optional, are only tested on: split test_identities). Per source,
--val-fraction and --test-fraction of the meshes (at least one each from 5 meshes on) are held out,
drawn with --split-seed. Every mesh is validated; --clean first drops the faces that are degenerate in
any mesh, and then unused vertices, from all meshes alike.

several sources: each step draws one source (with probability proportional to its training targets)
and targets of that source; validation and the final test report the error per identity, and the
held-out identities (test_identities) are each decoded from their own rest pose.

resume: a checkpoint without optimizer state (the shipped ones) resumes with a fresh AdamW.
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m pandas_nb train",
        description="Train PaNDaS on a dataset folder and write a checkpoint. Runs unchanged under "
                    "`torchrun --nproc_per_node N` (DistributedDataParallel, gloo on CPU, nccl on CUDA).",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="dataset folder (dataset.json + shapes.npz), or a folder of meshes")
    p.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    p.add_argument("--steps", type=int, default=None, help="optimiser steps (default 2000; 20 with PANDAS_NB_FAST=1; "
                                                              "with --time-budget: a cap, default none)")
    p.add_argument("--time-budget", type=float, default=0.0,
                   help="seconds of training loop; stop when spent, cosine schedule over the budget")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="architecture (default cpu-fast; tiny with PANDAS_NB_FAST=1)")
    p.add_argument("--aggregator", choices=("spectral", "mean", "max"), default=None, help="global code aggregator")
    p.add_argument("--lambda-n", type=float, default=None, help="weight of the normal term")
    p.add_argument("--lambda-j", type=float, default=None, help="weight of the tangent Jacobian term (0: paper's loss)")
    p.add_argument("--batch-size", type=int, default=None, help="targets per step and process (default 4)")
    p.add_argument("--lr", type=float, default=None, help="peak learning rate (default 2e-3)")
    p.add_argument("--val-every", type=int, default=None, help="validation/checkpoint period in steps")
    p.add_argument("--resume", default=None, help="continue from this checkpoint (same data and model)")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads for this process (0: torch's default)")
    p.add_argument("--cache-dir", default=None, help="operator cache folder (default: pandas_nb's cache)")
    p.add_argument("--metrics-json", default=None, help="also write the final metrics to this JSON file")
    p.add_argument("--coord-scale", type=float, default=None,
                   help="length unit of the network inputs and of the loss (default: the source's bounding-box "
                        "diagonal)")
    p.add_argument("--encode-faces", type=int, default=None,
                   help="train at a coarse resolution of at most this many faces and apply the model on the full "
                        "mesh (default: pandas_nb.coarse's rule, 2000 faces for a source above 6000; 0: full "
                        "resolution)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    f = p.add_argument_group("mesh folders")
    f.add_argument("--val-fraction", type=float, default=None, help="share of each source's meshes for validation (default 0.1)")
    f.add_argument("--test-fraction", type=float, default=None, help="share of each source's meshes held out for the "
                                                                       "final test (default 0.1)")
    f.add_argument("--split-seed", type=int, default=None, help="seed of the val/test draw (default 0)")
    f.add_argument("--source-name", default=None, help="file name of the source mesh (default: the first in name order)")
    f.add_argument("--clean", action="store_true", help="drop degenerate faces and unused vertices from every mesh alike")
    g = p.add_argument_group("other triangulations (datasets with remeshed/ variants, e.g. data_synth --remeshed-faces)")
    g.add_argument("--remeshed-sources", type=int, nargs="+", default=None, metavar="C",
                   help="also train from every identity's rest pose carried onto the C-face variant")
    g.add_argument("--remeshed-poses", type=int, default=None, metavar="P",
                   help="training poses per identity carried onto each remeshed source (default 64)")
    g.add_argument("--augment-faces", type=int, nargs="+", default=None, metavar="C",
                   help="encode targets on scan-like versions (C-face variant, holes, noise); loss on the registered pose")
    g.add_argument("--augment-poses", type=int, default=None, metavar="P",
                   help="training poses per identity with scan-like versions (default 64)")
    g.add_argument("--augment-fraction", type=float, default=None,
                   help="probability that a target with scan-like versions is encoded on one (default 0.5)")
    g.add_argument("--augment-noise", type=float, default=None, help="noise std of the versions, share of the diagonal "
                                                                       "(default 0.002)")
    g.add_argument("--augment-holes", type=int, default=None, help="holes per version (default 2)")
    return p


def cli_main(argv: list[str]) -> int:
    """The ``train`` subcommand: parse ``argv`` (without the subcommand name), train, report."""
    from .dataset import load_dataset

    args = _parser().parse_args(argv)
    fast = os.environ.get("PANDAS_NB_FAST", "") not in ("", "0")
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    preset = args.preset or ("tiny" if fast else "cpu-fast")
    overrides = {}
    if args.aggregator:
        overrides["aggregator"] = args.aggregator
    if args.lambda_n is not None:
        overrides["lambda_n"] = args.lambda_n
    if args.lambda_j is not None:
        overrides["lambda_j"] = args.lambda_j
    if args.coord_scale is not None:
        overrides["coord_scale"] = args.coord_scale
    tdict = {"device": args.device, "seed": args.seed}
    if args.coord_scale is not None:
        tdict["normalize_scale"] = False
    default_steps = 10**9 if args.time_budget > 0 else (20 if fast else TrainConfig.steps)
    tdict["steps"] = args.steps if args.steps is not None else default_steps
    tdict["time_budget"] = args.time_budget
    for name in ("batch_size", "lr", "val_every", "remeshed_sources", "remeshed_poses", "augment_faces",
                 "augment_poses", "augment_fraction", "augment_noise", "augment_holes"):
        if getattr(args, name) is not None:
            tdict[name] = getattr(args, name)
    try:
        cfg = PaNDaSConfig.preset(preset, **overrides)
        tc = TrainConfig(**tdict)
        ds = load_dataset(args.data, val_fraction=args.val_fraction, test_fraction=args.test_fraction,
                          split_seed=args.split_seed, source_name=args.source_name, clean=args.clean)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    world = int(os.environ.get("WORLD_SIZE", "1"))
    started_group = False
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if args.device == "cuda" else "gloo"
        if args.device == "cuda":
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        dist.init_process_group(backend=backend)
        started_group = True
    try:
        from .coarse import train_coarse

        result = train_coarse(ds, args.out, None if args.resume else cfg, tc, encode_faces=args.encode_faces,
                              resume=args.resume, progress=not args.quiet, cache_dir=args.cache_dir)
    except FloatingPointError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if started_group:
            dist.destroy_process_group()
    rank = _dist()[0] if not started_group else int(os.environ.get("RANK", "0"))
    if rank == 0:
        print(report(result.metrics, args.out))
        if args.metrics_json:
            Path(args.metrics_json).write_text(json.dumps(result.metrics, indent=2))
    return 0


def report(metrics: dict, out=None) -> str:
    """The end of the training log: steps and time, then the held-out errors (RMS/diag, translation
    given) of the test split, of the held-out identities, or of the validation split when there is
    no test split, each with its count and, for several identities, the spread over them."""
    m = metrics
    lines = [f"trained {m['steps']} steps in {m['train_seconds']:.1f} s"
             + (f" ({m['steps'] / max(m['train_seconds'], 1e-9):.2f} steps/s)" if m["steps"] else "")
             + (f"; checkpoint {out}" if out is not None else "")]
    shown = [k for k in ("test", "test_identities") if m.get(k, {}).get("n")] or (
        ["val"] if m.get("val", {}).get("n") else [])
    names = {"test": "test", "test_identities": "held-out identities", "val": "validation (no test split)"}
    for k in shown:
        s = m[k]
        line = f"held-out error, {names[k]}: RMS/diag mean {s['rms_over_diag_mean']:.4%} (n={s['n']})"
        per = s.get("per_identity")
        if per:
            vals = [v["rms_over_diag_mean"] for v in per.values()]
            line += f", per identity {min(vals):.4%} .. {max(vals):.4%} over {len(vals)}"
        lines.append(line)
    full = m.get("full_resolution", {})
    if full.get("test"):
        lines.append(f"the same test poses decoded on the full mesh ({full['fine_faces']} faces; trained on "
                     f"{full['coarse_faces']}): RMS/diag mean {full['test']['full']['rms_over_diag_mean']:.4%}")
    if not shown:
        lines.append("no held-out shapes: give the dataset a val or test split (mesh folders: --val-fraction)")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m pandas_nb.train ... (torchrun -m pandas_nb.train ...)
    raise SystemExit(cli_main(sys.argv[1:]))
