"""Rebuild the shipped pretrained checkpoints and their companions from their recipes.

One documented command, from the repository root::

    python -m tools.make_checkpoints

For each checkpoint name in :data:`RECIPES` it (1) generates the dataset with the ``data_synth
make`` command of the recipe (``python -m data_synth make --family F --n N --seed S ...``, run
in this process), (2) trains with :func:`pandas_nb.train.train` (under ``torchrun`` with one
thread per process when the recipe has ``nproc > 1``), (3) writes ``<name>.pt`` without optimiser
state and with the dataset command as its data path (no machine path; resuming from a shipped file
starts a fresh AdamW), and adds the name's entry (dataset command and fingerprint, settings,
steps, wall time and steps/s, held-out metrics per identity and on the held-out identities, the
error of doing nothing) to the checkpoint table. ``--names hand`` rebuilds one; ``--threads 1`` is
best on a busy machine.

Where the files go (:func:`destination`): a shipped name (:data:`pandas_nb.checkpoint.SHIPPED`)
to the package's ``pandas_nb/checkpoints/``, a companion to ``experiments/checkpoints/``
(:data:`pandas_nb.evaluate.COMPANION_DIR`), and the table is ``docs/metrics.json``
(:data:`pandas_nb.evaluate.METRICS_TABLE`); ``--out DIR`` puts every ``.pt`` and the table
(``DIR/metrics.json``) in ``DIR`` instead.

A recipe is a dict with ``family``, ``data`` (the ``data_synth make`` options), ``model_kind``
(a :data:`pandas_nb.checkpoint.MODEL_KINDS` name, default ``"pandas"``), ``preset`` and ``model``
(the architecture: for ``pandas`` a :data:`~pandas_nb.config.PRESETS` name and overrides; for
another kind its config's fields), ``train`` (:class:`~pandas_nb.config.TrainConfig` fields) and
``nproc``. A recipe with ``"base": NAME`` is that recipe with its own entries on top (``model``
and ``train`` are merged key by key; a different ``model_kind`` does not inherit the base's
``preset`` and ``model``), so an ablation or another model kind trains through the same recipe,
e.g. ``hand_meanpool``.

The companions that :mod:`pandas_nb.evaluate` compares with are such recipes: ``njf_<family>``
(the NJF-style baseline, model kind ``"njf"``, its ``cpu-fast`` preset) and the hand's ablations
``hand_meanpool``, ``hand_maxpool``, ``hand_no_normal``, ``hand_signed``, each on its family's data
with its family's steps and processes, so each takes as long as its family's model. The default
``--names hand body face`` rebuilds only the PaNDaS models.

Every PaNDaS recipe trains at the resolution of :func:`pandas_nb.coarse.encoder_resolution`
(the rule of ``python -m pandas_nb train``). ``ict_face`` is the ICT FaceKit face (18460 faces): it
trains on its decimation to 2000 faces and is applied on the full mesh (:mod:`pandas_nb.coarse`,
through the model's ``encode_faces``); its entry adds the evaluation's ``full_resolution`` and
``partial_poses`` sheets (:mod:`pandas_nb.evaluate.resolution`): the test poses decoded on the
full mesh, with ``u`` computed on either mesh, the partial poses under the left/right masks and
the displacement outside them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from data_synth.__main__ import main as data_synth_main
from pandas_nb import distributed
from pandas_nb.checkpoint import CHECKPOINT_DIR, MODEL_KINDS, SHIPPED, load_checkpoint, read_checkpoint
from pandas_nb.coarse import encoder_resolution
from pandas_nb.config import TrainConfig
from pandas_nb.dataset import load_dataset
from pandas_nb.evaluate import COMPANION_DIR, METRICS_TABLE, EvalSettings, evaluate
from pandas_nb.train import train

__all__ = ["RECIPES", "recipe", "model_config", "dataset_command", "destination", "table_path", "make_checkpoint",
           "learning_curve", "write_learning_curve", "CURVES_DIR", "main"]

#: the repository root (``python -m tools.make_checkpoints`` runs from there)
ROOT = Path(__file__).resolve().parents[1]
#: where each checkpoint's learning curve goes (``<name>.json`` and ``<name>.png``)
CURVES_DIR = ROOT / "docs" / "learning_curves"
#: steps averaged into one point of the training curves that docs/learning_curves keeps
CURVE_WINDOW = 10
#: the same in a shipped checkpoint (a coarser plot, so that the wheel stays under 8 MB; the full
#: curve is in docs/learning_curves/<name>.json)
SHIPPED_CURVE_WINDOW = 40
#: significant digits of those window means
CURVE_DIGITS = 4


def _digits(x: float) -> float:
    """``x`` to :data:`CURVE_DIGITS` significant digits."""
    return float(f"{float(x):.{CURVE_DIGITS}g}")

#: how every recipe trains (TrainConfig fields): it stops on a plateau of the validation error
#: (three validations without a 1% improvement drop the learning rate by 0.3x; the plateau after the
#: third drop ends the run, and the weights of the best validation are kept), with two caps, 18000
#: steps and 26 minutes of training loop, so that a recipe takes at most about 30 minutes on two
#: quiet cores (data and operators included). The step cap is above every plateau measured (the
#: hand stops at about 8000 steps, its NJF-style companion at 9000); the time cap binds first on the
#: body and the faces, whose steps are slower. A run the step cap or the plateau stops is
#: reproducible step for step; one the time cap stops (a loaded machine) depends on the machine's
#: speed, and the table says which cap stopped it (``schedule``).
PLATEAU = {"schedule": "plateau", "patience": 3, "min_improvement": 0.01, "lr_decay": 0.3, "max_decays": 3,
           "steps": 18000, "time_budget": 1560.0, "compile": True}

#: the loss of every recipe: the paper's vertex and normal terms plus the tangent Jacobian term
#: (NJF's), which an ablation at equal steps showed to help (docs/measured.md, "Loss ablations behind the recipe")
LOSS = {"lambda_j": 0.05}

#: the recipe of every checkpoint name (see the module docstring); "nproc": training processes
#: (torchrun, one thread each, gloo).
RECIPES: dict[str, dict] = {
    # hand: 16 identities of about 60 poses (more identities generalise better at the same number of
    # poses), and 32 poses per identity also encoded on scan-like meshes (the 1250- and 2500-face
    # variants with noise and holes): holes are what scans cost most (benchmarks/bench_train_recipes.py).
    # The 1000- and 3000-face variants are for evaluation only.
    "hand": {"family": "hand",
             "data": {"n": 1000, "seed": 0, "identities": 16, "holdout_identities": 3, "holdout_poses": 12,
                      "remeshed_faces": [1000, 1250, 2500, 3000]},
             "model_kind": "pandas", "preset": "cpu-fast", "model": dict(LOSS), "nproc": 2,
             "train": {**PLATEAU, "lr": 3e-3, "batch_size": 4, "val_every": 250, "seed": 0,
                       "augment_faces": [1250, 2500], "augment_poses": 32, "augment_fraction": 0.5}},
    "body": {"family": "body",
             "data": {"n": 640, "seed": 0, "identities": 8, "holdout_identities": 3, "holdout_poses": 6, "scans": 2},
             "model_kind": "pandas", "preset": "cpu-fast", "model": dict(LOSS), "nproc": 2,
             "train": {**PLATEAU, "lr": 3e-3, "batch_size": 3, "val_every": 250, "seed": 0}},
    # face: scan-like encodings as the hand's (0.8x and 1.6x its 5000 faces; the evaluation's 6500-face
    # variant is not among them): trained without them for 6565 steps, the face's code moved more
    # under remeshing than between poses (docs/measured.md, "The face and its scans")
    "face": {"family": "face",
             "data": {"n": 640, "seed": 0, "identities": 8, "holdout_identities": 3, "holdout_poses": 6, "scans": 2,
                      "remeshed_faces": [4000, 8000]},
             "model_kind": "pandas", "preset": "cpu-fast", "model": dict(LOSS), "nproc": 2,
             "train": {**PLATEAU, "lr": 3e-3, "batch_size": 3, "val_every": 250, "seed": 0,
                       "augment_faces": [4000, 8000], "augment_poses": 32, "augment_fraction": 0.5}},
    # ict_face: trains on the face decimated to 2000 faces, in raw coordinates (its deformations are
    # 0.6% of the bounding-box diagonal: scaled by it, the code hardly learns in the first steps)
    "ict_face": {"family": "ict_face", "data": {"n": 500, "seed": 0},
                 "model_kind": "pandas", "preset": "cpu-fast",
                 "model": {**LOSS, "encode_faces": 2000, "coord_scale": 1.0}, "nproc": 2,
                 "train": {**PLATEAU, "lr": 3e-3, "batch_size": 4, "val_every": 250, "seed": 0,
                           "normalize_scale": False}},
    # the hand trained on registered targets only (the paper's training), to report next to "hand"
    "hand_registered": {"base": "hand", "train": {"augment_faces": []}},
    # the companions of pandas_nb.evaluate (COMPANIONS, in experiments/checkpoints/): same data, loss,
    # schedule and processes as the family's model
    "njf_hand": {"base": "hand", "model_kind": "njf", "preset": "cpu-fast", "model": dict(LOSS)},
    "njf_body": {"base": "body", "model_kind": "njf", "preset": "cpu-fast", "model": dict(LOSS)},
    "njf_face": {"base": "face", "model_kind": "njf", "preset": "cpu-fast", "model": dict(LOSS)},
    "hand_meanpool": {"base": "hand", "model": {"aggregator": "mean"}},
    "hand_maxpool": {"base": "hand", "model": {"aggregator": "max"}},
    "hand_no_normal": {"base": "hand", "model": {"lambda_n": 0.0}},
    "hand_signed": {"base": "hand", "model": {"spectral_descriptor": "signed"}},
    # the spread over training seeds of the hand's PaNDaS and of its nearest competitor (docs/results.md)
    "hand_seed1": {"base": "hand", "train": {"seed": 1}},
    "hand_seed2": {"base": "hand", "train": {"seed": 2}},
    "njf_hand_seed1": {"base": "njf_hand", "train": {"seed": 1}},
    "njf_hand_seed2": {"base": "njf_hand", "train": {"seed": 2}},
}

_MERGED = ("model", "train", "data")


def recipe(name: str, recipes: dict | None = None) -> dict:
    """The full recipe of checkpoint ``name``: its ``base`` chain resolved (see the module docstring).

    Raises:
        ValueError: an unknown name (or base), or a cycle of bases.
    """
    recipes = RECIPES if recipes is None else recipes
    chain, seen = [], set()
    while name is not None:
        if name not in recipes:
            raise ValueError(f"make_checkpoints: no recipe {name!r}; known: {sorted(recipes)}")
        if name in seen:
            raise ValueError(f"make_checkpoints: the recipes' bases form a cycle through {name!r}")
        seen.add(name)
        chain.append(recipes[name])
        name = recipes[name].get("base")
    out: dict = {}
    for r in reversed(chain):
        kind_changes = "model_kind" in r and r["model_kind"] != out.get("model_kind", "pandas") and out
        if kind_changes:
            out.pop("preset", None)
            out.pop("model", None)
        for k, v in r.items():
            if k == "base":
                continue
            out[k] = {**out.get(k, {}), **v} if k in _MERGED and isinstance(v, dict) else v
    out.setdefault("model_kind", "pandas")
    out.setdefault("model", {})
    out.setdefault("nproc", 1)
    for k in ("family", "data", "train"):
        if k not in out:
            raise ValueError(f"make_checkpoints: recipe lacks {k!r}")
    return out


def model_config(rec: dict):
    """The model configuration of a resolved recipe: the kind's config class (:data:`MODEL_KINDS`)
    as its preset ``rec["preset"]`` with the ``model`` settings (by name) on top, or from the
    ``model`` settings alone for a recipe without a preset."""
    import importlib

    kind = rec["model_kind"]
    if kind not in MODEL_KINDS:
        raise ValueError(f"make_checkpoints: unknown model kind {kind!r}; known: {sorted(MODEL_KINDS)}")
    module, config_name, _ = MODEL_KINDS[kind]
    config_cls = getattr(importlib.import_module(module), config_name)
    if "preset" in rec:
        return config_cls.preset(rec["preset"], **rec["model"])
    return config_cls(**rec["model"])


_DATA_FLAGS = {"identities": "--identities", "holdout_identities": "--holdout-identities",
               "holdout_poses": "--holdout-poses", "remeshed_faces": "--remeshed-faces", "faces": "--faces",
               "scans": "--scans", "frames": "--frames"}


def dataset_command(rec: dict) -> list[str]:
    """The ``data_synth make`` arguments of a resolved recipe (without the interpreter and ``--out``)."""
    d = dict(rec["data"])
    unknown = sorted(set(d) - set(_DATA_FLAGS) - {"n", "seed"})
    if unknown:
        raise ValueError(f"make_checkpoints: data settings {unknown} are not data_synth make options")
    cmd = ["-m", "data_synth", "make", "--family", rec["family"], "--n", str(d["n"]), "--seed", str(d["seed"])]
    for k, flag in _DATA_FLAGS.items():
        if k in d:
            v = d[k]
            cmd += [flag, *map(str, v)] if isinstance(v, (list, tuple)) else [flag, str(v)]
    return cmd


def _data_folder(rec: dict, work_dir: Path) -> Path:
    parts = [rec["family"]] + [f"{k}{'-'.join(map(str, v)) if isinstance(v, (list, tuple)) else v}"
                               for k, v in sorted(rec["data"].items())]
    return work_dir / "_".join(parts)


def _make_data(rec: dict, folder: Path) -> None:
    """Run the recipe's ``data_synth make`` command (in this process) to write ``folder``."""
    status = data_synth_main(dataset_command(rec)[2:] + ["--out", str(folder), "--quiet"])
    if status != 0:
        raise ValueError(f"make_checkpoints: `python {' '.join(dataset_command(rec))}` failed (exit {status})")


def destination(name: str, out_dir=None) -> Path:
    """Where checkpoint ``name`` is written: ``out_dir/<name>.pt``, or without ``out_dir`` the
    package's folder for a shipped name and ``experiments/checkpoints/`` for any other."""
    if out_dir is not None:
        return Path(out_dir) / f"{name}.pt"
    return (CHECKPOINT_DIR if name in SHIPPED else COMPANION_DIR) / f"{name}.pt"


def table_path(out_dir=None) -> Path:
    """The checkpoint table: ``out_dir/metrics.json``, or ``docs/metrics.json`` without ``out_dir``."""
    return METRICS_TABLE if out_dir is None else Path(out_dir) / "metrics.json"


def with_overrides(rec: dict, model=(), train=()) -> dict:
    """Recipe ``rec`` with ``KEY=VALUE`` settings (values in JSON: ``256``, ``0.05``, ``"mean"``)
    merged into its ``model`` and ``train`` dicts: a trial of one change, without editing
    :data:`RECIPES` (``--set`` and ``--train-set`` of the command).

    >>> with_overrides({"model": {"lambda_j": 0.05}, "train": {"steps": 8000}}, ["code_dim=128"], ["steps=18000"])
    {'model': {'lambda_j': 0.05, 'code_dim': 128}, 'train': {'steps': 18000}}

    Raises:
        ValueError: a setting without ``=`` or with a value that is not JSON.
    """
    out = dict(rec)
    for part, sets in (("model", model), ("train", train)):
        merged = dict(out.get(part) or {})
        for kv in sets:
            key, eq, value = kv.partition("=")
            if not eq or not key:
                raise ValueError(f"make_checkpoints: a setting is KEY=VALUE, got {kv!r}")
            try:
                merged[key] = json.loads(value)
            except json.JSONDecodeError as e:
                raise ValueError(f"make_checkpoints: {kv!r}: the value is not JSON ({e.msg}); quote strings as \"...\"") from None
        out[part] = merged
    return out


def make_checkpoint(name: str, out_dir, work_dir, rec: dict | None = None, progress: bool = True,
                    cache_dir=None, curves_dir=None) -> dict:
    """Generate the dataset of recipe ``name`` in ``work_dir``, train, write the checkpoint
    (:func:`destination`; shipped form: no optimiser state, the dataset command as data path,
    window means of the training curves) and its learning curve (:func:`write_learning_curve`,
    into ``curves_dir``: default ``docs/learning_curves/``, or ``out_dir`` when given); return its
    table entry."""
    curves_dir = curves_dir if curves_dir is not None else (None if out_dir is None else Path(out_dir))
    rec = recipe(name) if rec is None else rec
    work_dir = Path(work_dir)
    data = _data_folder(rec, work_dir)
    cmd = dataset_command(rec)
    t0 = time.perf_counter()
    if not (data / "dataset.json").exists():
        _make_data(rec, data)
    tc = TrainConfig(**rec["train"])
    out_path = destination(name, out_dir)
    nproc = int(rec["nproc"])
    t_train = time.perf_counter()
    if nproc > 1:
        _train_torchrun(nproc, rec, data, out_path, progress, cache_dir)
    else:
        _train(rec, data, out_path, progress, cache_dir)
    train_wall = time.perf_counter() - t_train
    shown = "python " + " ".join(cmd) + " --out DIR"
    diagonal_units = rec["train"].get("normalize_scale", True) is not False
    write_learning_curve(name, read_checkpoint(out_path)["curves"], curves_dir, diagonal_units)
    _ship(out_path, shown)
    metrics = read_checkpoint(out_path)["metrics"]
    steps = metrics.get("steps", tc.steps)
    ds = load_dataset(data)
    entry = {
        "dataset_command": shown, "data_fingerprint": ds.fingerprint,
        "model_kind": rec["model_kind"], "preset": rec.get("preset"), "model_overrides": rec["model"],
        "train": tc.to_dict(), "nproc": nproc, "steps": steps,
        "steps_per_second": round(steps / metrics["train_seconds"], 3),
        "wall_seconds": round(time.perf_counter() - t0, 1), "train_wall_seconds": round(train_wall, 1),
        "train_seconds": round(metrics["train_seconds"], 1),
        "test": metrics.get("test"), "val": metrics.get("val"), "test_identities": metrics.get("test_identities"),
        "test_identities_over_test": metrics.get("test_identities_over_test"),
        "file_bytes": out_path.stat().st_size,
        "test_identity_baseline_rms_over_diag": _identity_error(ds),
        "schedule": metrics.get("schedule"), "best_step": metrics.get("best_step"),
    }
    if "full_resolution" in metrics:  # trained coarse: the validation was on the coarse mesh
        entry["val_coarse"] = entry.pop("val")
        entry.update(_coarse_scores(out_path, ds, metrics))
        entry["wall_seconds"] = round(time.perf_counter() - t0, 1)
    return entry


def _identity_error(ds) -> float | None:
    """The test split's RMS/diag of doing nothing (each pose's source moved to its vertex mean): the
    ``identity`` method of the evaluation's ``reconstruction`` (None without a test split)."""
    ev = evaluate({}, ds, experiments=["reconstruction"], methods=["identity"])
    return None if "reconstruction" in ev.settings["skipped"] else ev.value("identity", "reconstruction", "rms_over_diag")


def _coarse_scores(out_path: Path, ds, metrics: dict) -> dict:
    """The entries of a coarse-trained checkpoint: the evaluation's ``full_resolution`` and
    ``partial_poses`` sheets on the full-resolution dataset."""
    ev = evaluate({"pandas": load_checkpoint(out_path)}, ds, experiments=["full_resolution", "partial_poses"],
                  methods=["pandas"], settings=EvalSettings())
    full = ev.summaries["full_resolution"]["pandas"]
    out = {"test": {"n": full["test"]["n"], **full["test"]["full"]},
           "test_coarse": {"n": full["test"]["n"], **full["test"]["coarse"]},
           "full_resolution": {**metrics["full_resolution"], **{k: v for k, v in full.items() if k != "test"}},
           "interpolation": "not scored: every pose of this dataset is linear in its blendshape weights, "
                            "so linear interpolation is exact between any two of them (docs/data_synth.md)"}
    if "partial_poses" in ev.summaries:
        out["partials"] = ev.summaries["partial_poses"]["pandas"]
    return out


def _train(rec: dict, data, out_path, progress: bool, cache_dir) -> None:
    """Train the resolved recipe ``rec`` on the dataset folder ``data`` into ``out_path``, at the
    encoder resolution of :func:`pandas_nb.coarse.encoder_resolution`."""
    ds = load_dataset(data)
    cfg = encoder_resolution(model_config(rec), len(ds.F))
    train(ds, out_path, cfg, TrainConfig(**rec["train"]), progress=progress, cache_dir=cache_dir)


def learning_curve(curves: dict, window: int = CURVE_WINDOW, diagonal_units: bool = True) -> dict:
    """The learning curve of a run's ``curves`` (:func:`pandas_nb.train.train`): the per-step
    training curves averaged over windows of ``window`` steps (``step``: each window's last step;
    ``loss``, ``mse``, ``normal``, ``jacobian``, ``lr``), the training error as RMS over the
    diagonal (``train_rms_over_diag = sqrt(3 mse)``: the vertex term is a mean over coordinates in
    units of the diagonal), and the validation points as they are (``val_step``,
    ``val_rms_over_diag``, ``val_seconds``: training seconds at each validation). A run trained in
    raw coordinates (``normalize_scale=False``, the ICT face) has its vertex term in those units:
    with ``diagonal_units=False`` the curve has no ``train_rms_over_diag``. The window means are kept
    to :data:`CURVE_DIGITS` significant digits (a plot needs no more, and the shipped checkpoints stay
    small).

    >>> c = learning_curve({"step": [0, 1, 2, 3], "loss": [4.0, 2.0, 1.0, 1.0], "mse": [3.0, 3.0, 0.03, 0.03],
    ...                     "lr": [1.0] * 4, "val_step": [4], "val_rms_over_diag": [0.2], "val_seconds": [9.5]}, 2)
    >>> c["step"], c["loss"], [round(x, 3) for x in c["train_rms_over_diag"]], c["val_seconds"]
    ([1, 3], [3.0, 1.0], [3.0, 0.3], [9.5])
    """
    steps = list(curves.get("step", []))
    out = {"window": int(window), "step": []}
    names = [k for k in ("loss", "mse", "normal", "jacobian", "lr") if len(curves.get(k, [])) == len(steps)]
    for k in names:
        out[k] = []
    for a in range(0, len(steps), window):
        out["step"].append(int(steps[min(a + window, len(steps)) - 1]))
        for k in names:
            part = curves[k][a:a + window]
            out[k].append(_digits(sum(part) / len(part)))
    if "mse" in out and diagonal_units:
        out["train_rms_over_diag"] = [_digits((3.0 * max(m, 0.0)) ** 0.5) for m in out["mse"]]
    for k in ("val_step", "val_rms_over_diag", "val_seconds"):
        if k in curves:
            out[k] = list(curves[k])
    return out


def write_learning_curve(name: str, curves: dict, folder=None, diagonal_units: bool = True) -> tuple[Path, Path]:
    """Write ``<name>.json`` (:func:`learning_curve`) and ``<name>.png`` (training and validation
    RMS/diag against steps and against training minutes) into ``folder`` (default
    :data:`CURVES_DIR`); returns both paths."""
    import numpy as np
    from matplotlib.figure import Figure

    folder = CURVES_DIR if folder is None else Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    c = learning_curve(curves, diagonal_units=diagonal_units)
    js = folder / f"{name}.json"
    js.write_text(json.dumps(c) + "\n")
    fig = Figure(figsize=(9.0, 3.4), dpi=100, facecolor="white")
    by_step, by_time = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    val = 100 * np.asarray(c.get("val_rms_over_diag", []), dtype=float)
    if "train_rms_over_diag" in c:
        by_step.plot(c["step"], 100 * np.asarray(c["train_rms_over_diag"]), lw=0.8, color="tab:blue",
                     label=f"training batches (mean of {c['window']} steps)")
    if len(val):
        by_step.plot(c["val_step"], val, "o-", ms=3, color="tab:orange", label="validation")
        if c.get("val_seconds") and len(c["val_seconds"]) == len(val):
            minutes = np.asarray(c["val_seconds"]) / 60.0
            by_time.plot(minutes, val, "o-", ms=3, color="tab:orange", label="validation")
            if "train_rms_over_diag" in c and len(c["val_step"]) > 1:
                t_of_step = np.interp(c["step"], c["val_step"], minutes)
                by_time.plot(t_of_step, 100 * np.asarray(c["train_rms_over_diag"]), lw=0.8, color="tab:blue",
                             label="training batches")
    by_step.set_xlabel("step")
    by_time.set_xlabel("training time (minutes)")
    if not by_time.lines:  # a run from before the validation times were recorded
        by_time.text(0.5, 0.5, "no training times recorded\nwith this run's validations", ha="center",
                     va="center", transform=by_time.transAxes, color="0.4")
    for ax in (by_step, by_time):
        ax.set_ylabel("RMS / diagonal (%)")
        if ax.lines:
            ax.set_yscale("log")
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{name}: learning curve", fontsize=10)
    fig.tight_layout()
    png = folder / f"{name}.png"
    fig.savefig(png)
    return js, png


def _ship(path: Path, data_path: str) -> None:
    """Rewrite a checkpoint in its shipped form: no optimiser state (``{}``: resuming starts a fresh
    AdamW), ``data_path`` instead of the folder it was trained from, and the training curves as
    :func:`learning_curve` over :data:`SHIPPED_CURVE_WINDOW` steps, without the derived
    ``train_rms_over_diag`` (:func:`learning_curve` computes it from ``mse``); the validation
    points as they are."""
    import torch

    raw = torch.load(path, map_location="cpu", weights_only=True)
    raw["optimizer"] = {}
    data = json.loads(raw["data"])
    data["path"] = data_path
    raw["data"] = json.dumps(data)
    curve = learning_curve(json.loads(raw["curves"]), window=SHIPPED_CURVE_WINDOW)
    curve.pop("train_rms_over_diag", None)
    raw["curves"] = json.dumps(curve)
    tmp = path.with_name(f".{path.name}.ship{os.getpid()}")
    torch.save(raw, tmp)
    os.replace(tmp, path)


def _train_torchrun(nproc: int, rec: dict, data: Path, out_path: Path, progress: bool, cache_dir) -> None:
    """Train recipe ``rec`` under torchrun (``nproc`` processes, one thread each): every process runs
    :func:`_worker` with the resolved recipe."""
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(nproc),
           "-m", "tools.make_checkpoints", "--worker", json.dumps(rec), "--data", str(data),
           "--ckpt", str(out_path)]
    if cache_dir is not None:
        cmd += ["--cache-dir", str(cache_dir)]
    if not progress:
        cmd.append("--quiet")
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": path})


def _worker(rec: dict, data: str, out_path: str, progress: bool, cache_dir) -> int:
    import torch

    torch.set_num_threads(1)
    distributed.start_process_group("cpu")
    try:
        _train(rec, data, out_path, progress, cache_dir)
    finally:
        distributed.stop_process_group()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.make_checkpoints [--names ...] [--out DIR] [--work DIR] [--threads K]``."""
    p = argparse.ArgumentParser(prog="python -m tools.make_checkpoints", description=__doc__.split("\n\n")[0])
    p.add_argument("--names", "--families", nargs="+", default=["hand", "body", "face"], choices=sorted(RECIPES),
                   help="checkpoints to rebuild (default: hand body face)")
    p.add_argument("--out", default=None,
                   help="one folder for every .pt file and metrics.json (default: shipped names to "
                        "pandas_nb/checkpoints/, the others to experiments/checkpoints/, the table to docs/metrics.json)")
    p.add_argument("--work", default="runs/checkpoint-data", help="folder for the generated datasets")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--cache-dir", default=None, help="operator cache folder")
    p.add_argument("--set", dest="model_sets", action="append", default=[], metavar="KEY=VALUE",
                   help="a model setting for this run (JSON value, e.g. code_dim=128); needs --out")
    p.add_argument("--train-set", dest="train_sets", action="append", default=[], metavar="KEY=VALUE",
                   help="a training setting for this run (JSON value, e.g. steps=24000); needs --out")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    p.add_argument("--data", default=None, help=argparse.SUPPRESS)
    p.add_argument("--ckpt", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker is not None:
        return _worker(json.loads(args.worker), args.data, args.ckpt, not args.quiet, args.cache_dir)
    if args.threads > 0:
        import torch

        torch.set_num_threads(args.threads)
    overrides = (args.model_sets, args.train_sets)
    if any(overrides) and args.out is None:
        p.error("--set and --train-set make a trial: give it --out DIR, so it does not replace a shipped model")
    try:
        trial = {name: with_overrides(recipe(name), *overrides) for name in args.names} if any(overrides) else {}
    except ValueError as e:
        p.error(str(e))
    if args.out is not None:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    table_file = table_path(args.out)
    table = json.loads(table_file.read_text()) if table_file.exists() else {}
    for name in args.names:
        entry = make_checkpoint(name, args.out, args.work, rec=trial.get(name), progress=not args.quiet,
                                cache_dir=args.cache_dir)
        table[name] = entry
        table_file.write_text(json.dumps(table, indent=2, sort_keys=True) + "\n")
        t = entry["test"] or {}
        u = entry["test_identities"] or {}
        held = f"{u['rms_over_diag_mean']:.4%}" if "rms_over_diag_mean" in u else "none (one identity)"
        print(f"{name}: test RMS/diag {t.get('rms_over_diag_mean', float('nan')):.4%}, held-out identities "
              f"{held}; {entry['steps']} steps at "
              f"{entry['steps_per_second']:.2f}/s, {entry['wall_seconds']:.0f} s in all -> {destination(name, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
