r"""Training PaNDaS: the loop and its parts, the ``train`` CLI.

One step draws one source and ``batch_size`` targets of it from the train split (all share the
source's connectivity, so they share its Poisson factorisation and local features ``u``),
reconstructs every target from its code and minimises :func:`pandas_nb.losses.pandas_loss`.
A dataset with several sources (identities, ``Dataset.source_of``) has one group of targets per
source, each with its own :class:`~pandas_nb.nn.context.SourceContext`; a step picks a group with
probability proportional to its number of training targets (:mod:`pandas_nb.sampler`). Optional
groups and encodings on other triangulations come from the dataset's ``remeshed/`` variants
(:mod:`pandas_nb.augment`, :attr:`TrainConfig.remeshed_sources` and :attr:`TrainConfig.augment_faces`).
The Poisson solve gets each target's component means, so translation is given, not learned
(:mod:`pandas_nb.losses`). Operators of every mesh are precomputed once (and cached on disk by
:mod:`pandas_nb.operators`; under DDP the ranks share that work).

A model whose ``config.resolution.encode_faces`` is below the source's face count trains on the dataset
carried to that coarse resolution (:func:`pandas_nb.coarse.at_encoder_resolution`, the first step
of :func:`train`) and is applied on the full mesh; its metrics add ``"full_resolution"``, the test
poses decoded on the full mesh (:func:`pandas_nb.evaluate.evaluate_full_resolution`).

The parts of :func:`train`, each usable alone: :func:`start_run` (a fresh model or the state of a
checkpoint), :func:`train_step` (one optimiser step, returns its :class:`StepLog`),
:func:`log_step` (the curves), :func:`validate` (the validation scores,
:func:`pandas_nb.evaluate.evaluate_reconstruction`), :func:`schedule_step` (the ``"plateau"``
schedule after a validation: drop the learning rate, keep the best weights, stop) and
:func:`save_run`.

Validation and the final metrics decode every pose from its own source and report the error per
identity (``"per_identity"``); ``metrics["test_identities"]`` scores the identities that the
dataset holds out (split ``test_identities``), each decoded from its own rest pose, which the model
never saw. The rest poses themselves are left out of every score (a source decodes to itself).

Reproducibility: the weights are initialised from ``seed``; the source and targets of step ``t``
on rank ``r`` are drawn from a generator seeded by ``(seed, r, t)``, so a resumed run draws what
an uninterrupted one would have, and the same seed and data give the same weights on CPU. A
single-source dataset draws exactly what it drew before several sources existed.

Distributed (:mod:`pandas_nb.distributed`): run the same command under ``torchrun
--nproc_per_node N``; each process draws its own targets, gradients are averaged by
``DistributedDataParallel`` (gloo on CPU, nccl on CUDA), and rank 0 validates, shows progress and
writes checkpoints; at the end the replicas are compared (``metrics["replica_max_abs_diff"]``, 0
when DDP kept them equal).

Threads: on a CPU shared with other work, two OpenMP threads per process can be several times
slower than one (threads spin-wait for each other); use ``--threads 1`` and, for two cores,
``torchrun --nproc_per_node 2``.

Checkpoints are written and read by :mod:`pandas_nb.checkpoint`; the configurations live in
:mod:`pandas_nb.config`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from . import distributed
from .checkpoint import (build_model, config_kind, model_from_checkpoint,
                         read_checkpoint, save_checkpoint)
from .coarse import at_encoder_resolution, encoder_resolution
from .config import PRESETS, PaNDaSConfig, Plateau, TrainConfig
from .evaluate import sheets
from .losses import pandas_loss
from .mesh import bounding_box_diagonal, same_connectivity
from .nn.model import PaNDaS
from .sampler import ContextBank, identity_of_source, spread, step_generator

__all__ = [
    "TrainResult",
    "Run",
    "StepLog",
    "start_run",
    "train_step",
    "log_step",
    "validate",
    "schedule_step",
    "save_run",
    "train",
    "cli_main",
    "report",
]


@dataclass
class TrainResult:
    """What :func:`train` returns: the model (eval mode), metrics, loss curves, where it was saved."""

    model: PaNDaS
    metrics: dict
    curves: dict
    checkpoint: Path | None


def _fresh_curves() -> dict:
    return {"step": [], "loss": [], "mse": [], "normal": [], "jacobian": [], "lr": [], "val_step": [],
            "val_rms_over_diag": [], "val_seconds": []}


@dataclass
class Run:
    """A training run between its parts: the model and its optimiser, the step it starts from, the
    curves and metrics so far, the training seconds of earlier sessions (a resumed run) and the
    clocks of this one.

    Attributes:
        model: the model (train mode); optimizer: its AdamW.
        start: the first step of this session; fresh_optimizer: a resumed checkpoint held no
            optimiser state.
        curves: ``step``, ``loss``, ``mse``, ``normal``, ``jacobian``, ``lr`` per step and
            ``val_step``, ``val_rms_over_diag`` per validation; metrics: what the checkpoint stores.
        seconds_before: training seconds of earlier sessions; t0: when this session's clock
            started; loop_start: when its step loop started (the time budget's clock).
        val_rms: the last validation's RMS/diag mean (NaN before the first).
        plateau: the state of the ``"plateau"`` schedule (:class:`~pandas_nb.config.Plateau`), or
            None; best_state: the weights of its best validation so far (rank 0).
    """

    model: nn.Module
    optimizer: torch.optim.Optimizer
    start: int = 0
    fresh_optimizer: bool = False
    curves: dict = field(default_factory=_fresh_curves)
    metrics: dict = field(default_factory=dict)
    seconds_before: float = 0.0
    t0: float = field(default_factory=time.perf_counter)
    loop_start: float = field(default_factory=time.perf_counter)
    val_rms: float = float("nan")
    plateau: Plateau | None = None
    best_state: dict | None = None

    def seconds(self) -> float:
        """Training seconds so far, earlier sessions included."""
        return self.seconds_before + time.perf_counter() - self.t0


@dataclass
class StepLog:
    """What one step measured (averaged over the processes): the loss and its parts, the learning
    rate, and the fraction of the time budget spent (0 without one)."""

    loss: float
    mse: float
    normal: float
    jacobian: float
    lr: float
    budget_used: float


# ---------------------------------------------------------------------------------- helpers


def _as_dataset(data):
    if isinstance(data, (str, os.PathLike)):
        from .dataset import load_dataset

        return load_dataset(data)
    for attr in ("V", "F", "source_index", "split", "fingerprint"):
        if not hasattr(data, attr):
            raise ValueError(f"train: data must be a dataset folder or a Dataset (missing attribute {attr!r})")
    return data


def _split(ds, name: str) -> np.ndarray:
    try:
        idx = np.asarray(ds.split(name), dtype=np.int64)
    except (KeyError, ValueError):
        return np.zeros(0, dtype=np.int64)
    return idx


def _held_out(ds, name: str) -> np.ndarray:
    """Split ``name`` without the sources (a rest pose decoded from itself is exact by construction)."""
    sources = set(np.asarray(ds.source_of, np.int64).tolist())
    return np.array([i for i in _split(ds, name) if int(i) not in sources], np.int64)


def _codes_of(model, ctxs) -> torch.Tensor:
    """(B, r) ``z(T)`` of meshes of any connectivities: one batched encoder pass per connectivity."""
    groups: list[list[int]] = []
    for b, c in enumerate(ctxs):
        for g in groups:
            ref = ctxs[g[0]]
            if same_connectivity(ref.F, c.F, len(ref.V), len(c.V)):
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
    """``forward(ctx_S, ctx_Ts, targets (B,n,3), centroids (B,C,3), normals (B,m,3), J_target, ctx_codes,
    vertex_weights) -> (loss, parts)``.

    ``ctx_codes`` (optional): the meshes to encode instead of ``ctx_Ts`` (e.g. scan-like versions
    of the targets, of another connectivity); the loss stays on ``targets``. A module so that
    DistributedDataParallel can wrap it (its forward is what DDP hooks)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, ctx_S, ctx_Ts, targets, centroids, normals, J_target=None, ctx_codes=None, vertex_weights=None):
        if ctx_codes is None:
            X, J = self.model.reconstruct(ctx_S, ctx_Ts, centroids)
        else:
            codes = _codes_of(self.model, [ctx_S, *ctx_codes])
            X, J = self.model.decode_batch(ctx_S, codes[1:] - codes[:1], self.model.local_features(ctx_S), centroids,
                                           nonfinite="nan")
        cfg = self.model.config
        return pandas_loss(X, targets, J, ctx_S.edges, normals, cfg.loss.lambda_n, cfg.arch.coord_scale,
                           cfg.loss.lambda_j, J_target, ctx_S.face_normals, vertex_weights)


# -------------------------------------------------------------------------------- the parts


def _model_config(ds, model_config, tc: TrainConfig, checkpoint):
    """The architecture to train: the checkpoint's when resuming (a ``model_config`` given too must
    match it), else ``model_config`` (default ``PaNDaSConfig.preset("cpu-fast")``)."""
    if checkpoint is None:
        return PaNDaSConfig.preset("cpu-fast") if model_config is None else model_config
    fp = checkpoint["data"].get("fingerprint")
    if fp != ds.fingerprint:
        raise ValueError(f"resume: {checkpoint['path']} was trained on data {fp}, this dataset is {ds.fingerprint}")
    given = model_config
    if given is not None and tc.normalize_scale:  # the stored config has the data's scale filled in
        given = dataclasses.replace(given, coord_scale=checkpoint["model_config"].arch.coord_scale)
    if given is not None and given != checkpoint["model_config"]:
        raise ValueError(f"resume: model config differs from the checkpoint's ({checkpoint['model_config']})")
    return checkpoint["model_config"]


def start_run(ds, model_config, train_config: TrainConfig, checkpoint: dict | None = None,
              device: torch.device | None = None) -> Run:
    """Start a run, or resume one: the model, its optimiser and what the run has recorded so far.

    Args:
        ds: the dataset the run trains on (at the model's training resolution).
        model_config: the architecture of a fresh run (its ``coord_scale`` is set to the diagonal of
            ``ds``'s source when ``train_config.normalize_scale``); ignored when resuming.
        train_config: :class:`TrainConfig` (``seed``: the weights' initialisation; ``lr`` and
            ``weight_decay``: the optimiser).
        checkpoint: a :func:`~pandas_nb.checkpoint.read_checkpoint` dict to resume from: its
            weights, step, curves, metrics and optimiser state (a fresh AdamW when it has none,
            ``metrics["resumed_fresh_optimizer"]``).
        device: where the model goes (default CPU).

    Raises:
        ValueError: scan-like encodings asked for a model without a global code.
    """
    tc = train_config
    torch.manual_seed(tc.seed)
    if checkpoint is None:
        cfg = model_config
        if tc.normalize_scale:
            cfg = dataclasses.replace(cfg, coord_scale=float(bounding_box_diagonal(ds.V[ds.source_index])))
        model = build_model(cfg, config_kind(cfg))
        start, curves, opt_state, metrics, before = 0, _fresh_curves(), None, {}, 0.0
    else:
        model = model_from_checkpoint(checkpoint)
        start, curves, opt_state = int(checkpoint["step"]), checkpoint["curves"], checkpoint.get("optimizer") or None
        metrics = {"resumed_fresh_optimizer": True} if opt_state is None and start > 0 else {}
        metrics.update(checkpoint["metrics"])
        before = metrics.get("train_seconds", 0.0)
    if tc.augment_faces and tc.augment_fraction > 0 and not model.has_global_code:
        raise ValueError(f"train: scan-like target encodings (augment_faces) need a model with a global code "
                         f"(has_global_code); {type(model).__name__} has none")
    model.to(torch.device("cpu") if device is None else device).train()
    if tc.compile:
        model.compile_for_training()
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    if opt_state:
        opt.load_state_dict(opt_state)
    plateau = Plateau.from_dict(metrics.get("schedule")) if tc.schedule == "plateau" else None
    return Run(model, opt, start, checkpoint is not None and opt_state is None and start > 0, curves, metrics, before,
               plateau=plateau)


def train_step(run: Run, bank: ContextBank, loss_module: nn.Module, train_config: TrainConfig, step: int,
               budget_used: float = 0.0) -> StepLog:
    """One optimiser step of ``run``: the learning rate of ``step`` (and of the time budget spent),
    the source and targets drawn by :func:`pandas_nb.sampler.step_generator` from ``bank``, the
    loss of ``loss_module`` (``_ReconstructionLoss``, possibly under DDP), the gradient step.

    Returns:
        :class:`StepLog`, averaged over the processes.

    Raises:
        FloatingPointError: the loss is not finite (nothing is updated).
    """
    tc = train_config
    rank, world = distributed.rank_and_world()
    lr = tc.lr_at(step, budget_used if tc.time_budget > 0 else None, run.plateau.scale if run.plateau else 1.0)
    for group in run.optimizer.param_groups:
        group["lr"] = lr
    augment = tc.augment_fraction if tc.augment_faces else 0.0
    grp, pick, enc = bank.draw(step_generator(tc.seed, rank, step), tc.batch_size, augment)
    ctxs, targets, centroids, normals, J_target = bank.batch(grp.source, pick,
                                                             with_jacobians=run.model.config.loss.lambda_j > 0)
    codes = None if enc is None else [c if e is None else e for c, e in zip(ctxs, enc)]
    lc = run.model.config.loss
    weights = bank.motion_weights(grp, lc.motion_floor) if lc.vertex_weighting == "motion" else None
    loss, parts = loss_module(grp.source, ctxs, targets, centroids, normals, J_target, codes, weights)
    used = (time.perf_counter() - run.loop_start) / tc.time_budget if tc.time_budget > 0 and rank == 0 else 0.0
    logged = distributed.all_mean(torch.stack([
        loss.detach().to(torch.float64), parts["mse"].to(torch.float64), parts["normal"].to(torch.float64),
        parts["jacobian"].to(torch.float64), torch.tensor(used * world, dtype=torch.float64, device=loss.device)]))
    if not bool(torch.isfinite(logged[:4]).all()):
        raise FloatingPointError(
            f"training stopped: the loss is not finite (NaN or inf) at step {step} "
            f"(lr {lr:.3g}); lower the learning rate or check the data")
    run.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if tc.grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(run.model.parameters(), tc.grad_clip)
    run.optimizer.step()
    lv, mv, nv, jv = (float(x) for x in logged[:4])
    return StepLog(lv, mv, nv, jv, lr, float(logged[4]))


def log_step(run: Run, step: int, log: StepLog, bar=None) -> None:
    """Append step ``step``'s numbers to ``run.curves``; show the loss and the last validation on a
    tqdm ``bar`` when given."""
    c = run.curves
    c["step"].append(step)
    c["loss"].append(log.loss)
    c["mse"].append(log.mse)
    c["normal"].append(log.normal)
    c.setdefault("jacobian", []).append(log.jacobian)
    c["lr"].append(log.lr)
    if bar is not None:
        bar.set_postfix(loss=f"{log.loss:.3g}", val="none" if np.isnan(run.val_rms) else f"{run.val_rms:.4f}")


def validate(run: Run, ds, indices, step: int, batch_size: int = 8, cache_dir=None) -> dict:
    """Score ``run``'s model on the poses ``indices`` of ``ds``
    (:func:`pandas_nb.evaluate.evaluate_reconstruction`) at ``step``: stored as ``metrics["val"]``,
    a point of the ``val_rms_over_diag`` curve (once per step) and ``run.val_rms``."""
    m = sheets.evaluate_reconstruction(run.model, ds, indices, batch_size, cache_dir=cache_dir)
    run.val_rms = m["rms_over_diag_mean"]
    if not run.curves["val_step"] or run.curves["val_step"][-1] != step:
        run.curves["val_step"].append(step)
        run.curves["val_rms_over_diag"].append(run.val_rms)
        run.curves.setdefault("val_seconds", []).append(round(run.seconds(), 2))
    run.metrics["val"] = m
    return m


def schedule_step(run: Run, step: int, train_config: TrainConfig) -> bool:
    """The ``"plateau"`` schedule after the validation of ``step`` (rank 0 decides from
    ``run.val_rms``, every process gets the decision): a new best keeps a copy of the weights
    (``run.best_state``), a plateau drops the learning rate or ends the run. Returns whether to
    stop; ``False`` with the cosine schedule."""
    if run.plateau is None:
        return False
    if distributed.rank_and_world()[0] == 0:
        if run.plateau.update(run.val_rms, step, train_config) == "best":
            run.best_state = {k: v.detach().clone() for k, v in run.model.state_dict().items()}
        run.metrics["schedule"] = run.plateau.to_dict()
    state = distributed.from_rank0(torch.tensor([run.plateau.scale, float(run.plateau.stopped)], dtype=torch.float64))
    run.plateau.scale, run.plateau.stopped = float(state[0]), bool(state[1])
    return run.plateau.stopped


def save_run(run: Run, out, train_config: TrainConfig, data_info: dict, step: int) -> Path:
    """Write ``run`` at ``step`` to the checkpoint ``out`` (weights, settings, data, metrics,
    curves, optimiser state)."""
    return save_checkpoint(out, run.model, train_config, data_info, run.metrics, run.curves, run.optimizer, step)


def _data_info(ds, bank: ContextBank, train_idx, val_idx, test_idx, unseen_idx) -> dict:
    return {"fingerprint": ds.fingerprint, "path": str(getattr(ds, "path", "")), "family": getattr(ds, "family", None),
            "n_shapes": int(len(ds.V)), "source_index": int(ds.source_index),
            "n_sources": int(len(set(np.asarray(ds.source_of, np.int64)[train_idx].tolist()))),
            "n_train": int(len(train_idx)), "n_val": int(len(val_idx)), "n_test": int(len(test_idx)),
            "n_test_identities": int(len(unseen_idx)), "training_groups": [g.name for g in bank.groups]}


# -------------------------------------------------------------------------------- training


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
            another model kind trains that kind (:func:`pandas_nb.checkpoint.build_model`). A
            PaNDaS config with ``encode_faces`` below the source's face count trains at that coarse
            resolution (:func:`pandas_nb.coarse.at_encoder_resolution`; one not below it trains at
            full resolution and is saved with ``encode_faces = 0``); the metrics then add
            ``"full_resolution"``: the coarse mesh's size, the decimation and
            :func:`~pandas_nb.evaluate.evaluate_full_resolution` of the test split (rank 0).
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

    fine = _as_dataset(data)
    tc = train_config or TrainConfig()
    rank, world = distributed.rank_and_world()
    device = distributed.device_for_rank(tc.device)
    ck = read_checkpoint(resume) if resume is not None else None
    ds, cfg, coarse = at_encoder_resolution(fine, _model_config(fine, model_config, tc, ck))
    train_idx, val_idx, test_idx = _split(ds, "train"), _held_out(ds, "val"), _held_out(ds, "test")
    unseen_idx = _held_out(ds, "test_identities")
    if len(train_idx) == 0:
        raise ValueError("train: the dataset has an empty 'train' split")

    run = start_run(ds, cfg, tc, ck, device)
    if run.fresh_optimizer and rank == 0 and progress:
        tqdm.write(f"resume: {ck['path']} holds no optimizer state (a shipped checkpoint); AdamW starts afresh")
    # operators: with a disk cache, the ranks share the work (see pandas_nb.sampler.prepare_shared)
    bank = ContextBank(run.model, ds, train_idx, progress and rank == 0, cache_dir, tc, shared=True)
    loss_module = distributed.wrap(_ReconstructionLoss(run.model), device)
    data_info = _data_info(ds, bank, train_idx, val_idx, test_idx, unseen_idx)
    run.t0 = time.perf_counter()
    identity = {int(i): identity_of_source(ds).get(int(s), int(s)) for i, s in enumerate(ds.source_of)}
    val_pick = spread(val_idx, identity, tc.max_val_shapes)

    if tc.schedule == "plateau" and not len(val_pick):
        raise ValueError("train: the plateau schedule needs validation shapes (the dataset's 'val' split is empty)")
    if ck is None and rank == 0 and len(val_pick):  # the untrained model: the bar shows a number from the first step
        validate(run, ds, val_pick, 0, tc.batch_size, cache_dir)
    if ck is None:
        schedule_step(run, 0, tc)
    end = tc.steps if stop_after is None else min(tc.steps, int(stop_after))
    if run.plateau is not None and run.plateau.stopped:  # a finished plateau run: nothing left to do
        end = run.start
    steps = range(run.start, end)
    # with a time budget the number of steps is not known: an iterator makes tqdm show count and rate
    bar = tqdm(iter(steps) if tc.time_budget > 0 else steps, desc="train", disable=not (progress and rank == 0),
               initial=run.start, total=None if tc.time_budget > 0 else tc.steps)
    budget_used = 0.0  # fraction of tc.time_budget spent, as rank 0 measured it (all ranks agree)
    run.loop_start = time.perf_counter()
    for step in bar:
        if tc.time_budget > 0 and budget_used >= 1.0:
            end = step
            break
        log = train_step(run, bank, loss_module, tc, step, budget_used)
        budget_used = log.budget_used
        log_step(run, step, log, bar if rank == 0 else None)
        if (step + 1) % tc.val_every == 0 and step + 1 < end:
            if rank == 0 and len(val_pick):
                validate(run, ds, val_pick, step + 1, tc.batch_size, cache_dir)
            stop = schedule_step(run, step + 1, tc)
            if rank == 0 and out is not None:
                run.metrics["train_seconds"] = run.seconds()
                save_run(run, out, tc, data_info, step + 1)
            if stop:
                end = step + 1
                break
    bar.close()
    m = run.metrics
    m["steps"] = end
    m["world_size"] = world
    if world > 1:  # DDP keeps replicas equal; check it (cheap) and record the largest difference
        m["replica_max_abs_diff"] = distributed.replica_max_abs_diff(run.model)
    m["train_seconds"] = run.seconds()
    if rank == 0 and run.best_state is not None:  # a plateau run keeps the weights of its best validation
        run.model.load_state_dict(run.best_state)
        m["best_step"] = run.plateau.best_step
    if rank == 0:
        _final_scores(run, ds, fine, coarse, (test_idx, unseen_idx, val_pick), tc.batch_size, cache_dir)
    saved = None
    if rank == 0 and out is not None:
        saved = save_run(run, out, tc, data_info, end)
    distributed.barrier()  # every rank leaves together, after rank 0's evaluation and save
    run.model.eval()
    return TrainResult(run.model, m, run.curves, saved)


def _final_scores(run: Run, ds, fine, coarse: dict | None, held_out: tuple, batch_size: int, cache_dir) -> None:
    """The end of a run on rank 0: the test split, the held-out identities, the last validation and,
    for a coarse run, the test split decoded on the full mesh ``fine``."""
    test_idx, unseen_idx, val_pick = held_out
    m = run.metrics
    if len(test_idx):
        m["test"] = sheets.evaluate_reconstruction(run.model, ds, test_idx, batch_size, cache_dir=cache_dir)
    if len(unseen_idx):
        m["test_identities"] = u = sheets.evaluate_reconstruction(run.model, ds, unseen_idx, batch_size,
                                                                  cache_dir=cache_dir)
        if "test" in m:
            m["test_identities_over_test"] = u["rms_over_diag_mean"] / m["test"]["rms_over_diag_mean"]
    if len(val_pick):
        validate(run, ds, val_pick, m["steps"], batch_size, cache_dir)
    if coarse is not None:
        test = [int(i) for i in fine.split("test")] if "test" in fine.meta["splits"] else []
        m["full_resolution"] = {**coarse, **({"test": sheets.evaluate_full_resolution(run.model, fine, test, cache_dir)}
                                             if test else {})}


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
    p.add_argument("--vertex-weighting", choices=("uniform", "motion"), default=None,
                   help="vertex term: every vertex alike (default), or each weighted by the inverse of its motion")
    p.add_argument("--batch-size", type=int, default=None, help="targets per step and process (default 4)")
    p.add_argument("--lr", type=float, default=None, help="peak learning rate (default 2e-3)")
    p.add_argument("--val-every", type=int, default=None, help="validation/checkpoint period in steps")
    p.add_argument("--schedule", choices=("cosine", "plateau"), default=None,
                   help="learning-rate schedule: cosine over --steps (default), or plateau: drop the rate when "
                        "validation stops improving, stop after --max-decays drops (--steps stays a cap)")
    p.add_argument("--patience", type=int, default=None, help="plateau: validations without improvement (default 3)")
    p.add_argument("--max-decays", type=int, default=None, help="plateau: learning-rate drops before stopping (default 3)")
    p.add_argument("--compile", action="store_const", const=True, default=None,
                   help="run the generator of training steps through torch.compile (needs a C++ compiler)")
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
    if args.vertex_weighting is not None:
        overrides["vertex_weighting"] = args.vertex_weighting
    if args.coord_scale is not None:
        overrides["coord_scale"] = args.coord_scale
    tdict = {"device": args.device, "seed": args.seed}
    if args.coord_scale is not None:
        tdict["normalize_scale"] = False
    default_steps = 10**9 if args.time_budget > 0 else (20 if fast else TrainConfig.steps)
    tdict["steps"] = args.steps if args.steps is not None else default_steps
    tdict["time_budget"] = args.time_budget
    for name in ("batch_size", "lr", "val_every", "schedule", "patience", "max_decays", "compile", "remeshed_sources",
                 "remeshed_poses", "augment_faces", "augment_poses", "augment_fraction", "augment_noise", "augment_holes"):
        if getattr(args, name) is not None:
            tdict[name] = getattr(args, name)
    try:
        cfg = PaNDaSConfig.preset(preset, **overrides)
        tc = TrainConfig(**tdict)
        ds = load_dataset(args.data, val_fraction=args.val_fraction, test_fraction=args.test_fraction,
                          split_seed=args.split_seed, source_name=args.source_name, clean=args.clean)
        cfg = encoder_resolution(cfg, len(ds.F), args.encode_faces)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    started_group = distributed.start_process_group(args.device)
    try:
        result = train(ds, args.out, None if args.resume else cfg, tc, resume=args.resume, progress=not args.quiet,
                       cache_dir=args.cache_dir)
    except FloatingPointError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    finally:
        if started_group:
            distributed.stop_process_group()
    rank = distributed.world_from_env()[0] if started_group else distributed.rank_and_world()[0]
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
