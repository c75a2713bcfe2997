"""Triangle meshes as plain arrays: loading, saving, validation with clear errors, clean-up.

Conventions used throughout the package:

- ``V`` is a ``(n, 3)`` float64 array of vertex positions.
- ``F`` is a ``(m, 3)`` int64 array of vertex indices, one row per triangle, counter-clockwise
  seen from outside (the normal is ``(v1 - v0) x (v2 - v0)``).

Nothing here repairs a mesh behind the caller's back: :func:`validate_mesh` raises a
``ValueError`` that names the problem, and :func:`clean_mesh` is the explicit way to drop
unreferenced vertices and degenerate faces.

>>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
>>> F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
>>> r = validate_mesh(V, F)
>>> (r.n_components, r.n_boundary_loops, r.is_closed)
(1, 0, True)
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _cc

__all__ = [
    "MeshReport",
    "as_mesh_arrays",
    "load_mesh",
    "load_target",
    "save_mesh",
    "validate_mesh",
    "clean_mesh",
    "degenerate_faces",
    "weld_vertices",
    "same_connectivity",
    "check_same_connectivity",
    "connected_components",
    "face_areas",
    "face_edges",
    "face_normals",
    "vertex_normals",
    "write_ply",
    "edges_of",
    "boundary_loops",
    "bounding_box_diagonal",
    "submesh",
    "random_rigid",
]

#: file suffixes :func:`load_mesh` and :func:`save_mesh` read and write
MESH_SUFFIXES = (".obj", ".ply", ".off")


@dataclass(frozen=True)
class MeshReport:
    """Facts about a mesh that passed :func:`validate_mesh`."""

    n_vertices: int
    n_faces: int
    n_edges: int
    n_components: int
    n_boundary_loops: int
    euler_characteristic: int
    min_face_area: float
    bbox_diagonal: float

    @property
    def is_closed(self) -> bool:
        """True when no edge lies on a boundary (a watertight surface)."""
        return self.n_boundary_loops == 0


def as_face_array(F, n_vertices: int | None = None, name: str = "mesh") -> np.ndarray:
    """Check a face array and return it as ``(m, 3) int64``.

    Args:
        F: ``(m, 3)`` integer vertex indices, one row per triangle.
        n_vertices: if given, every index must lie in ``[0, n_vertices - 1]``.
        name: how the error messages call the mesh.

    Raises ``ValueError`` naming the problem: wrong number of dimensions or columns, a non-integer
    dtype, no face at all, indices out of range.
    """
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"{name}: faces F must have shape (m, 3) (triangles), got {F.shape}")
    if F.size and not np.issubdtype(F.dtype, np.integer):
        if np.issubdtype(F.dtype, np.floating) and np.all(np.isfinite(F)) and np.all(F == np.round(F)):
            raise ValueError(
                f"{name}: faces F must have an integer dtype, got {F.dtype} "
                "(convert with F.astype(np.int64) if the values are indices)"
            )
        raise ValueError(f"{name}: faces F must have an integer dtype, got {F.dtype}")
    if len(F) == 0:
        raise ValueError(f"{name}: no faces")
    F = np.ascontiguousarray(F, dtype=np.int64)
    hi = F.max() if n_vertices is None else n_vertices - 1
    if F.min() < 0 or F.max() > hi:
        j = int(np.argmax((F < 0).any(1) | (F > hi).any(1)))
        what = (f"index {int(F.min())} is negative" if F.min() < 0
                else f"F refers to vertex {int(F.max())} but the mesh has {n_vertices} vertices")
        raise ValueError(f"{name}: face indices must lie in [0, {hi}]; {what} (first bad face: {j} = {F[j].tolist()})")
    return F


def as_mesh_arrays(V, F, name: str = "mesh") -> tuple[np.ndarray, np.ndarray]:
    """Check shapes and dtypes and return ``(V float64 (n,3), F int64 (m,3))``.

    Raises ``ValueError`` naming the problem: wrong number of dimensions or columns, a non-numeric
    or non-integer dtype, NaN/inf coordinates, indices out of range (:func:`as_face_array`).
    """
    V = np.asarray(V)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"{name}: vertices V must have shape (n, 3), got {V.shape}")
    if not np.issubdtype(V.dtype, np.number) or np.issubdtype(V.dtype, np.complexfloating):
        raise ValueError(f"{name}: vertices V must be real numbers, got dtype {V.dtype}")
    if len(V) == 0:
        raise ValueError(f"{name}: empty mesh (no vertices)")
    V = np.ascontiguousarray(V, dtype=np.float64)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise ValueError(
            f"{name}: {int(bad.sum())} vertices have NaN or inf coordinates (first: vertex {int(np.argmax(bad))})"
        )
    return V, as_face_array(F, len(V), name)


def face_edges(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 2, 3) float64 edge vectors ``v1 - v0`` and ``v2 - v0`` of each face.

    >>> face_edges(np.eye(3), np.array([[0, 1, 2]])).tolist()
    [[[-1.0, 1.0, 0.0], [-1.0, 0.0, 1.0]]]
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    return np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=1)


def _doubled_area_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3) ``(v1 - v0) x (v2 - v0)``: the face normals times twice the face areas."""
    e = face_edges(V, F)
    return np.cross(e[:, 0], e[:, 1])


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,) float64 triangle areas, ``0.5 * |(v1 - v0) x (v2 - v0)|``."""
    return 0.5 * np.linalg.norm(_doubled_area_normals(V, F), axis=1)


def face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m, 3) float64 unit normals ``(v1 - v0) x (v2 - v0)`` normalised (zero for degenerate faces)."""
    c = _doubled_area_normals(V, F)
    nrm = np.linalg.norm(c, axis=1, keepdims=True)
    return np.divide(c, nrm, out=np.zeros_like(c), where=nrm > 0)


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(n, 3) float64 unit vertex normals: the area-weighted mean of the incident face normals
    (zero for a vertex without an incident face of non-zero area)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    c = _doubled_area_normals(V, F)
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], c)
    nrm = np.linalg.norm(N, axis=1, keepdims=True)
    return np.divide(N, nrm, out=np.zeros_like(N), where=nrm > 0)


def bounding_box_diagonal(V: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box of ``V`` (..., 3)."""
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(V.max(0) - V.min(0)))


def edges_of(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges of a triangle mesh and how many faces use each.

    Returns:
        E: (e, 2) int64 sorted vertex pairs (``E[:, 0] < E[:, 1]``), unique.
        count: (e,) int64 number of faces incident to each edge (1 on a boundary, 2 inside a
            manifold surface, more at a non-manifold edge).
    """
    F = np.asarray(F, dtype=np.int64)
    E, _, count = _undirected_edges(F)
    return E, count


def _undirected_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique sorted edges, the index of each half-edge's edge, and the face count per edge.

    Half-edges are ordered (0,1), (1,2), (2,0) of all faces in turn (``3m`` of them).
    """
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    lo, hi = he.min(1), he.max(1)
    n = int(F.max()) + 1 if F.size else 1
    codes, inverse, count = np.unique(lo * n + hi, return_inverse=True, return_counts=True)
    E = np.stack([codes // n, codes % n], axis=1)
    return E, inverse.ravel(), count


def connected_components(F: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Connected components of the vertex graph of ``F``.

    Returns ``(n_components, labels)`` with ``labels`` (n,) int64, numbered in order of first
    appearance of the lowest vertex index (component 0 holds vertex 0). An unreferenced vertex
    is a component of its own.
    """
    F = np.asarray(F, dtype=np.int64)
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices))
    n, labels = _cc(A, directed=False)
    # relabel so that components are numbered by their smallest vertex
    first = np.full(n, n_vertices, dtype=np.int64)
    np.minimum.at(first, labels, np.arange(n_vertices))
    order = np.argsort(first)
    remap = np.empty(n, dtype=np.int64)
    remap[order] = np.arange(n)
    return int(n), remap[labels].astype(np.int64)


def boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of an edge-manifold mesh as lists of vertex indices (may be empty)."""
    F = np.asarray(F, dtype=np.int64)
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, inverse, count = _undirected_edges(F)
    bhe = he[count[inverse] == 1]
    if len(bhe) == 0:
        return []
    nxt = dict(zip(bhe[:, 0].tolist(), bhe[:, 1].tolist()))
    loops = []
    seen: set[int] = set()
    for start in sorted(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        v = nxt[start]
        while v != start and v not in seen:
            loop.append(v)
            seen.add(v)
            v = nxt.get(v, start)
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def validate_mesh(V, F, name: str = "mesh", area_tol: float = 1e-14) -> MeshReport:
    """Check that ``(V, F)`` is a usable triangle mesh and describe it.

    Raises ``ValueError`` with a message naming the problem for: wrong array shapes or dtypes,
    NaN/inf coordinates, face indices out of range, a repeated index inside a face, zero-area faces
    (area below ``area_tol`` times the squared bounding-box diagonal), unreferenced vertices and
    non-manifold edges (used by more than two faces). Boundaries and several connected components
    are allowed and reported.

    Returns:
        :class:`MeshReport` with counts of components and boundary loops.
    """
    V, F = as_mesh_arrays(V, F, name)
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if rep.any():
        idx = np.flatnonzero(rep)
        raise ValueError(
            f"{name}: {len(idx)} faces repeat a vertex index (first: face {idx[0]} = {F[idx[0]].tolist()}); "
            "drop them with pandas_nb.mesh.clean_mesh"
        )
    diag = bounding_box_diagonal(V)
    A = face_areas(V, F)
    tiny = A <= area_tol * max(diag, 1e-300) ** 2
    if tiny.any():
        idx = np.flatnonzero(tiny)
        raise ValueError(
            f"{name}: {len(idx)} faces have zero area (first: face {idx[0]} = {F[idx[0]].tolist()}); "
            "drop them with pandas_nb.mesh.clean_mesh"
        )
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        idx = np.flatnonzero(~used)
        raise ValueError(
            f"{name}: {len(idx)} vertices are not referenced by any face (first: vertex {idx[0]}); "
            "drop them with pandas_nb.mesh.clean_mesh"
        )
    E, count = edges_of(F)
    if (count > 2).any():
        k = int(np.argmax(count > 2))
        raise ValueError(
            f"{name}: {int((count > 2).sum())} non-manifold edges (used by more than two faces; "
            f"first: edge {E[k].tolist()} in {int(count[k])} faces)"
        )
    n_comp, _ = connected_components(F, len(V))
    loops = boundary_loops(F)
    return MeshReport(
        n_vertices=len(V),
        n_faces=len(F),
        n_edges=len(E),
        n_components=n_comp,
        n_boundary_loops=len(loops),
        euler_characteristic=len(V) - len(E) + len(F),
        min_face_area=float(A.min()),
        bbox_diagonal=diag,
    )


def degenerate_faces(V, F, area_tol: float | None = 1e-14) -> np.ndarray:
    """(m,) bool: the faces :func:`clean_mesh` drops (a repeated vertex index, or an area at most
    ``area_tol`` times the squared bounding-box diagonal; ``area_tol=None``: repeated indices only)."""
    V, F = as_mesh_arrays(V, F)
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if area_tol is None:
        return rep
    return rep | (face_areas(V, F) <= area_tol * max(bounding_box_diagonal(V), 1e-300) ** 2)


def weld_vertices(V, tol: float) -> np.ndarray:
    """(n,) int64: for each vertex, the first vertex (in index order) that coincides with it, up to
    ``tol`` times the bounding-box diagonal (coordinates rounded to that grid).

    >>> weld_vertices(np.array([[0.0, 0, 0], [1, 0, 0], [0, 0, 1e-12]]), 1e-9).tolist()
    [0, 1, 0]
    """
    V = np.asarray(V, dtype=np.float64)
    if not tol > 0:
        raise ValueError(f"weld_vertices: tol must be > 0, got {tol!r}")
    grid = tol * max(bounding_box_diagonal(V), 1e-300)
    _, first, inverse = np.unique(np.round(V / grid), axis=0, return_index=True, return_inverse=True)
    return first[inverse.ravel()].astype(np.int64)


def clean_mesh(V, F, area_tol: float | None = 1e-14, weld: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weld coinciding vertices (optional), drop degenerate faces, then unreferenced vertices.

    This is the explicit clean-up that :func:`validate_mesh` points to; nothing calls it silently
    (the robust path of :meth:`pandas_nb.nn.model.PaNDaS.prepare_target` calls it on raw targets).

    Args:
        V: (n, 3) vertices; F: (m, 3) faces.
        area_tol: faces with an area at most ``area_tol`` times the squared bounding-box diagonal
            are dropped, as are faces that repeat a vertex index (:func:`degenerate_faces`);
            ``None`` drops only the latter.
        weld: if > 0, faces first refer to the first of the vertices that coincide up to ``weld``
            times the bounding-box diagonal (:func:`weld_vertices`: patches exported separately),
            so the others become unreferenced and are dropped.

    Returns:
        V2: (n2, 3) float64 kept vertices, in their original order.
        F2: (m2, 3) int64 kept faces, re-indexed into ``V2``.
        kept: (n2,) int64 indices of the kept vertices in the input (``V2 = V[kept]``).
    """
    V, F = as_mesh_arrays(V, F)
    if weld > 0:
        F = weld_vertices(V, weld)[F]
    elif weld < 0:
        raise ValueError(f"clean_mesh: weld must be >= 0, got {weld!r}")
    F = F[~degenerate_faces(V, F, area_tol)]
    if len(F) == 0:
        raise ValueError("clean_mesh: no face is left after dropping degenerate faces")
    used = np.zeros(len(V), dtype=bool)
    used[F.ravel()] = True
    kept = np.flatnonzero(used)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return V[kept].copy(), remap[F], kept


def submesh(V, F, faces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The part of a mesh made of some of its faces (a close-up to draw, a region to measure).

    Args:
        V: (n, 3) vertices; F: (m, 3) faces.
        faces: (m,) boolean mask or integer indices of the faces to keep.

    Returns:
        V2: (n2, 3) float64 vertices of the kept faces, in their original order.
        F2: (m2, 3) int64 kept faces (in their original order), re-indexed into ``V2``.
        kept: (n2,) int64 indices of those vertices in the input (``V2 = V[kept]``), so a per-vertex
        field ``x`` of the mesh is ``x[kept]`` on the submesh.

    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> V2, F2, kept = submesh(V, np.array([[0, 2, 1], [1, 2, 3]]), [1])
    >>> F2.tolist(), kept.tolist()
    ([[0, 1, 2]], [1, 2, 3])
    """
    V, F = as_mesh_arrays(V, F, "submesh")
    sel = np.asarray(faces)
    if sel.dtype == bool:
        if sel.shape != (len(F),):
            raise ValueError(f"submesh: a boolean face mask must have shape ({len(F)},), got {sel.shape}")
        sel = np.flatnonzero(sel)
    elif sel.size and not np.issubdtype(sel.dtype, np.integer):
        raise ValueError(f"submesh: faces must be a boolean mask or integer indices, got dtype {sel.dtype}")
    sel = np.unique(sel.astype(np.int64).ravel())
    if sel.size == 0:
        raise ValueError("submesh: no face selected")
    if sel.min() < 0 or sel.max() >= len(F):
        raise ValueError(f"submesh: face indices must lie in [0, {len(F) - 1}], got [{sel.min()}, {sel.max()}]")
    F = F[sel]
    kept = np.unique(F.ravel())
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return V[kept].copy(), remap[F], kept


def same_connectivity(F_a, F_b, n_a: int | None = None, n_b: int | None = None) -> bool:
    """Whether two meshes share their connectivity: identical face arrays (same triangles, same
    order) and, when the vertex counts ``n_a``, ``n_b`` are given, as many vertices. ``None``
    (a point cloud) shares no connectivity.

    >>> same_connectivity([[0, 1, 2]], np.array([[0, 1, 2]])), same_connectivity([[0, 1, 2]], [[0, 2, 1]])
    (True, False)
    """
    if F_a is None or F_b is None or (n_a is not None and n_b is not None and int(n_a) != int(n_b)):
        return False
    F_a, F_b = np.asarray(F_a), np.asarray(F_b)
    return F_a.shape == F_b.shape and bool(np.array_equal(F_a, F_b))


def check_same_connectivity(F_a, F_b, names: tuple[str, str] = ("source", "target")) -> None:
    """Raise ``ValueError`` unless two face arrays are identical (same triangles, same order);
    :func:`same_connectivity` is the test, this the error that names what differs.

    Use where a computation needs registered meshes (per-vertex errors, Jacobians of a map S -> T).
    Meshes with different connectivity (scans) must go through a connectivity-free path instead.
    """
    F_a = np.asarray(F_a)
    F_b = np.asarray(F_b)
    a, b = names
    if F_a.shape != F_b.shape:
        raise ValueError(
            f"{a} and {b} must share connectivity here, but {a} has {F_a.shape[0]} faces and {b} has "
            f"{F_b.shape[0]}; for meshes with a different connectivity (e.g. scans) use the "
            "connectivity-free path (encode the target on its own mesh)"
        )
    diff = np.any(F_a != F_b, axis=1)
    if diff.any():
        j = int(np.argmax(diff))
        raise ValueError(
            f"{a} and {b} must share connectivity here, but {int(diff.sum())} faces differ "
            f"(first: face {j}: {F_a[j].tolist()} vs {F_b[j].tolist()})"
        )


# --------------------------------------------------------------------------------------- I/O


def _mesh_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(f"{path}: unsupported mesh format {suffix!r}; expected one of {MESH_SUFFIXES}")
    return suffix


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read positions and faces of an OBJ in file order (texture/normal indices are ignored,
    so UV seams never split vertices). Polygons are fan-triangulated."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith("v "):
                parts = line.split()
                if len(parts) < 4:
                    raise ValueError(f"{path}:{lineno}: vertex line needs 3 coordinates: {line.strip()!r}")
                verts.append([float(parts[1]), float(parts[2]), float(parts[3])])
            elif line.startswith("f "):
                idx = []
                for tok in line.split()[1:]:
                    k = int(tok.split("/")[0])
                    idx.append(k - 1 if k > 0 else len(verts) + k)
                if len(idx) < 3:
                    raise ValueError(f"{path}:{lineno}: face with fewer than 3 vertices")
                for t in range(1, len(idx) - 1):
                    faces.append([idx[0], idx[t], idx[t + 1]])
    return np.array(verts, dtype=np.float64).reshape(-1, 3), np.array(faces, dtype=np.int64).reshape(-1, 3)


def _write_obj(path: Path, V: np.ndarray, F: np.ndarray) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in V))
        fh.write("".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))


def load_mesh(path: str | os.PathLike, validate: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Load a triangle mesh from .obj, .ply or .off keeping the file's vertex order.

    OBJ is read by a small reader of its own that ignores texture and normal indices (trimesh
    would split vertices at UV seams); PLY and OFF go through ``trimesh.load(process=False)``.

    Args:
        path: file path.
        validate: run :func:`validate_mesh` and raise ``ValueError`` on problems.

    Returns:
        V: (n, 3) float64, F: (m, 3) int64.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no mesh file at {path}")
    suffix = _mesh_suffix(path)
    if suffix == ".obj":
        V, F = _read_obj(path)
    else:
        import trimesh

        m = trimesh.load(path, process=False, force="mesh")
        V = np.asarray(m.vertices, dtype=np.float64)
        F = np.asarray(m.faces, dtype=np.int64)
    if validate:
        validate_mesh(V, F, name=str(path))
    return V, F


def load_target(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    """Load a target, which only needs to be encoded: a mesh that need not be manifold, or a point cloud.

    A ``.ply`` (or ``.obj``, ``.off``) without faces is a point cloud. Only the array checks of
    :func:`as_mesh_arrays` run (shapes, finite coordinates, indices in range), not
    :func:`validate_mesh`: non-manifold edges, several components, zero-area faces and stray
    vertices are left to :meth:`pandas_nb.nn.model.PaNDaS.prepare_target`.

    Returns:
        V: (n, 3) float64 vertices or points; F: (m, 3) int64 faces, or ``None`` for a point cloud.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no mesh or point cloud file at {path}")
    suffix = _mesh_suffix(path)
    if suffix == ".obj":
        V, F = _read_obj(path)
    else:
        import trimesh

        m = trimesh.load(path, process=False)
        V = np.asarray(m.vertices, dtype=np.float64)
        F = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    if len(V) == 0:
        raise ValueError(f"{path}: no vertices")
    if len(F) == 0:
        V = np.asarray(V, dtype=np.float64)
        if not np.isfinite(V).all():
            raise ValueError(f"{path}: some points have NaN or inf coordinates")
        return V, None
    return as_mesh_arrays(V, F, str(path))


def save_mesh(path: str | os.PathLike, V, F) -> Path:
    """Write a triangle mesh to .obj, .ply (:func:`write_ply`, float32) or .off (format from the
    suffix), vertex order kept."""
    path = Path(path)
    V, F = as_mesh_arrays(V, F, str(path))
    suffix = _mesh_suffix(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".obj":
        _write_obj(path, V, F)
    elif suffix == ".ply":
        write_ply(path, V, F)
    else:
        import trimesh

        trimesh.Trimesh(V, F, process=False).export(path)
    return path


def write_ply(path: str | os.PathLike, V, F) -> Path:
    """Write a binary little-endian ``.ply`` with float32 vertices and int32 triangles.

    Deterministic: the same arrays give the same bytes (the dataset folders store their scans
    this way, and :func:`save_mesh` writes ``.ply`` files with it).
    """
    path = Path(path)
    V = np.asarray(V, "<f4")
    F = np.asarray(F)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    rec = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = F
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(V.tobytes())
        f.write(rec.tobytes())
    return path


def random_rigid(rng: np.random.Generator, max_angle: float, max_shift: float) -> tuple[np.ndarray, np.ndarray]:
    """A random misalignment: rotation (3, 3) by up to ``max_angle`` degrees (uniform) about a
    uniformly random axis, and translation (3,) of length up to ``max_shift`` (uniform, in the
    caller's units) in a uniformly random direction; drawn from ``rng`` in that order.

    >>> R, t = random_rigid(np.random.default_rng(0), 30.0, 0.1)
    >>> bool(np.allclose(R @ R.T, np.eye(3)) and np.linalg.norm(t) <= 0.1)
    True
    """
    from scipy.spatial.transform import Rotation

    angle = np.radians(max_angle) * rng.uniform()
    axis = rng.normal(size=3)
    R = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
    shift = rng.normal(size=3)
    return R, max_shift * rng.uniform() * shift / np.linalg.norm(shift)
