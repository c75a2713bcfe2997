"""Target galleries: a source mesh, its parts and a few target poses for each shipped model.

The classroom demo (:mod:`pandas_nb.demo`) offers, for a shipped checkpoint ``name``, the poses of
``pandas_nb/galleries/<name>.npz``. The file is made once, at build time, by
``python -m tools.make_galleries`` (from ``data_synth`` for the synthetic families, from the
shipped ICT FaceKit data for ``ict_face``); at run time it is read with :func:`load_gallery` and
nothing else is needed, no generator and no download.

File format (``numpy.savez_compressed``, no pickles):

- ``V (n, 3) float64`` source vertices, ``F (m, 3) int32`` faces; or, instead of both, ``mesh () str``
  naming a mesh shipped with the package (``"ict_face"``: :func:`pandas_nb.data.load_ict_face`'s
  neutral face), which :func:`save_gallery` writes when the source is that mesh,
- ``labels (n,) int16`` part of every vertex (-1 where the model has no parts) and ``part_names (P,) str``,
- ``region_names (R,) str`` and ``regions (R, m) float32`` per-face masks in [0, 1] for pose mixing,
- ``target_names (T,) str`` and ``displacements (T, n, 3) float32``: target ``i`` is ``V + displacements[i]``
  (offsets, not positions, so that the still parts compress to almost nothing),
- ``thumbnails (B,) uint8`` the PNG files of the targets back to back, ``thumbnail_sizes (T,) int64``,
- ``view (2,) float64`` elevation and azimuth of the camera in degrees,
- ``ball (3,) float64``: the default geodesic ball (centre vertex, radius and falloff as fractions of
  the bounding-box diagonal),
- ``description () str``: how the file was made.

>>> g = load_gallery("hand")
>>> g.V.shape[1], g.F.shape[1], len(g.target_names) >= 4
(3, 3, True)
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .checkpoint import pretrained
from .mesh import as_mesh_arrays, bounding_box_diagonal

__all__ = ["GALLERY_DIR", "Gallery", "gallery_names", "demo_models", "check_demo_models", "load_gallery",
           "save_gallery"]

#: folder of the shipped galleries (package data)
GALLERY_DIR = Path(__file__).resolve().parent / "galleries"
#: the models :func:`demo_models` lists first, in this order
FIRST_MODELS = ("hand", "body", "face", "ict_face")

_MESHES = ("ict_face",)
_ARRAYS = ("V", "F", "labels", "part_names", "region_names", "regions", "target_names", "displacements",
           "thumbnails", "thumbnail_sizes", "view", "ball", "description")


@dataclass(frozen=True, eq=False)
class Gallery:
    """A source mesh with parts, mixing regions and target poses (see the module docstring).

    Attributes:
        name: the checkpoint name this gallery belongs to.
        V: (n, 3) float64 source; F: (m, 3) int64 faces.
        labels: (n,) int64 part label per vertex, or None; part_names: list of P names.
        region_names: list of R names; regions: (R, m) float64 per-face masks.
        target_names: list of T names; displacements: (T, n, 3) float64.
        thumbnails: list of T PNG byte strings.
        view: (elev, azim) in degrees.
        ball: (centre vertex, radius / diagonal, falloff / diagonal).
        description: how the file was made.
    """

    name: str
    V: np.ndarray
    F: np.ndarray
    labels: np.ndarray | None
    part_names: list
    region_names: list
    regions: np.ndarray
    target_names: list
    displacements: np.ndarray
    thumbnails: list
    view: tuple
    ball: tuple
    description: str = ""

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal of the source."""
        return bounding_box_diagonal(self.V)

    def target(self, name: str) -> np.ndarray:
        """(n, 3) float64 vertices of target ``name``."""
        if name not in self.target_names:
            raise ValueError(f"unknown target {name!r} in the {self.name!r} gallery; targets: {self.target_names}")
        return self.V + self.displacements[self.target_names.index(name)]

    def region(self, name: str) -> np.ndarray:
        """(m,) float64 per-face mask of region ``name``."""
        if name not in self.region_names:
            raise ValueError(f"unknown region {name!r} in the {self.name!r} gallery; regions: {self.region_names}")
        return self.regions[self.region_names.index(name)]


def gallery_names(folder: str | os.PathLike | None = None) -> list[str]:
    """Sorted names of the galleries in ``folder`` (default :data:`GALLERY_DIR`)."""
    folder = GALLERY_DIR if folder is None else Path(folder)
    return sorted(p.stem for p in folder.glob("*.npz")) if folder.is_dir() else []


def demo_models(folder: str | os.PathLike | None = None) -> list[str]:
    """Names that have a gallery in ``folder`` and a shipped checkpoint (:func:`pandas_nb.pretrained`):
    the models the demo can show, :data:`FIRST_MODELS` first, then the others by name."""
    order = {name: i for i, name in enumerate(FIRST_MODELS)}
    names = []
    for name in sorted(gallery_names(folder), key=lambda s: (order.get(s, len(order)), s)):
        try:
            pretrained(name)
        except (ValueError, FileNotFoundError):
            continue
        names.append(name)
    return names


def check_demo_models(models=None, folder: str | os.PathLike | None = None) -> list[str]:
    """``models`` (default all of :func:`demo_models`) as a list, after checking that each has a
    gallery and a checkpoint; ``ValueError`` naming the others and listing what the demo offers."""
    available = demo_models(folder)
    models = available if models is None else list(models)
    if not models:
        raise ValueError("no model to show: the demo needs a shipped checkpoint with a gallery "
                         "(pandas_nb/galleries/<name>.npz, built by python -m tools.make_galleries)")
    unknown = [m for m in models if m not in available]
    if unknown:
        raise ValueError(f"no demo for {unknown}: the demo offers the models with a shipped checkpoint and "
                         f"a gallery: {', '.join(available) or 'none'}")
    if len(set(models)) != len(models):
        raise ValueError(f"model names must be unique, got {models}")
    return models


def _shipped_mesh(name: str):
    from .data import load_ict_face

    face = load_ict_face()
    return face.neutral, face.faces


def save_gallery(path: str | os.PathLike, gallery: Gallery) -> Path:
    """Write ``gallery`` to ``path`` (.npz, compressed, in the format of the module docstring); a
    source that is a mesh shipped with the package is written as its name."""
    path = Path(path)
    check_gallery(gallery)
    mesh = {}
    for name in _MESHES:
        V, F = _shipped_mesh(name)
        if np.array_equal(gallery.V, V) and np.array_equal(gallery.F, F):
            mesh = {"mesh": np.array(name)}
    n = len(gallery.V)
    labels = np.full(n, -1, np.int16) if gallery.labels is None else np.asarray(gallery.labels, np.int16)
    sizes = np.array([len(b) for b in gallery.thumbnails], np.int64)
    blob = np.frombuffer(b"".join(gallery.thumbnails), np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.npz")
    vertices = mesh or {"V": np.asarray(gallery.V, np.float64), "F": np.asarray(gallery.F, np.int32)}
    np.savez_compressed(
        tmp, **vertices, labels=labels,
        part_names=np.array(gallery.part_names, dtype=str), region_names=np.array(gallery.region_names, dtype=str),
        regions=np.asarray(gallery.regions, np.float32), target_names=np.array(gallery.target_names, dtype=str),
        displacements=np.asarray(gallery.displacements, np.float32), thumbnails=blob, thumbnail_sizes=sizes,
        view=np.asarray(gallery.view, np.float64), ball=np.asarray(gallery.ball, np.float64),
        description=np.array(gallery.description))
    os.replace(tmp, path)
    return path


def load_gallery(name: str, folder: str | os.PathLike | None = None) -> Gallery:
    """Read the gallery ``<folder>/<name>.npz`` (default folder :data:`GALLERY_DIR`).

    Raises:
        ValueError: unknown name (the message lists the galleries), or a file that is not a
            gallery (missing or inconsistent arrays).
    """
    folder = GALLERY_DIR if folder is None else Path(folder)
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise ValueError(f"gallery name must be a bare name like 'hand', got {name!r}")
    path = folder / f"{name}.npz"
    if not path.is_file():
        raise ValueError(f"no gallery {name!r} in {folder}; galleries: {', '.join(gallery_names(folder)) or 'none'}")
    try:
        with np.load(path, allow_pickle=False) as z:
            wanted = [k for k in _ARRAYS if k not in ("V", "F")] if "mesh" in z.files else list(_ARRAYS)
            missing = [k for k in wanted if k not in z.files]
            if missing:
                raise ValueError(f"lacks the arrays {missing}")
            a = {k: z[k] for k in wanted}
            if "mesh" in z.files:
                if str(z["mesh"]) not in _MESHES:
                    raise ValueError(f"names an unknown shipped mesh {str(z['mesh'])!r}; known: {list(_MESHES)}")
                a["V"], a["F"] = _shipped_mesh(str(z["mesh"]))
    except (OSError, EOFError) as err:
        raise ValueError(f"{path}: not a readable gallery file ({err})") from err
    except ValueError as err:
        raise ValueError(f"{path}: not a gallery file: {err}") from err
    sizes = a["thumbnail_sizes"].astype(np.int64)
    if sizes.sum() != a["thumbnails"].size or np.any(sizes < 0):
        raise ValueError(f"{path}: thumbnail sizes do not add up to the thumbnail bytes")
    ends = np.cumsum(sizes)
    blob = a["thumbnails"].tobytes()
    labels = a["labels"].astype(np.int64)
    gallery = Gallery(
        name=name, V=a["V"].astype(np.float64), F=a["F"].astype(np.int64),
        labels=None if np.all(labels < 0) else labels, part_names=[str(s) for s in a["part_names"]],
        region_names=[str(s) for s in a["region_names"]], regions=a["regions"].astype(np.float64),
        target_names=[str(s) for s in a["target_names"]], displacements=a["displacements"].astype(np.float64),
        thumbnails=[blob[e - s:e] for s, e in zip(sizes, ends)], view=tuple(float(x) for x in a["view"]),
        ball=(int(a["ball"][0]), float(a["ball"][1]), float(a["ball"][2])), description=str(a["description"]))
    try:
        check_gallery(gallery)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
    return gallery


def check_gallery(g: Gallery) -> None:
    """Raise ``ValueError`` naming the first inconsistency of a :class:`Gallery`."""
    as_mesh_arrays(g.V, g.F, f"gallery {g.name!r}")
    n, m = len(g.V), len(g.F)
    if g.labels is not None:
        labels = np.asarray(g.labels)
        if labels.shape != (n,) or labels.min() < 0 or labels.max() >= len(g.part_names):
            raise ValueError(f"labels must be ({n},) part indices below {len(g.part_names)}")
    T = len(g.target_names)
    if T == 0 or len(set(g.target_names)) != T:
        raise ValueError("a gallery needs at least one target, with unique names")
    if np.shape(g.displacements) != (T, n, 3) or not np.all(np.isfinite(g.displacements)):
        raise ValueError(f"displacements must be finite, of shape ({T}, {n}, 3), got {np.shape(g.displacements)}")
    R = len(g.region_names)
    if np.shape(g.regions) != (R, m) or (R and (np.min(g.regions) < 0 or np.max(g.regions) > 1)):
        raise ValueError(f"regions must be ({R}, {m}) per-face masks in [0, 1], got {np.shape(g.regions)}")
    if len(g.thumbnails) != T:
        raise ValueError(f"{len(g.thumbnails)} thumbnails for {T} targets")
    if len(g.view) != 2 or len(g.ball) != 3 or not 0 <= g.ball[0] < n or not (g.ball[1] > 0 and g.ball[2] >= 0):
        raise ValueError("view must be (elev, azim); ball (centre vertex, radius > 0, falloff >= 0)")
