"""Shipped checkpoints: names -> files inside the package.

A shipped checkpoint is ``pandas_nb/checkpoints/<name>.pt`` (packaged through
``tool.setuptools.package-data``). :func:`pretrained` turns a name into that path, and
:func:`resolve_checkpoint` is what every ``--ckpt`` option of the command line uses: a path to an
existing file, or a shipped name.

>>> sorted(SHIPPED)
['body', 'face', 'hand']
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SHIPPED", "CHECKPOINT_DIR", "available", "pretrained", "resolve_checkpoint"]

#: The checkpoints the package is meant to ship (one per synthetic shape family).
SHIPPED = ("hand", "body", "face")

#: Folder of the packaged checkpoints.
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"


def available(checkpoint_dir: str | os.PathLike | None = None) -> list[str]:
    """Names that :func:`pretrained` knows: the shipped names and any other ``<name>.pt`` present.

    Args:
        checkpoint_dir: folder to look in; ``None`` is the package's ``checkpoints/`` folder.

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
        checkpoint_dir: folder to look in; ``None`` is the package's ``checkpoints/`` folder.

    Returns:
        ``pathlib.Path`` of ``<checkpoint_dir>/<name>.pt`` (the file exists).

    Raises:
        ValueError: unknown name (the message lists the available ones).
        FileNotFoundError: a known name whose file is not there (e.g. not trained or not
            packaged yet).
    """
    if not isinstance(name, str) or not name or Path(name).name != name or name.endswith(".pt"):
        raise ValueError(f"checkpoint name must be a bare name like 'hand', got {name!r}")
    folder = CHECKPOINT_DIR if checkpoint_dir is None else Path(checkpoint_dir)
    names = available(folder)
    if name not in names:
        raise ValueError(f"unknown checkpoint {name!r}; available: {', '.join(names)}")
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
            or names a shipped checkpoint whose file is missing.
        ValueError: ``spec`` is neither a file nor a known name.
    """
    path = Path(spec)
    if path.is_file():
        return path
    if path.name != str(spec) or path.suffix:
        raise FileNotFoundError(f"checkpoint file {spec} does not exist")
    return pretrained(str(spec), checkpoint_dir)
