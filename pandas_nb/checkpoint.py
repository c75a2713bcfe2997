"""Checkpoints: the file format, writing and reading it, the model it rebuilds, the shipped names.

A checkpoint is a ``torch.save`` of plain containers, read back with
``torch.load(weights_only=True)`` (no pickled code runs):

- ``format`` (:data:`CHECKPOINT_FORMAT`), ``version`` (:data:`CHECKPOINT_VERSION`);
- ``model_kind``: which model family the weights belong to (:data:`MODEL_KINDS`; a file without
  it is a ``"pandas"`` model);
- ``model_config``, ``train_config``, ``data``, ``metrics``, ``curves``: JSON strings. The model
  configuration is its ``to_dict()``, one dict per part (``{"arch": {...}, "loss": {...}, ...}``);
  a file written before the parts existed (every shipped one) holds the flat dict of the
  settings, which :func:`model_config_from_dict` reads as well;
- ``state_dict`` (float tensors stored as float32), ``optimizer``, ``step``, ``torch_version``.

Names: a shipped checkpoint is ``pandas_nb/checkpoints/<name>.pt`` (:data:`CHECKPOINT_DIR`,
packaged through ``tool.setuptools.package-data``). :func:`pretrained` turns a name into that
path, and :func:`resolve_checkpoint` is what every ``--ckpt`` option uses: a path to an existing
file, or a name. An unknown name or a missing file raises ``FileNotFoundError`` (the message lists
the names there are); a file that is not a readable checkpoint raises ``ValueError``.

This module imports the configurations (:mod:`pandas_nb.config`) and the model classes, never the
training loop, so that evaluation and inference need no training code.

>>> sorted(SHIPPED)
['body', 'face', 'hand', 'ict_face']
>>> type(build_model({"arch": {"width": 8, "n_blocks": 1, "k_eig": 8, "local_dim": 8, "code_dim": 4,
...                            "n_spectral": 4, "encoder_channels": 4, "gen_width": 8}})).__name__
'PaNDaS'
>>> model_config_from_dict({"width": 8, "lambda_n": 0.0}).arch.width   # a flat (old) dict
8
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from .config import TrainConfig

__all__ = [
    "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "CHECKPOINT_DIR", "SHIPPED", "MODEL_KINDS",
    "available", "pretrained", "resolve_checkpoint", "kind_classes", "model_config_from_dict", "build_model",
    "model_kind", "config_kind",
    "save_checkpoint", "read_checkpoint", "model_from_checkpoint", "load_checkpoint",
]

CHECKPOINT_FORMAT = "pandas-nb-checkpoint"
CHECKPOINT_VERSION = 1

#: The checkpoints the package is meant to ship (one per synthetic shape family, and the ICT face).
SHIPPED = ("hand", "body", "face", "ict_face")

#: Folder of the packaged checkpoints.
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"

#: model kinds a checkpoint can hold: name -> (module of the model, name of its config class in
#: :mod:`pandas_nb.config`, name of the model class in that module), imported on use
MODEL_KINDS: dict[str, tuple[str, str, str]] = {
    "pandas": ("pandas_nb.nn.model", "PaNDaSConfig", "PaNDaS"),
    "njf": ("pandas_nb.nn.njf", "NJFConfig", "NJF"),
}

_ENTRIES = ("model_config", "train_config", "data", "metrics", "curves", "state_dict", "step")


# ------------------------------------------------------------------------------------ names


def available(checkpoint_dir: str | os.PathLike | None = None) -> list[str]:
    """Names that :func:`pretrained` knows: the shipped names and any other ``<name>.pt`` present.

    Args:
        checkpoint_dir: folder to look in; ``None`` is :data:`CHECKPOINT_DIR`.

    Returns:
        Sorted list of names (a shipped name is listed even when its file is missing).
    """
    folder = CHECKPOINT_DIR if checkpoint_dir is None else Path(checkpoint_dir)
    present = {p.stem for p in folder.glob("*.pt")} if folder.is_dir() else set()
    return sorted(set(SHIPPED) | present)


def pretrained(name: str, checkpoint_dir: str | os.PathLike | None = None) -> Path:
    """Path of a packaged checkpoint.

    Args:
        name: checkpoint name, e.g. ``"hand"``, ``"body"`` or ``"face"``.
        checkpoint_dir: folder to look in; ``None`` is :data:`CHECKPOINT_DIR`.

    Returns:
        ``pathlib.Path`` of ``<checkpoint_dir>/<name>.pt`` (the file exists).

    Raises:
        ValueError: ``name`` is not a bare name (a folder or a ``.pt`` suffix in it).
        FileNotFoundError: an unknown name (the message lists the available ones), or a known
            name whose file is not there (not trained or not packaged yet).
    """
    if not isinstance(name, str) or not name or Path(name).name != name or name.endswith(".pt"):
        raise ValueError(f"checkpoint name must be a bare name like 'hand', got {name!r}")
    folder = CHECKPOINT_DIR if checkpoint_dir is None else Path(checkpoint_dir)
    names = available(folder)
    if name not in names:
        raise FileNotFoundError(f"unknown checkpoint {name!r}; available: {', '.join(names)} "
                                "(shipped names, or the path of a .pt file)")
    path = folder / f"{name}.pt"
    if not path.is_file():
        raise FileNotFoundError(
            f"checkpoint {name!r} is known but {path} is missing: this install ships no trained "
            f"'{name}' model yet; train one with `python -m pandas_nb train --data DIR --out CKPT` "
            "and pass its path to --ckpt"
        )
    return path


def resolve_checkpoint(spec: str | os.PathLike, checkpoint_dir: str | os.PathLike | None = None) -> Path:
    """Turn a ``--ckpt`` value into a file path: an existing file, else a shipped name.

    Raises:
        FileNotFoundError: ``spec`` looks like a path (has a folder or a suffix) and is no file,
            or is a name that :func:`pretrained` does not find; the message lists the names.
    """
    path = Path(spec)
    if path.is_file():
        return path
    if path.name != str(spec) or path.suffix:
        names = ", ".join(available(checkpoint_dir))
        raise FileNotFoundError(f"checkpoint file {spec} does not exist (shipped names: {names})")
    return pretrained(str(spec), checkpoint_dir)


# ------------------------------------------------------------------------------------ models


def kind_classes(kind: str) -> tuple[type, type]:
    """``(config class, model class)`` of a model kind (:data:`MODEL_KINDS`); ``ValueError`` for an unknown kind."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; known kinds: {sorted(MODEL_KINDS)}")
    import importlib

    from . import config

    module, config_name, model_name = MODEL_KINDS[kind]
    return getattr(config, config_name), getattr(importlib.import_module(module), model_name)


def model_config_from_dict(d: dict, kind: str = "pandas"):
    """The configuration of a model kind from its stored dict.

    Reads both forms: the configuration's ``to_dict()`` (one dict per part, ``{"arch": {...},
    "loss": {...}, ...}``) and the flat dict of settings that checkpoints written before the parts
    existed hold (``{"width": 64, "lambda_n": 1e-4, ...}``; every setting keeps its name and
    meaning, so it is given by name).

    Raises:
        ValueError: unknown kind, parts or settings.
    """
    config_cls, _ = kind_classes(kind)
    parts = {f.name for f in dataclasses.fields(config_cls)}
    if set(d) & parts:
        return config_cls.from_dict(d)
    return config_cls(**d)


def build_model(model_config, kind: str = "pandas"):
    """A freshly initialised model of ``kind`` (:data:`MODEL_KINDS`) from its configuration.

    Args:
        model_config: the kind's config object (e.g. :class:`pandas_nb.config.PaNDaSConfig`) or
            a dict (its ``to_dict()`` form, or the flat form of older files:
            :func:`model_config_from_dict`).
        kind: model family, ``"pandas"`` by default.

    Raises:
        ValueError: unknown kind, or a config that is neither (unknown settings, wrong class).
    """
    config_cls, model_cls = kind_classes(kind)
    if isinstance(model_config, dict):
        model_config = model_config_from_dict(model_config, kind)
    if not isinstance(model_config, config_cls):
        raise ValueError(f"a {kind!r} model needs a {config_cls.__name__} or a dict, got {type(model_config).__name__}")
    return model_cls(model_config)


def config_kind(model_config) -> str:
    """The :data:`MODEL_KINDS` name whose config class ``model_config`` is (``ValueError`` otherwise)."""
    for kind in MODEL_KINDS:
        if type(model_config) is kind_classes(kind)[0]:
            return kind
    raise ValueError(f"no model kind has the config class {type(model_config).__name__}; known kinds: {sorted(MODEL_KINDS)}")


def model_kind(model) -> str:
    """The :data:`MODEL_KINDS` name of ``model``'s class (``ValueError`` for another class)."""
    for kind in MODEL_KINDS:
        if type(model) is kind_classes(kind)[1]:
            return kind
    raise ValueError(f"no checkpoint model kind for {type(model).__name__}; known kinds: {sorted(MODEL_KINDS)}")


# ------------------------------------------------------------------------------- read, write


def save_checkpoint(path, model, train_config: TrainConfig | None = None, data_info: dict | None = None,
                    metrics: dict | None = None, curves: dict | None = None, optimizer=None, step: int = 0) -> Path:
    """Write a checkpoint (atomically: a temporary file, then a rename). Weights are float32.

    Args:
        path: file to write (its folder is created).
        model: a model of one of the :data:`MODEL_KINDS`.
        train_config: stored as ``train_config`` (default :class:`~pandas_nb.config.TrainConfig`).
        data_info, metrics, curves: JSON-able dicts (e.g. the data ``fingerprint``).
        optimizer: its ``state_dict`` is stored when given (to resume).
        step: optimiser steps done.

    Returns:
        ``pathlib.Path`` of the file.
    """
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "model_kind": model_kind(model),
        "model_config": json.dumps(model.config.to_dict()),
        "train_config": json.dumps((train_config or TrainConfig()).to_dict()),
        "data": json.dumps(data_info or {}),
        "metrics": json.dumps(metrics or {}),
        "curves": json.dumps(curves or {}),
        "state_dict": {k: v.detach().to("cpu", torch.float32) if v.is_floating_point() else v.detach().cpu()
                       for k, v in model.state_dict().items()},
        "optimizer": optimizer.state_dict() if optimizer is not None else {},
        "step": int(step),
        "torch_version": f"{torch.__version__}",
    }
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(ckpt, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path_or_name, map_location="cpu") -> dict:
    """Load and check a checkpoint file (or a shipped name such as ``"hand"``) safely.

    Returns:
        dict with ``model_kind`` (str), ``model_config`` (the kind's config object, e.g.
        :class:`~pandas_nb.config.PaNDaSConfig`, from either stored form), ``train_config``
        (:class:`~pandas_nb.config.TrainConfig`), ``data``, ``metrics``, ``curves`` (dicts),
        ``state_dict``, ``optimizer``, ``step``, ``path``.

    Raises:
        FileNotFoundError: see :func:`resolve_checkpoint`.
        ValueError: a file that is not a readable pandas-nb checkpoint (corrupt, another format,
            missing entries, settings this version does not know).
    """
    import torch

    path = resolve_checkpoint(path_or_name)
    try:
        raw = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises many types for corrupt / foreign files
        raise ValueError(f"{path}: not a readable pandas-nb checkpoint ({type(err).__name__}: {err})") from err
    if not isinstance(raw, dict) or raw.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a pandas-nb checkpoint (no format={CHECKPOINT_FORMAT!r} entry)")
    if raw.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {raw.get('version')!r}, this code reads version {CHECKPOINT_VERSION}")
    missing = [k for k in _ENTRIES if k not in raw]
    if missing:
        raise ValueError(f"{path}: checkpoint lacks {missing}")
    out = dict(raw)
    out["model_kind"] = kind = raw.get("model_kind", "pandas")
    try:
        out["model_config"] = model_config_from_dict(json.loads(raw["model_config"]), kind)
        out["train_config"] = TrainConfig.from_dict(json.loads(raw["train_config"]))
        for k in ("data", "metrics", "curves"):
            out[k] = json.loads(raw[k])
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path}: checkpoint settings do not match this version of pandas_nb: {err}") from err
    out["path"] = path
    return out


def model_from_checkpoint(ck: dict):
    """The model of a :func:`read_checkpoint` result, its weights loaded (train mode, CPU).

    Raises:
        ValueError: the weights do not fit the stored config.
    """
    model = build_model(ck["model_config"], ck.get("model_kind", "pandas"))
    try:
        model.load_state_dict(ck["state_dict"], strict=True)
    except RuntimeError as err:
        raise ValueError(f"{ck['path']}: weights do not match the stored model config: {err}") from err
    return model


def load_checkpoint(path_or_name, map_location="cpu", expected_fingerprint: str | None = None):
    """The model of a checkpoint file or shipped name (``"hand"``, ...), in eval mode.

    The model gets a ``checkpoint_info`` attribute: ``{"path", "data", "metrics", "step",
    "train_config"}``. With ``expected_fingerprint`` a checkpoint trained on other data raises
    ``ValueError``. Errors as in :func:`read_checkpoint`.
    """
    ck = read_checkpoint(path_or_name, map_location)
    fp = ck["data"].get("fingerprint")
    if expected_fingerprint is not None and fp != expected_fingerprint:
        raise ValueError(f"{ck['path']}: trained on data with fingerprint {fp}, expected {expected_fingerprint}")
    model = model_from_checkpoint(ck).eval()
    model.checkpoint_info = {"path": str(ck["path"]), "data": ck["data"], "metrics": ck["metrics"],
                             "step": ck["step"], "train_config": ck["train_config"].to_dict()}
    return model
