"""The frame folder: K meshes of one interpolation, named so that they sort by t, plus ``frames.json``.

``python -m pandas_nb interpolate`` (:mod:`pandas_nb.cli`) and the demo page's "save frames"
(:mod:`pandas_nb.demo.app`) both write this folder::

    DIR/frame_000.obj ... DIR/frame_<K-1>.obj     one mesh per time t, zero-padded (at least 3 digits)
    DIR/frames.json                              what made the frames, and "files": the names in order

It sits low in the layers (it imports only :mod:`pandas_nb.mesh`), so that the command line and
the demo share it without importing each other.

>>> frame_names(3)
['frame_000.obj', 'frame_001.obj', 'frame_002.obj']
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from .mesh import save_mesh

__all__ = ["frame_names", "write_frames"]


def frame_names(n_frames: int, prefix: str = "frame", suffix: str = ".obj") -> list[str]:
    """File names for ``n_frames`` frames that sort by time (zero-padded, at least 3 digits).

    >>> frame_names(1200, suffix=".ply")[-1]
    'frame_1199.ply'
    """
    width = max(3, len(str(n_frames - 1)))
    return [f"{prefix}_{i:0{width}d}{suffix}" for i in range(n_frames)]


def write_frames(folder: str | os.PathLike, frames, F, meta: dict, suffix: str = ".obj") -> list[str]:
    """Write a frame folder: one mesh per frame and ``frames.json``.

    Args:
        folder: the output folder (created).
        frames: (K, n, 3) vertex positions (an array or a sequence of (n, 3) arrays), in time order.
        F: (m, 3) faces shared by every frame.
        meta: the other entries of ``frames.json`` (e.g. ``"t"``, the inputs); ``"files"`` is added
            after them.
        suffix: mesh format of the frames, ``".obj"``, ``".ply"`` or ``".off"``.

    Returns:
        list of the K file names (:func:`frame_names`), also ``frames.json``'s ``"files"``.
    """
    if "files" in meta:
        raise ValueError("meta must not hold 'files': write_frames lists the files it writes")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    names = frame_names(len(frames), suffix=suffix)
    for name, X in zip(names, frames):
        save_mesh(folder / name, X, F)
    (folder / "frames.json").write_text(json.dumps({**meta, "files": names}, indent=2) + "\n")
    return names
